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
    # The generalist: plants, limits, delays, noise and moves drawn per episode, whose errors span
    # four orders of magnitude: trained on the log tracking reward (0.5 mm scale), validated
    # relative to the controller on 8 episodes of the whole scenario. Its training episodes leave
    # the sensor noise out: trained with it, the residual does harm (validation ratio 1.6 at 1M
    # steps); trained without it, it does better than the controller on noisy episodes too.
    # Not yet a recipe that does no harm on the nominal plant: see the README's generalist table.
    randomized:
      env_kwargs: {residual_scale: 0.5}
      training_env_kwargs: {randomize_plant: {sensor_noise: null}}
      eval_episodes: 8
      validation: relative
      reward: log_tracking
      reward_scale: 5.0e-4
