# MAPPG on Spread-3 over 5 seeds (the paper reports 5 seeds per task), two trials at a time
# on 2 cores (num_env_runners 0: one process per trial). Settings as ../mappg_spread_quick.yaml.
mappg-spread-3-seeds:
  run: MAPPG
  env: mpe
  stop:
    num_env_steps_sampled_lifetime: 100000
  config:
    env_config: {scenario: simple_spread_v3, N: 3}
    train_batch_size_per_learner: 1600
    num_epochs: 10
    aux_interval: 4
    md_anneal_timesteps: 100000
    num_env_runners: 0
    num_envs_per_env_runner: 8
    seed: {grid_search: [0, 1, 2, 3, 4]}
