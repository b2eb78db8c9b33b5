# MADDPG on MPE Spread, 3 agents, one shared actor (paper V.B: every algorithm shares
# the actor on MPE; agent id in the observation, EPyMARL's obs_agent_id).
# Values: EPyMARL src/config/algs/maddpg.yaml (the MAPPG paper's MADDPG baseline "follows
# the EPyMARL framework"): buffer 50,000 episodes (x 25 steps = 1,250,000 transitions),
# batch 16 episodes (= 400 transitions, drawn uniformly here rather than as whole
# episodes: the actors are feed-forward, so only the transitions matter), lr 5e-4 for
# actors and critic, tau 0.01 (target_update_interval_or_tau), reg 0.001,
# standardise_rewards, critic hidden 128 (two layers), grad_norm_clip 10 and gamma 0.99
# (EPyMARL's defaults), one update per episode collected (64 updates per 64 episodes
# here). Disagreement: EPyMARL's actor is hidden_dim 128; the paper's footnote 1 gives
# MADDPG's actor as 2 x 400, which is used (the paper wins where they differ).
# Budget: the paper gives off-policy runs a fifth of the on-policy env steps (V.C);
# 4M here against MAPPO's 20M on Spread.
maddpg-spread-3:
  run: MADDPG
  env: mpe
  stop:
    num_env_steps_sampled_lifetime: 4000000
  config:
    env_config:
      scenario: simple_spread_v3
      N: 3
      agent_id_in_obs: true
    share_policy: true
    lr: 0.0005
    gamma: 0.99
    tau: 0.01
    reg: 0.001
    gumbel_temperature: 1.0
    standardise_rewards: true
    grad_clip: 10.0
    replay_buffer_capacity: 1250000
    train_batch_size_per_learner: 400
    env_steps_per_iteration: 1600
    updates_per_iteration: 64
    learning_starts: 400
    model_config:
      actor_hidden: [400, 400]
      critic_hidden: [128, 128]
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
