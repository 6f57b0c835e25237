# TD3 hyper-parameters: an RL Baselines3 Zoo hyper-parameter file (see ppo.yaml for the layout).
CartPoleNatCoordResidual-v1:
  n_timesteps: 300000
  n_envs: 1
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.05
  policy_kwargs: {net_arch: [256, 256]}
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  env_kwargs: {}
ctc_gym:
  eval_freq: 25000
  eval_episodes: 2
  checkpoint_freq: 50000
  scenarios:
    payload_heavy: {env_kwargs: {residual_scale: 0.2}}
    friction: {env_kwargs: {residual_scale: 0.5}}
