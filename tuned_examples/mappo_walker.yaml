# MAPPO (MAPPG with the aux phase off) on Multi-Agent MuJoCo Walker2d 2x3, one actor per agent (paper V.C: no parameter
# sharing in MAMuJoCo), 10M env steps (paper V.C; HARL tuned_configs mamujoco).
# Policy-phase values: PKU-MARL/HARL tuned_configs for MAPPO on Walker2d 2x3 (lr 1e-3,
# ppo_epoch 5, 2 minibatches, clip 0.05, ValueNorm, Huber delta 10, max_grad_norm 10,
# episode limit 1000; gamma 0.99, gae_lambda 0.95); 20 rollout threads x 200 steps there,
# 4000 env steps per update here. Entropy 0.01 is MAPPO's default. HARL's actor is an
# MLP [128,128,128] without RNN; we keep the paper's MLP 2x64 + GRU (footnote 1).
# Aux phase: as mappg_spread.yaml, t_k annealed over the 10M budget.
mappo-walker2d-2x3:
  run: MAPPO
  env: mamujoco
  stop:
    num_env_steps_sampled_lifetime: 10000000
  config:
    env_config:
      scenario: Walker2d
      agent_conf: 2x3
      agent_obsk: 1
      max_episode_steps: 1000
    share_policy: false
    lr: 0.001
    gamma: 0.99
    lambda: 0.95
    clip_param: 0.05
    vf_clip_param: 0.2
    entropy_coeff: 0.01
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
      log_std_init: -0.5
    use_aux_phase: false
    aux_interval: 4
    aux_epochs: 4
    aux_critic_epochs: 2
    aux_kl: mirror_descent
    md_t_start: 1.0
    md_t_end: 0.1
    md_anneal_timesteps: 10000000
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
