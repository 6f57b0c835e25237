algo: ppo
env_kwargs: null
no_progress: true
out: runs/ppo_random_moves_s0
resume: false
scenario: random_moves
seed: 0
timesteps: 1000000
