batch_size: 256
checkpoint_freq: 50000
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  residual_scale: 0.2
eval_episodes: 2
eval_freq: 25000
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0003
max_grad_norm: 0.5
n_envs: 8
n_epochs: 10
n_steps: 512
normalize:
  clip_obs: 10.0
  norm_obs: true
  norm_reward: true
policy: MlpPolicy
policy_kwargs:
  log_std_init: -2.0
  net_arch:
  - 64
  - 64
