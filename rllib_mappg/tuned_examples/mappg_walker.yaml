# MAPPG on Multi-Agent MuJoCo Walker2d 2x3, one actor per agent (paper V.C: no
# parameter sharing in MAMuJoCo), 10M env steps (paper V.C).
# Policy-phase values: PKU-MARL/HARL tuned_configs/mamujoco/Walker2d-v2-2x3/mappo/config.json
# (lr and critic_lr 1e-3 with linear decay to 0 over the 10M budget, ppo_epoch 5,
# 2 minibatches, clip 0.05 for the ratio and the value clip, entropy_coef 0, ValueNorm,
# Huber delta 10, max_grad_norm 10, opti_eps 1e-5, orthogonal init, initial action std
# sigmoid(1) * 0.5 = 0.37 (log_std_init -1.0), episode limit 1000 with proper time
# limits (bootstrap), gamma 0.99, gae_lambda 0.95); 20 rollout threads x 200 steps
# there, 4000 env steps per update here. The paper leaves these open.
# Observation: the paper's MaMuJoCo follows the HAPPO paper's specification, whose
# code (and HARL's) gives every agent the whole robot state plus a one-hot agent id,
# each vector normalised by its own mean and std, whatever agent_obsk says
# (observation_rule: happo); mappg_walker_partial.yaml keeps gymnasium-robotics'
# partial observation (agent_obsk 0).
# Kept from the paper instead of HARL: one actor per agent (V.C; HARL shares), and the
# actor MLP 2x64 + GRU (footnote 1; HARL: MLP [128,128,128], no RNN).
# Aux phase: as mappg_spread.yaml (own Adam for the actors' aux steps: measured on
# Spread-3 only; m = 2 aux epochs, measured on both), t_k annealed over the 10M budget.
# Measured with this file and mappo_walker.yaml at 10M (results/table2, 2-core
# machine, greedy last 10 evaluations, 3 seeds each): MAPPG 4,349.3 +- 1,565.0, MAPPO
# 1,451.9 +- 488.6, from an evaluator that kept the short episodes (low where walkers
# fall); HARL's published MAPPO (Walker2d-v2, read off its figure) about 5,000.
# `rllib evaluate` on this file's checkpoints at 1M (results/greedy_walker, 10 episodes,
# seeds 0 and 1): greedy 1,044.8 / 649.4, sampled (--explore) 1,100.8 / 773.9.
mappg-walker2d-2x3:
  run: MAPPG
  env: mamujoco
  stop:
    num_env_steps_sampled_lifetime: 10000000
  config:
    env_config:
      scenario: Walker2d
      agent_conf: 2x3
      observation_rule: happo
      max_episode_steps: 1000
    share_policy: false
    # [env steps, lr] pairs: linear decay (HARL's use_linear_lr_decay).
    lr: [[0, 0.001], [10000000, 0.0]]
    adam_eps: 1.0e-5
    gamma: 0.99
    lambda: 0.95
    clip_param: 0.05
    vf_clip_param: 0.05
    entropy_coeff: 0.0
    grad_clip: 10.0
    use_huber: true
    huber_delta: 10.0
    num_epochs: 5
    train_batch_size_per_learner: 4000
    minibatch_size: 2000
    model_config:
      hidden: [64, 64]
      gru_hidden: 64
      max_seq_len: 10
      log_std_init: -1.0
      orthogonal_init: true
    use_aux_phase: true
    aux_interval: 4
    aux_epochs: 2
    aux_critic_epochs: 2
    aux_optimizer: separate
    aux_kl: mirror_descent
    md_t_start: 1.0
    md_t_end: 0.1
    md_anneal_timesteps: 10000000
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
