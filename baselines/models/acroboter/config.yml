batch_size: 256
checkpoint_freq: 50000
clip_range: 0.1
ent_coef: 0.0
env_kwargs:
  estimator: kalman+disturbance
  residual_scale: 0.5
eval_episodes: 2
eval_freq: 12500
gae_lambda: 0.95
gamma: 0.99
init_from: runs/ppo_acroboter_s0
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
    nominal_probability: 0.5
validation: no_harm
validation_scenarios:
  acroboter: 1
  acroboter_mismatch: 1
  acroboter_noisy: 2
  acroboter_randomized: 6
  acroboter_saturated: 1
