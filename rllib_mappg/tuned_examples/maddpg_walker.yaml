# MADDPG on Multi-Agent MuJoCo Walker2d 2x3, one actor per agent (paper V.C: no
# parameter sharing in MAMuJoCo), 2M env steps (paper V.C: off-policy runs get 2M
# against the on-policy 10M; its plots stretch them x5).
# Values as maddpg_spread.yaml (EPyMARL's maddpg.yaml; actor 2 x 400 from the paper's
# footnote 1), except what continuous actions need and EPyMARL's discrete-only MADDPG
# does not give: deterministic tanh actors with Gaussian exploration noise of std 0.1
# in [-1, 1] units (DDPG's and FACMAC's value), constant; the HAPPO paper's observation
# as mappg_walker.yaml (observation_rule: happo); 1000-step episodes (buffer 1,250,000
# transitions = 1,250 episodes; batch 400 transitions; one update per 25 env steps as
# on MPE).
maddpg-walker2d-2x3:
  run: MADDPG
  env: mamujoco
  stop:
    num_env_steps_sampled_lifetime: 2000000
  config:
    env_config:
      scenario: Walker2d
      agent_conf: 2x3
      observation_rule: happo
      max_episode_steps: 1000
    share_policy: false
    lr: 0.0005
    gamma: 0.99
    tau: 0.01
    reg: 0.001
    standardise_rewards: true
    grad_clip: 10.0
    replay_buffer_capacity: 1250000
    train_batch_size_per_learner: 400
    env_steps_per_iteration: 1600
    updates_per_iteration: 64
    learning_starts: 4000
    exploration_noise_std: 0.1
    exploration_noise_final_std: 0.1
    model_config:
      actor_hidden: [400, 400]
      critic_hidden: [128, 128]
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
