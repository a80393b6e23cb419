# The RWARE entry of zoo_configs/ppo.yml as the LBF entries are set: each agent credited with its
# own reward and no agent id (RWARE's observation starts with the observer's own position and
# direction, as LBF's lists the observer first). Tried after individual credit alone delivered
# 0.0 shelves per episode at 2M real steps on seeds 0 and 1, where the shared route (own rewards,
# no agent id) delivers 14.8 on one seed of three: the previous action is then the one difference.
rware/rware-tiny-2ag-v2:
  team_reward: sum
  eval_stochastic: true
  n_timesteps: 4000000
  n_envs: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95
  ent_coef: 0.01
  marl_gamma: 0.99
  rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer
  agent_id: false
