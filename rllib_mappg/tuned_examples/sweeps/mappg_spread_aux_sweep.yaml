# Grid sweep over the aux-phase cadence K_aux and the final mirror-descent step size t_end
# on Spread-3 (6 trials): ../mappg_spread_quick.yaml with those two searched. On 2 cores
# each trial runs in one process (num_env_runners 0, 8 envs), so Tune runs two trials at
# a time.
mappg-spread-3-aux-sweep:
  base: ../mappg_spread_quick.yaml
  config:
    aux_interval: {grid_search: [2, 4, 8]}
    md_t_end: {grid_search: [0.05, 0.2]}
    num_env_runners: 0
    num_envs_per_env_runner: 8
    seed: 0
