# A sweep small enough for CI (tests/test_sweep.py): 2 trials of 512 steps, one held-out episode.
name: tiny
algos: [ppo]
scenarios: [paper]
seeds: [0, 1]
timesteps: 512
hyperparams:
  n_envs: 2
  n_steps: 64
  batch_size: 64
  n_epochs: 2
  eval_freq: 256
  eval_episodes: 1
  checkpoint_freq: 256
evaluation: {seed: 100000, episodes: 1}
resources: {cpu: 1}
max_concurrent_trials: 2
max_failures: 2
bootstrap: {reps: 2000, seed: 0}
