# T-PPO: SB3's PPO on SequentialEnv. n_steps and n_timesteps count sub-steps
# (n_agents per real env step); batch_size counts sub-step samples.
default:
  policy: MlpPolicy
  n_timesteps: 20000
  n_envs: 8
  n_steps: 32
  batch_size: 64
  marl_gamma: 0.99
  learning_rate: 1.0e-3
  ent_coef: 0.0
