# Hyperparameters for train.py, keyed by env id; `default` applies to every env, an env's entry overrides it.
# Each algorithm maps to SB3 constructor arguments plus the run keys n_timesteps, n_envs, policy,
# reward_scale (training reward multiplier; evaluation always reports the env's own reward),
# action_noise_std (SAC/TD3 Gaussian exploration noise), eval_freq and checkpoint_freq (timesteps), and
# keep_checkpoints (how many of the newest checkpoints stay; best_model.zip and final_model.zip always do).
# activation_fn is a name (tanh, relu, elu, silu, gelu: ur3_gym.policies.algorithms.ACTIVATIONS), looked up in a
# table, never evaluated.
# An algorithm's `native` block overrides its entry when training on the native batched vector env (the
# default for the kinematic backend): many envs, short rollouts, large minibatches, as the GPU-parallel peers.
# `variants` are named override sets applied last (train.py --variant NAME), merged over default and the env's
# entry like the rest; train.py --hp KEY=VALUE overrides single keys on top (ur3_gym.training.config).
# Schedules are strings: learning_rate: lin_6e-4 (linear from 6e-4 to 0 over the run).
# The precision training settings (run keys, all off unless set; ur3_gym.policies.io; none changes the env's
# own reward, spaces or metrics, which the evaluation reports):
#   action_scale: per-joint factor of the policy's action (the env gets scale * clip(a, -1, 1)), saved in the model;
#   log_std_max: a cap on PPO's exploration log-std before every rollout: a number, or [start, end] moved
#     linearly with the progress (a small std from the first step stalls the first phase);
#   training_reward: {tanh_sigmas: [m, ...], tanh_weight, action_rate, residual_size}: beside the env's reward,
#     tanh_weight * sum(1 - tanh(|e_p| / sigma)) - action_rate * |a_t - a_t-1|^2 - residual_size * |scale a|^2;
#   normalize_reward: SB3's VecNormalize(norm_obs=False, norm_reward=True), statistics saved with the run;
#   features: [heading, sincos, error_integral] (targets and errors turned by -q1, sin/cos of q, a leaky error
#     integral), saved in the model; preview_steps: the env option (k desired poses more), saved in the model;
#   selection: median (default), mean or hard_mean of the validation suite's RMS errors;
#   residual_log_std_init, residual_gate (eps of sigma_min(J)), residual_gate_floor: residual agents only.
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
    variants:
      # What baselines/ablation.py measured to help (RESULTS.md, "Ablation"; seed 0, random references, 500 k
      # steps): the schedule, the precision reward and the heading frame, which alone took the line from 96 mm
      # to 3.3 mm validation median and the circle from 77 to 12 mm; all three: 2.2 / 7.0 mm. Left out, as they
      # did not help there: the annealed exploration cap (log_std_max: [-2.0, -4.0]; circle 35 mm instead of
      # 7), sincos and error_integral features, preview_steps 3, the action scale and return normalisation
      # (normalize_reward: its fixed-line run diverged, 102 mm against 0.8 mm). target_kl 0.05 is a safeguard:
      # 0.02 stopped most updates after one minibatch (and with them the value function's training).
      precision: &precision
        learning_rate: lin_6e-4
        target_kl: 0.05
        max_grad_norm: 0.5
        eval_freq: 100000
        training_reward:
          tanh_sigmas: [0.01, 0.001, 0.0001]
          tanh_weight: 0.1
          action_rate: 0.01
        features: [heading]
      # The same for residual agents: a smaller start std (0.05 x the residual scale) with a smaller learning
      # rate (PPO's KL per update grows as (lr / std)^2), a penalty on the residual's size, selection on the
      # validation mean (a residual's gain is on the hard references, which move the mean, not the median).
      precision-residual:
        <<: *precision
        learning_rate: lin_2e-4
        residual_log_std_init: -3.0
        selection: mean
        training_reward:
          tanh_sigmas: [0.01, 0.001, 0.0001]
          tanh_weight: 0.1
          action_rate: 0.01
          residual_size: 0.1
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
# action_scale, measured (not in the variants: on the random line it took the validation median from 22.6 to
# 62 mm at 500 k steps; the figures stay for runs that set it, e.g. --hp action_scale=[0.16,...]): 1.25 x the
# largest |action| of the adaptive DLS (clik-adaptive-dls:gain=10,damping=0.05,eps=0.05) on 200 random
# references per task, at least 0.02, rounded up:
#   python benchmarks/action_percentiles.py   # -> baselines/results/action_percentiles.json
# line [0.16, 0.083, 0.15, 0.055, 0.02, 0.076] (max |a| 0.121 0.066 0.116 0.044 0.010 0.060; p99 0.043 0.042
# 0.052 0.026 0.005 0.021); circle [1.0, 1.0, 1.0, 1.0, 0.093, 0.51] (max 0.808 1 1 0.851 0.074 0.404; p99 0.225
# 0.316 0.339 0.167 0.029 0.112); figure-eight 1 on every joint but the fifth (0.979): no scale.
UR3LineTracking-v0: {}
UR3CircleTracking-v0: {}
