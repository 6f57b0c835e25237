# Trials per hour on this machine (README, "Scaling"): four 100k-step PPO trials on `paper`,
#   python -m baselines.sweep --config configs/sweeps/scaling.yaml --out runs/sweeps/scaling_c1 --max-concurrent 1
#   python -m baselines.sweep --config configs/sweeps/scaling.yaml --out runs/sweeps/scaling_c2 --max-concurrent 2
name: scaling
algos: [ppo]
scenarios: [paper]
seeds: [0, 1, 2, 3]
timesteps: 100000
evaluation: {seed: 100000, episodes: 3}
resources: {cpu: 1}
max_concurrent_trials: 2
bootstrap: {reps: 2000, seed: 0}
