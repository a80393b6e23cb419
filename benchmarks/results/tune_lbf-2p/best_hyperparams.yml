# Best trial 8 of study 'ppo-lbf-Foraging-8x8-2p-3f-v3': score 0.133333.
# seqmarl train --algo ppo --env lbf/Foraging-8x8-2p-3f-v3 -conf logs/optuna/ppo/lbf-Foraging-8x8-2p-3f-v3_optuna/ppo-lbf-Foraging-8x8-2p-3f-v3/best_hyperparams.yml
lbf/Foraging-8x8-2p-3f-v3:
  batch_size: 64
  callbacks:
  - seqmarl.zoo.callbacks.EntropyScheduleCallback:
      end: 0.0
      end_fraction: 1.0
      start: 0.05
  clip_range: 0.1
  ent_coef: 0.05
  gae_lambda: 0.95
  learning_rate: lin_0.000590483
  marl_gamma: 0.99
  max_grad_norm: 5.0
  n_envs: 16
  n_epochs: 10
  n_steps: 32
  n_timesteps: 100000
  order: random
  policy: MlpPolicy
  policy_kwargs:
    features_extractor_class: seqmarl.torch_layers.AgentAttentionExtractor
    features_extractor_kwargs:
      latent_dim: 16
      n_heads: 4
    net_arch:
    - 256
    - 256
  rollout_buffer_class: seqmarl.algos.optimistic.ExpectileRolloutBuffer
  rollout_buffer_kwargs:
    tau: 0.5
  team_reward: sum
  vf_coef: 0.5
