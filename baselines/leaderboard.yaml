# The leaderboard's PPO runs (baselines/RESULTS.md): the large-batch config of ur3_gym/configs/hyperparams.yaml
# at the budget of the held-out protocol, 20 M steps a run on the native vector env, with 5 epochs instead of 8
# (1.3x the PPO steps/s with 2 threads, 1.8x with 1, on this 2-core machine: baselines/results/ppo_variants.json),
# and sparser model selection (the validation suite every 500 k steps) and checkpoints. Used by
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
