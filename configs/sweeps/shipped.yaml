# The sweep behind the shipped agents (baselines/models/): PPO with configs/train/ppo.yaml,
# each scenario at the budget its first agent was trained with, five training seeds each.
#   python -m baselines.sweep --config configs/sweeps/shipped.yaml --out runs/sweeps/shipped
# Two trials at a time on a 2-core machine (one core each); about 55 M env-steps in all.
name: shipped
description: PPO residual agents, 5 seeds per scenario, held-out evaluation on seeds 100000-100002
algos: [ppo]
# Cheapest first: a scenario's seeds finish together, so a stopped sweep has whole rows.
scenarios: [paper, random_moves, payload_heavy, friction, hard, paper_saturated]
seeds: [0, 1, 2, 3, 4]
timesteps:
  default: 2000000
  paper: 1000000
  random_moves: 1000000
  paper_saturated: 3000000
# Every hyper-parameter comes from configs/train/ppo.yaml (incl. the per-scenario residual_scale).
# A search would go here, e.g.  learning_rate: {loguniform: [1.0e-4, 1.0e-3]}  or  {grid: [...]}.
hyperparams: {}
# env_kwargs may sweep only what leaves the controller's episode unchanged (residual_scale,
# reward_weights, preview_steps, preview_dt): the ctc yardstick runs on the bare scenario.
env_kwargs: {}
num_samples: 1
evaluation: {seed: 100000, episodes: 3}
resources: {cpu: 1}
max_concurrent_trials: 2
max_failures: 2
checkpoints_to_keep: 2
bootstrap: {reps: 20000, seed: 0}
