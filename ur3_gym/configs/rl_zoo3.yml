# Hyperparameters in rl-baselines3-zoo's format, for
#   python -m rl_zoo3.train --algo ppo --env UR3CircleTracking-v0 --gym-packages ur3_gym \
#       -conf ur3_gym/configs/rl_zoo3.yml --env-kwargs sim:"'kinematic'"
# (PPO; the same values as hyperparams.yaml, without its fixed observation scaling).
UR3LineTracking-v0: &ppo
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
UR3CircleTracking-v0: *ppo
UR3FigureEightTracking-v0: *ppo
