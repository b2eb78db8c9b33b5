# MAPPO on Multi-Agent MuJoCo Walker2d 2x3: mappg_walker.yaml with the aux phase off.
# Every other setting (HARL's tuned MAPPO policy phase, the paper's network, one actor
# per agent, 10M env steps; see that file's header) is the MAPPG file's.
# Measured at 10M with both files, and HARL's published value: mappg_walker.yaml's header.
# `rllib evaluate` on this file's checkpoints at 1M (results/greedy_walker, 10 episodes):
# the greedy walker walks in seeds 0 and 1 (greedy 922.2 / 567.7, sampled 624.5 / 411.7)
# and falls in seeds 2 and 4242 (greedy 165.8 / 47.2, sampled 585.9 / 396.1): evaluate
# with --explore too. With an MLP actor (--config '{"model_config": {"gru_hidden": 0}}')
# greedy beats sampled in seeds 0-2 (502.9 against 404.1 on average).
mappo-walker2d-2x3:
  base: mappg_walker.yaml
  run: MAPPO
  config:
    use_aux_phase: false
