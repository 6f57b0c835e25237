algo: ppo
no_progress: true
out: runs/ppo_hard_s0
resume: true
scenario: hard
seed: 0
timesteps: 3000000
