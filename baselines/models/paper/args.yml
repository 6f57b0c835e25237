algo: ppo
env_kwargs: null
no_progress: true
out: runs/ppo_paper_s0
resume: false
scenario: paper
seed: 0
timesteps: 1000000
