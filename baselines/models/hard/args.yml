algo: ppo
env_kwargs:
  residual_scale: 3.0
no_progress: true
out: runs/ppo_hard_rs3.0_s0
resume: false
scenario: hard
seed: 0
timesteps: 2000000
