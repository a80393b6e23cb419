# T-A2C: SB3's A2C on SequentialEnv (n_steps counts sub-steps).
default:
  policy: MlpPolicy
  n_timesteps: 20000
  n_envs: 8
  n_steps: 8
  marl_gamma: 0.99
  learning_rate: 7.0e-4
