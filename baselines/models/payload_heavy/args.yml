algo: ppo
no_progress: true
out: runs/ppo_payload_heavy_s0
resume: true
scenario: payload_heavy
seed: 0
timesteps: 2000000
