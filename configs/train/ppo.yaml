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
    # Every other system's agent is trained as the generalist is: a specialist on the nominal
    # task (<system>, the env's own observation statistics), then trained on from there on the
    # system's randomized scenario with those statistics frozen, half of the episodes nominal, a
    # small learning rate and clip range, chosen by the no-harm score over every scenario of the
    # system against the controller alone on the measured state. The agent acts on the
    # controller with the disturbance-estimating Kalman filter (`estimator`, recorded in its
    # env_kwargs.yml: part of the agent). The residual is about 2 % of the env's input per unit
    # action (a tenth of the crane's trolley force). The shaft's agent acts on the measurement:
    # neither filter helps the controller there (the disturbance estimate harms on the mismatched
    # and noisy shaft).
    crane:
      env_kwargs: {residual_scale: 0.05, estimator: kalman+disturbance}
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_episodes: 1
    crane_randomized:
      init_from: runs/ppo_crane_s0
      env_kwargs: {residual_scale: 0.05, estimator: kalman+disturbance}
      training_env_kwargs: {randomize_plant: {nominal_probability: 0.5}}
      normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, freeze_obs: true}
      learning_rate: 1.0e-4
      clip_range: 0.1
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_freq: 12500
      validation: no_harm
      validation_scenarios: {crane: 1, crane_mismatch: 1, crane_saturated: 1, crane_noisy: 2, crane_randomized: 6}
    uav:
      env_kwargs: {residual_scale: 0.006, estimator: kalman+disturbance}
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_episodes: 1
    uav_randomized:
      init_from: runs/ppo_uav_s0
      env_kwargs: {residual_scale: 0.006, estimator: kalman+disturbance}
      # its training bounds reach uav_saturated's (scale 1), where the controller loses the vehicle
      training_env_kwargs:
        randomize_plant: {nominal_probability: 0.5, force_limit: {scale: [1.0, 2.2], unbounded_probability: 0.3}}
      normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, freeze_obs: true}
      learning_rate: 1.0e-4
      clip_range: 0.1
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_freq: 12500
      validation: no_harm
      validation_scenarios: {uav: 1, uav_mismatch: 1, uav_saturated: 1, uav_noisy: 2, uav_randomized: 6}
    shaft:
      env_kwargs: {residual_scale: 0.002}
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_episodes: 1
    shaft_randomized:
      init_from: runs/ppo_shaft_s0
      env_kwargs: {residual_scale: 0.002}
      training_env_kwargs: {randomize_plant: {nominal_probability: 0.5}}
      normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, freeze_obs: true}
      learning_rate: 1.0e-4
      clip_range: 0.1
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_freq: 12500
      validation: no_harm
      validation_scenarios: {shaft: 1, shaft_mismatch: 1, shaft_saturated: 1, shaft_noisy: 2, shaft_randomized: 6}
    acroboter:
      env_kwargs: {residual_scale: 0.5, estimator: kalman+disturbance}
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_episodes: 1
    acroboter_randomized:
      init_from: runs/ppo_acroboter_s0
      env_kwargs: {residual_scale: 0.5, estimator: kalman+disturbance}
      training_env_kwargs: {randomize_plant: {nominal_probability: 0.5}}
      normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, freeze_obs: true}
      learning_rate: 1.0e-4
      clip_range: 0.1
      reward: log_tracking
      reward_scale: 5.0e-5
      eval_freq: 12500
      validation: no_harm
      validation_scenarios: {acroboter: 1, acroboter_mismatch: 1, acroboter_saturated: 1, acroboter_noisy: 2, acroboter_randomized: 6}
