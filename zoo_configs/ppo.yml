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

# Best plain-PPO settings found so far by benchmarks/tune_tppo.py (optuna TPE, 2 seeds per
# trial, 10k real steps). NOT yet a solver on every seed: see README "T-PPO on the multi-task game".
matrix-multitask:
  n_timesteps: 20000  # 10,000 real steps of the 2-agent game
  n_envs: 32
  n_steps: 16
  batch_size: 64
  learning_rate: 2.2e-3
  n_epochs: 10
  clip_range: 0.1
  gae_lambda: 0.5
  vf_coef: 0.5
  marl_gamma: 0.99
  ent_coef: 0.05
  callbacks:
    - seqmarl.zoo.callbacks.EntropyScheduleCallback: {start: 0.05, end: 0.0, end_fraction: 0.75}
