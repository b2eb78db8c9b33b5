# A short but real MAPPG run for a laptop (README quick start): Spread with 3 agents,
# shared actor, ~100k env steps, a few minutes on 2 cores. Same algorithm settings as
# mappg_spread.yaml except a smaller train batch (1600 env steps, half of MAPPO's 3200)
# for more updates per minute, and t_k annealed over this short budget. Networks, Adam eps
# and the finite-horizon rule as mappg_spread.yaml.
mappg-spread-3-quick:
  run: MAPPG
  env: mpe
  stop:
    num_env_steps_sampled_lifetime: 100000
  config:
    env_config:
      scenario: simple_spread_v3
      N: 3
      time_in_state: true
    share_policy: true
    lr: 0.0007
    bootstrap_time_limit: false
    adam_eps: 1.0e-5
    model_config:
      hidden: [64]
      activation: tanh
      layer_norm: true
      orthogonal_init: true
    entropy_coeff: 0.01
    num_epochs: 10
    train_batch_size_per_learner: 1600
    minibatch_size: null
    use_aux_phase: true
    aux_interval: 4
    aux_epochs: 2
    aux_critic_epochs: 2
    aux_optimizer: separate
    md_t_start: 1.0
    md_t_end: 0.1
    md_anneal_timesteps: 100000
    num_env_runners: 2
    num_cpus_per_env_runner: 0.5
    num_envs_per_env_runner: 32
