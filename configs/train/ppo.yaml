# PPO hyper-parameters, RL-Zoo style: a `default` block, overridden per environment id and then
# per scenario. `env_kwargs` are environment arguments the agent is trained (and evaluated) with
# on top of the scenario's own.
default:
  n_envs: 8
  policy: MlpPolicy
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  eval_freq: 25000
  eval_episodes: 2
  checkpoint_freq: 50000
  env_kwargs: {}
ctc_gym:CartPoleNatCoordResidual-v0: {}
scenarios:
  payload_heavy: {env_kwargs: {residual_scale: 0.2}}
  friction: {env_kwargs: {residual_scale: 0.5}}
  # A residual of up to 3 N can counter the saturated controller's wind-up (1 N reached -10 %).
  hard: {env_kwargs: {residual_scale: 3.0}}
  paper: {env_kwargs: {residual_scale: 0.2}}
  random_moves: {env_kwargs: {residual_scale: 0.2}}
