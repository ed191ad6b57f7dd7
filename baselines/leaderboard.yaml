# The leaderboard's runs (baselines/RESULTS.md): PPO with the large-batch config of ur3_gym/configs/hyperparams.yaml
# at the budget of the held-out protocol, 20 M steps a run on the native vector env, with 5 epochs instead of 8
# (1.3x the PPO steps/s with 2 threads, 1.8x with 1, on this 2-core machine: baselines/results/ppo_variants.json),
# and sparser model selection (the validation suite every 500 k steps) and checkpoints; SAC at the budget the
# CPU allows (below). Used by
#   python baselines/sweep.py --config baselines/leaderboard.yaml ...  (the command is in README.md, Results)
default:
  ppo:
    n_timesteps: 300000
    n_envs: 4
    learning_rate: 0.0003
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
    policy_kwargs:
      net_arch:
        pi:
        - 128
        - 128
        vf:
        - 128
        - 128
      activation_fn: tanh
      log_std_init: -2.0
    native:
      n_timesteps: 20000000
      n_envs: 512
      n_steps: 16
      batch_size: 2048
      n_epochs: 5
      learning_rate: 0.0006
      eval_freq: 500000
      checkpoint_freq: 2000000
    # The precision settings (ur3_gym/configs/hyperparams.yaml documents each key; benchmarks/ablation.py measures
    # them one at a time): train with --variant precision (pure) or --variant precision-residual (residual).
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
      # Residual agents for the singularities (baselines/leaderboard_runs.sh near-singular, with --residual-scale
      # 0.5): the correction gated to act only where the Jacobian's sigma_min is under 0.1 (gate floor 0: the base
      # alone elsewhere), a wider start std than precision-residual's and no penalty on its size, so that it
      # explores where the gate opens, and selection on the near-singular validation suite's mean. Trained on the
      # task's random references, which rarely open the gate, 18 runs of 500 k steps (3 tasks, 2 tracks, 3 seeds)
      # improved on their base only on the line (validation mean 7.6 -> 6.5 mm at best) and drifted after 250 k:
      # hence reference_distribution=near-singular, the short budget and the frequent evaluation.
      near-singular-residual:
        <<: *precision
        residual_log_std_init: -1.0
        residual_gate: 0.1
        validation_suite: near-singular-validation
        selection: mean
        eval_freq: 50000
  # SAC at the budget the CPU allows beside the PPO sweep: 500 k steps, 64 native envs, 4 gradient steps per
  # batch step (one update per 16 transitions): 727 steps/s measured on a 40 k-step probe while two PPO runs
  # shared the 2 cores; the runs took 22 to 75 min beside the sweep.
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
    policy_kwargs:
      net_arch: [256, 256]
      log_std_init: -2.0
    native:
      n_timesteps: 500000
      n_envs: 64
      buffer_size: 1000000
      batch_size: 512
      learning_starts: 10000
      gradient_steps: 4
      eval_freq: 50000
      checkpoint_freq: 250000
