# Grid sweep over the aux-phase cadence K_aux and the final mirror-descent step size t_end
# on Spread-3 (6 trials). On 2 cores each trial runs in one process (num_env_runners 0),
# so Tune runs two trials at a time. Other settings as ../mappg_spread_quick.yaml.
mappg-spread-3-aux-sweep:
  run: MAPPG
  env: mpe
  stop:
    num_env_steps_sampled_lifetime: 100000
  config:
    env_config: {scenario: simple_spread_v3, N: 3}
    train_batch_size_per_learner: 1600
    num_epochs: 10
    aux_interval: {grid_search: [2, 4, 8]}
    md_t_end: {grid_search: [0.05, 0.2]}
    md_anneal_timesteps: 100000
    num_env_runners: 0
    num_envs_per_env_runner: 8
    seed: 0
