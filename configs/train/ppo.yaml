# PPO hyper-parameters of the residual agents: an RL Baselines3 Zoo hyper-parameter file.
#
#   python -m rl_zoo3.train --algo ppo --env CartPoleNatCoordResidual-v1 --gym-packages ctc_gym \
#       --conf-file configs/train/ppo.yaml
#
# The zoo reads only the block of the environment id. `python -m baselines.train_residual` reads the
# same block, then `ctc_gym` (the validation and checkpoint cadence of its own loop, which the zoo
# sets on its command line: --eval-freq, --eval-episodes, --save-freq) and then the block of the
# scenario under `ctc_gym.scenarios` (mappings such as `env_kwargs` are merged key by key).
# `env_kwargs` are environment arguments the agent is trained (and evaluated) with on top of the
# scenario's own; the zoo takes a scenario's arguments with --env-kwargs.
CartPoleNatCoordResidual-v1:
  n_timesteps: 300000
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
  env_kwargs: {}
ctc_gym:
  eval_freq: 25000
  eval_episodes: 2
  checkpoint_freq: 50000
  scenarios:
    payload_heavy: {env_kwargs: {residual_scale: 0.2}}
    friction: {env_kwargs: {residual_scale: 0.5}}
    # A residual of up to 3 N can counter the saturated controller's wind-up (1 N reached -10 %).
    hard: {env_kwargs: {residual_scale: 3.0}}
    paper: {env_kwargs: {residual_scale: 0.2}}
    random_moves: {env_kwargs: {residual_scale: 0.2}}
    # The generalist: the random_moves specialist (nominal plant, random moves) trained on from
    # there on the domain-randomised plants, with its observation statistics frozen (a running
    # mean set by centimetre-error episodes squashes the nominal sub-millimetre errors: every
    # agent trained from scratch on these plants did harm on the nominal task), half of the
    # training episodes on the nominal plant, a small learning rate and clip range, and the log
    # tracking reward at a 0.05 mm scale (errors span four orders of magnitude). Its training
    # episodes leave out the sensor noise (with it the residual did harm) and the force limit
    # (under noise the limited controller chatters between the bounds, where a bounded residual
    # added before the limit has no authority). The best model is chosen by the no-harm score
    # over every shipped cart-pole scenario; past ~50k steps the nominal precision drifts.
    randomized:
      init_from: baselines/models/random_moves
      env_kwargs: {residual_scale: 0.2}
      training_env_kwargs:
        randomize_plant: {sensor_noise: null, force_limit: null, nominal_probability: 0.5}
      normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, freeze_obs: true}
      learning_rate: 1.0e-4
      clip_range: 0.1
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_freq: 12500
      validation: no_harm
      validation_scenarios:
        paper: 1
        paper_saturated: 1
        payload_heavy: 1
        rope_long: 1
        friction: 1
        delayed: 1
        hard: 1
        noisy: 2
        random_moves: 3
        randomized: 8
