# MAPPO (MAPPG with the aux phase off) on MPE Spread, 3 agents, one shared actor (paper V.B: parameter sharing in MPE).
# Policy-phase values: marlbenchmark/on-policy onpolicy/scripts/train_mpe_scripts/
# train_mpe_spread.sh (ppo_epoch 10, lr 7e-4, critic_lr 7e-4, num_mini_batch 1,
# episode_length 25, 128 rollout threads = 3200 env steps per update, data_chunk_length 10,
# hidden 64, GRU, ValueNorm, Huber delta 10, max_grad_norm 10, clip 0.2,
# entropy_coef 0.01, gamma 0.99, gae_lambda 0.95, opti_eps 1e-5) and its 20M-step budget.
# Network details of the official code (onpolicy/algorithms/utils): Tanh (the script's
# --use_ReLU is a store_false flag), LayerNorm after every layer and on the GRU output,
# orthogonal init, two layers before the GRU (input layer + hidden [64]). The 25-step
# limit is terminal there (use_proper_time_limits False) with a recurrent critic that
# can tell the time; here: bootstrap_time_limit false, time_in_state in the critic's
# global state, and the same recurrent critic (critic_gru_hidden 64 after the
# critic's two 64-wide layers). Chosen by the ablations in results/parity/ (network +
# time-limit rule together matched the official curve to 500k; the recurrent critic
# then gained 3-4 at 250k-750k over the MLP critic).
# Aux-phase values: the paper gives none; K_aux and m follow PPG's structure (E_aux 6,
# beta_clone 1.0) scaled to MAPPO's shorter policy phases; t_k 1 -> 0.1 (paper IV.C:
# "slowly decreases from 1 to near 0") over the whole budget. The actors' aux steps
# use an Adam of their own (PPG's arrangement): through the policy phase's Adam they
# slowed learning (results/parity/README.md, "Why MAPPG trailed MAPPO").
mappo-spread-3:
  run: MAPPO
  env: mpe
  stop:
    num_env_steps_sampled_lifetime: 20000000
  config:
    env_config:
      scenario: simple_spread_v3
      N: 3
      time_in_state: true
    share_policy: true
    lr: 0.0007
    gamma: 0.99
    lambda: 0.95
    bootstrap_time_limit: false
    adam_eps: 1.0e-5
    clip_param: 0.2
    vf_clip_param: 0.2
    entropy_coeff: 0.01
    grad_clip: 10.0
    use_huber: true
    huber_delta: 10.0
    num_epochs: 10
    train_batch_size_per_learner: 3200
    minibatch_size: null
    model_config:
      hidden: [64]
      gru_hidden: 64
      max_seq_len: 10
      activation: tanh
      layer_norm: true
      orthogonal_init: true
      critic_gru_hidden: 64
    use_aux_phase: false
    aux_interval: 4
    aux_epochs: 2
    aux_critic_epochs: 2
    aux_optimizer: separate
    aux_kl: mirror_descent
    md_t_start: 1.0
    md_t_end: 0.1
    md_anneal_timesteps: 20000000
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
