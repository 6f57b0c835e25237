algo: ppo
no_progress: true
out: runs/ppo_paper_saturated_s0
resume: true
scenario: paper_saturated
seed: 0
timesteps: 3000000
