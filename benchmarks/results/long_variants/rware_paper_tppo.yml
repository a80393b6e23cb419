# The RWARE entry of zoo_configs/ppo.yml before a1cfb65: the paper's T-PPO (the team reward to every
# agent, the agent id in the observation). The recurrent T-PPO runs (benchmarks/recurrent_tppo.py,
# whose RecurrentPPO takes no individual-credit buffer) were made with it.
rware/rware-tiny-2ag-v2:
  team_reward: sum
  eval_stochastic: true
  n_timesteps: 1000000
  n_envs: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95
  ent_coef: 0.01
  marl_gamma: 0.99
  distill: {rollout: stochastic, n_samples: 50000, dagger_iterations: 3}
