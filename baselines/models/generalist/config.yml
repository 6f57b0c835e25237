batch_size: 256
checkpoint_freq: 50000
clip_range: 0.1
ent_coef: 0.0
env_kwargs:
  residual_scale: 0.2
eval_episodes: 2
eval_freq: 12500
gae_lambda: 0.95
gamma: 0.99
init_from: baselines/models/random_moves
learning_rate: 0.0001
max_grad_norm: 0.5
n_envs: 8
n_epochs: 10
n_steps: 512
n_timesteps: 100000
normalize:
  clip_obs: 10.0
  freeze_obs: true
  norm_obs: true
  norm_reward: true
policy: MlpPolicy
policy_kwargs:
  log_std_init: -2.0
  net_arch:
  - 64
  - 64
reward: log_tracking
reward_scale: 5.0e-05
training_env_kwargs:
  randomize_plant:
    force_limit: null
    nominal_probability: 0.5
    sensor_noise: null
validation: no_harm
validation_scenarios:
  delayed: 1
  friction: 1
  hard: 1
  noisy: 2
  paper: 1
  paper_saturated: 1
  payload_heavy: 1
  random_moves: 3
  randomized: 8
  rope_long: 1
