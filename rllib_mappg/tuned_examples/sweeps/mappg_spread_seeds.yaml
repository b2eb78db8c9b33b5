# MAPPG on Spread-3 over 5 seeds (the paper reports 5 seeds per task):
# ../mappg_spread_quick.yaml, two trials at a time on 2 cores (num_env_runners 0: one
# process per trial, 8 envs).
mappg-spread-3-seeds:
  base: ../mappg_spread_quick.yaml
  config:
    num_env_runners: 0
    num_envs_per_env_runner: 8
    seed: {grid_search: [0, 1, 2, 3, 4]}
