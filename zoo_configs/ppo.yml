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

# The paper's multi-task game (and other cooperative games with risky optima: climbing,
# penalty-k, 3-agent, heterogeneous action counts). Two pieces, both needed (benchmarks/README.md, "T-PPO and
# risky optima"): an extractor that multiplies the own observation by the previous actions (the
# later agent learns its answer to each earlier choice separately), and an optimistic critic
# (the 0.97-expectile of the return, TD(0) advantages) so that an early agent's risky optimal
# action is judged by what the next agent *can* answer, not by its current exploring policy.
# The critic targets are the only change to PPO (seqmarl.algos.optimistic); tau: 0.5 gives plain
# PPO with the same settings:  -params "rollout_buffer_kwargs:{tau: 0.5}".
matrix-multitask: &risky_optima
  n_timesteps: 20000  # 10,000 real steps of the 2-agent game
  n_envs: 32
  n_steps: 16
  batch_size: 64
  learning_rate: lin_2.2e-3
  n_epochs: 10
  clip_range: 0.1
  gae_lambda: 0.0
  marl_gamma: 0.99
  ent_coef: 0.2
  callbacks:
    - seqmarl.zoo.callbacks.EntropyScheduleCallback: {start: 0.2, end: 0.0, end_fraction: 0.7}
  rollout_buffer_class: seqmarl.algos.optimistic.ExpectileRolloutBuffer
  rollout_buffer_kwargs: {tau: 0.97}
  policy_kwargs:
    features_extractor_class: seqmarl.torch_layers.ActionConditionedExtractor

# One matrix (Claus & Boutilier's climbing game, optimum 11 next to -30 penalties): the same
# settings, a shorter run. Also the game of the optuna search example in the README.
matrix-climbing:
  <<: *risky_optima
  n_timesteps: 6000

# mpe2's cooperative navigation with 3 agents: T-PPO with the attention extractor over the
# previous agents' actions (benchmarks/distill.py's settings, 900,000 sub-steps; its training time:
# benchmarks/README.md, "Distillation").
mpe2/simple_spread_v3: &simple_spread
  n_timesteps: 900000
  env_kwargs: {N: 3}
  # 16 copies x 75 sub-steps (the same 1,200 samples per update as 8 x 150): T-PPO calls the policy
  # n times per real step, and more copies per call bring its wall time per real step near the
  # shared-policy route's (benchmarks/README.md, "What the zoo entries rest on")
  n_envs: 16
  n_steps: 75
  batch_size: 300
  n_epochs: 5
  ent_coef: 0.01
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  # MLP, not AgentAttentionExtractor (the suite's figures: benchmarks/README.md, "What the zoo entries
  # rest on")
  # seqmarl distill: behaviour cloning plus DAgger rounds, a 256 x 256 student (the figures behind
  # these settings: benchmarks/README.md, "What the zoo entries rest on")
  distill: {n_samples: 100000, dagger_iterations: 5, net_arch: [256, 256]}

# mpe2 >= 1.2 names it simple_spread_v4 (the same task and arguments)
mpe2/simple_spread_v4: *simple_spread

# Image observations (20 pistons, 457 x 120 RGB each): kept images in dict mode, SB3's NatureCNN on
# SuperSuit's 84 x 84 resize, rl-zoo's Atari PPO settings (speed and memory: benchmarks/README.md,
# "Image observations"; benchmarks/results/image_envs.json).
butterfly/pistonball_v6:
  env_kwargs: {n_pistons: 20}
  observation_mode: dict
  policy: MultiInputPolicy
  parallel_wrappers:
    - supersuit.resize_v1: {x_size: 84, y_size: 84}
  n_timesteps: 200000
  n_envs: 4
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: lin_2.5e-4
  clip_range: 0.1
  ent_coef: 0.01

# The other image families of butterfly, the same settings (starting points, not tuned). PPO with
# them trains cooperative_pong at 68 sub-steps per CPU second in 0.55 GB (peak resident memory), and
# knights_archers_zombies at 42 in 0.6 GB; without the resize each sub-step carries the whole 280 x 480
# screen (512 x 512 for a knight or archer): 4.6 in 2.75 GB, and 2.2 in 5.1 GB (one torch thread,
# 512 to 1,024 sub-steps on a shared 2-core machine, so per CPU second: its wall clock ran 3 times
# slower). The ids are the installed PettingZoo's: cooperative_pong_v6 from 1.25.5 (v5 before),
# knights_archers_zombies_v11 from 1.25.1 (v10 before).
butterfly/cooperative_pong_v6: &cooperative_pong
  # PettingZoo 1.28 draws the screen the agents observe only in a render mode: without one every
  # observation is black
  env_kwargs: {render_mode: rgb_array}
  observation_mode: dict
  policy: MultiInputPolicy
  parallel_wrappers:
    - supersuit.resize_v1: {x_size: 84, y_size: 84}
  n_timesteps: 500000
  n_envs: 4
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: lin_2.5e-4
  clip_range: 0.1
  ent_coef: 0.01

# the same game and arguments (v6 fixed its termination and bounces)
butterfly/cooperative_pong_v5: *cooperative_pong

# 2 archers and 2 knights who see a 512 x 512 image around themselves; agents that die leave the episode
butterfly/knights_archers_zombies_v11:
  <<: *cooperative_pong
  env_kwargs: {obs_method: image}  # v11's default is a vector of the entities
  n_timesteps: 1000000

# PettingZoo < 1.25.1 (v10's argument for the image; on a newer PettingZoo pass the v11 id)
butterfly/knights_archers_zombies_v10:
  <<: *cooperative_pong
  env_kwargs: {vector_state: false}
  n_timesteps: 1000000

# Level-based foraging and the robotic warehouse (Gymnasium multi-agent envs through
# seqmarl.adapters.gymnasium_ma), with EPyMARL's convention: the team reward is the sum of the
# agents' rewards. Starting points, not tuned.
rware/rware-tiny-2ag-v2: &epymarl
  team_reward: sum
  # evaluated with sampled actions by default (EPyMARL's convention): a greedy policy stalls here
  # (LBF's greedy evaluation scores 0.0 on small budgets); --eval-greedy / enjoy --greedy override it
  eval_stochastic: true
  n_timesteps: 1000000
  # 16 copies x 64 sub-steps (1,024 samples per update, as 8 x 128): fewer policy calls per real
  # step (T-PPO's wall time against the shared route's: benchmarks/README.md, "What the zoo entries
  # rest on"; benchmarks/results/suite_timing.json)
  n_envs: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  ent_coef: 0.01
  marl_gamma: 0.99
  # evaluated with sampled actions (EPyMARL's convention): the teacher's sampled actions as labels
  distill: {rollout: stochastic, n_samples: 50000, dagger_iterations: 3}
  # each agent credited with its own reward (the zoo adds the buffer's callback), and no agent id:
  # RWARE's observation starts with the observer's own position and direction, so one function
  # serves both agents. With the agent id and the team reward (the paper's T-PPO): 0.1 and 0.0
  # shelves per episode at 2M real steps (2 seeds); with these two, 3 seeds of 5 deliver, seed mean
  # 6.92 (benchmarks/results/long_targets.md)
  rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer
  agent_id: false
# LBF 3p: the starting point above (its credit and no agent id set again here, so that the LBF
# entries read whole); 66 sub-steps a multiple of 3, so every rollout holds whole rounds.
# The suite's figures: benchmarks/results/suite.md.
lbf/Foraging-8x8-3p-3f-v3:
  <<: *epymarl
  n_timesteps: 450000  # 150,000 real steps, the suite's budget
  n_steps: 66
  rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer  # + its callback
  agent_id: false

# LBF 8x8-2p-3f: the starting point above, as LBF 3p, so that T-PPO and the shared route (which
# takes the entry's PPO settings) are compared untuned alike. The settings an optuna search found
# for T-PPO (team credit, greedy scores) are benchmarks/results/tune_lbf-2p/best_hyperparams.yml;
# the suite's figures: benchmarks/results/suite.md.
lbf/Foraging-8x8-2p-3f-v3:
  <<: *epymarl
  n_timesteps: 300000  # 150,000 real steps, the suite's budget
  # each agent credited with its own reward, as the shared route trains (the zoo adds the
  # buffer's callback where an entry or an optuna trial leaves it out)
  rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer
  # LBF's observation lists the observer first: no agent id, one function for both agents
  agent_id: false

# LBF 8x8-2p-2f-coop (every food needs both agents): the 2-player entry above, untuned, at the
# budget of the long runs (1M real steps; EPyMARL's on-policy runs train 20M)
lbf/Foraging-8x8-2p-2f-coop-v3:
  <<: *epymarl
  n_timesteps: 2000000  # 1,000,000 real steps
  rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer
  agent_id: false

# Google Research Football, academy 3 vs 1 with keeper (3 players against a defender and the keeper;
# 115-float observations, 19 actions, GRF's scoring + checkpoint rewards summed over the team: the
# paper's Fig. 6 setting). An environment of its own (benchmarks/README.md). Starting point, not tuned.
gfootball/academy_3_vs_1_with_keeper:
  team_reward: sum
  n_timesteps: 900000  # 300,000 real steps
  n_envs: 8
  n_steps: 384  # 128 real steps per copy and update
  batch_size: 768
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  ent_coef: 0.01
  marl_gamma: 0.99

# mpe2's speaker-listener (2 agents, different spaces and roles). Starting point, not tuned.
mpe2/simple_speaker_listener_v4:
  n_timesteps: 200000
  n_envs: 8
  n_steps: 128
  batch_size: 256
  n_epochs: 5
  learning_rate: 5.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  ent_coef: 0.01
  marl_gamma: 0.99

# VMAS balance (3 agents carry a package on a pole; Box actions), trained on VMAS's own batch.
# Starting point, not tuned.
vmas/balance: &vmas
  n_timesteps: 300000
  n_envs: 16
  n_steps: 150
  batch_size: 400
  n_epochs: 5
  learning_rate: 3.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  marl_gamma: 0.99

# VMAS navigation (agents reach their goals, lidar, collisions) and VMAS's port of MPE simple_spread,
# Box actions: balance's settings, not tuned (the BenchMARL side-by-side, benchmarks/README.md).
vmas/navigation: *vmas
vmas/simple_spread: *vmas

# MaMuJoCo HalfCheetah, one joint per agent (Box actions; 1,000-step episodes): 256 real steps
# per copy and update, MuJoCo-style PPO settings. Starting point, not tuned.
mamujoco/HalfCheetah-6x1:
  n_timesteps: 600000
  n_envs: 4
  n_steps: 1536
  batch_size: 768
  n_epochs: 10
  learning_rate: 3.0e-4
  marl_gae_lambda: 0.95  # per real step (gae_lambda = 0.95 ** (1/n) per sub-step)
  marl_gamma: 0.99
  # one 256 x 256 student per joint (shared: false) on 100,000 decisions and 3 DAgger rounds, not one
  # network for all six joints with their ids (the figures: benchmarks/README.md, "What the zoo
  # entries rest on"; benchmarks/results/suite_distill_attempts.jsonl)
  distill: {n_samples: 100000, dagger_iterations: 3, net_arch: [256, 256], shared: false}
