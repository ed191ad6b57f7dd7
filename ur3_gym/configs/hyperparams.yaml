# Hyperparameters for train.py, keyed by env id; `default` applies to every env, an env's entry overrides it.
# Each algorithm maps to SB3 constructor arguments plus the run keys n_timesteps, n_envs, policy,
# reward_scale (training reward multiplier; evaluation always reports the env's own reward),
# action_noise_std (SAC/TD3 Gaussian exploration noise), eval_freq and checkpoint_freq (timesteps), and
# keep_checkpoints (how many of the newest checkpoints stay; best_model.zip and final_model.zip always do).
# activation_fn is a name (tanh, relu, elu, gelu), looked up in a table, never evaluated.
# An algorithm's `native` block overrides its entry when training on the native batched vector env (the
# default for the kinematic backend): many envs, short rollouts, large minibatches, as the GPU-parallel peers.
default:
  ppo:
    n_timesteps: 300000
    n_envs: 4
    learning_rate: 3.0e-4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.98
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    reward_scale: 10.0
    eval_freq: 10000
    checkpoint_freq: 50000
    keep_checkpoints: 5
    policy_kwargs:
      net_arch: {pi: [128, 128], vf: [128, 128]}
      activation_fn: tanh
      log_std_init: -2.0
    native:
      n_envs: 512
      n_steps: 16
      batch_size: 2048
      n_epochs: 8
      learning_rate: 6.0e-4
      eval_freq: 50000
  sac:
    n_timesteps: 30000
    learning_rate: 3.0e-4
    buffer_size: 100000
    batch_size: 256
    gamma: 0.98
    tau: 0.005
    learning_starts: 1000
    train_freq: 1
    gradient_steps: 1
    reward_scale: 10.0
    eval_freq: 2500
    checkpoint_freq: 10000
    keep_checkpoints: 5
    policy_kwargs:
      net_arch: [256, 256]
      log_std_init: -2.0
  td3:
    n_timesteps: 30000
    learning_rate: 1.0e-3
    buffer_size: 100000
    batch_size: 256
    gamma: 0.98
    learning_starts: 1000
    action_noise_std: 0.05
    reward_scale: 10.0
    eval_freq: 2500
    checkpoint_freq: 10000
    keep_checkpoints: 5
    policy_kwargs:
      net_arch: [256, 256]
UR3LineTracking-v0: {}
UR3CircleTracking-v0: {}
