# Regularized T-PPO (seqmarl.algos.RegularizedPPO): the paper's main + MHA branches with the
# KL / L1 regularizers (Table 8: 3 heads, latent dimension 4, weights 0.001, entropy 0.01).
# n_steps and n_timesteps count sub-steps (n_agents per real env step).
default:
  policy: AttentionPolicy
  n_timesteps: 20000
  n_envs: 8
  n_steps: 32
  batch_size: 64
  marl_gamma: 0.99
  learning_rate: 1.0e-3
  ent_coef: 0.01
  n_heads: 3
  latent_dim: 4
  policy_kwargs: {kl_coef: 1.0e-3, l1_coef: 1.0e-3}

# The settings of benchmarks/distill.py (900,000 sub-steps = 300,000 real steps; its training time:
# benchmarks/README.md, "Distillation").
mpe2/simple_spread_v3: &simple_spread
  n_timesteps: 900000
  env_kwargs: {N: 3}
  n_envs: 8
  n_steps: 150
  batch_size: 300
  n_epochs: 5

# mpe2 >= 1.2 names it simple_spread_v4 (the same task and arguments)
mpe2/simple_spread_v4: *simple_spread
