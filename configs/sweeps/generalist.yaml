# The generalist residual agent: PPO (configs/train/ppo.yaml, its `randomized` block), the
# random_moves specialist trained on from there on the domain-randomised scenario, five training
# seeds; each trial's best model is the one with the best no-harm validation score (its RMS error
# relative to the controller's on every shipped cart-pole scenario, seeds 90000+), and the seed
# shipped is the one with the best validation score at the end.
#   python -m baselines.sweep --config configs/sweeps/generalist.yaml --out runs/sweeps/generalist
# Two trials at a time on a 2-core machine (one core each); 0.5 M env-steps in all.
name: generalist
description: PPO generalist residual agent, domain-randomised plant, 5 seeds, held-out evaluation on seeds 100000-100009
algos: [ppo]
scenarios: [randomized]
seeds: [0, 1, 2, 3, 4]
timesteps:
  default: 100000
hyperparams: {}
env_kwargs: {}
num_samples: 1
evaluation: {seed: 100000, episodes: 10}
resources: {cpu: 1}
max_concurrent_trials: 2
max_failures: 2
checkpoints_to_keep: 2
bootstrap: {reps: 20000, seed: 0}
