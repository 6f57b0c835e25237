algo: ppo
no_progress: true
out: runs/ppo_friction_s0
resume: true
scenario: friction
seed: 0
timesteps: 2000000
