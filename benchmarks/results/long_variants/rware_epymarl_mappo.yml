# The RWARE entry of zoo_configs/ppo.yml with the settings EPyMARL chose for its MAPPO (parameter
# sharing) on RWARE (arXiv 2006.07869v4, Appendix I, Table 24: hidden dimension 128, learning rate
# 0.0005, entropy coefficient 0.001, no reward standardisation, FC network; 4 update epochs, clip
# 0.2, Appendix I's text); tried after the shipped entry (entropy 0.01, SB3's 64-unit layers)
# delivered 0.1 shelves per episode at 2M real steps (docs/guide/benchmarks.rst, "Longer budgets").
# EPyMARL's n-step returns (10) have no SB3 counterpart: GAE(0.95) per real step stays.
rware/rware-tiny-2ag-v2:
  team_reward: sum
  eval_stochastic: true
  n_timesteps: 4000000
  n_envs: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 4
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95
  ent_coef: 0.001
  marl_gamma: 0.99
  policy_kwargs:
    net_arch: [128, 128]
