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

# JaxMARL's SMAX (the SMAC stand-in; pip install "seqmarl[jaxmarl]" in an environment of its own):
# the allies are the agents, the enemies JaxMARL's heuristic; available actions come as masks and
# dead units leave. Trained on the vmapped JaxMarlEnvBatch (one jitted step for all copies).
# Starting points, not tuned: PPO settings in the range of JaxMARL's IPPO/MAPPO SMAX configs.
smax/3m: &smax
  n_timesteps: 1000000
  n_envs: 16
  n_steps: 128
  batch_size: 512
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  clip_range: 0.2
  ent_coef: 0.01
  marl_gamma: 0.99
smax/2s3z: *smax
smax/5m_vs_6m: *smax
smax/3s5z: *smax
