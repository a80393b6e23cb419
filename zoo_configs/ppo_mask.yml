# T-MaskablePPO: sb3-contrib's MaskablePPO on SequentialEnv; masks come from
# SequentialEnv.action_masks() (heterogeneous action counts and env-provided masks).
default:
  policy: MlpPolicy
  n_timesteps: 20000
  n_envs: 8
  n_steps: 32
  batch_size: 64
  marl_gamma: 0.99
  learning_rate: 1.0e-3
