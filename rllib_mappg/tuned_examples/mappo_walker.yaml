# MAPPO on Multi-Agent MuJoCo Walker2d 2x3: mappg_walker.yaml with the aux phase off.
# Every other setting (HARL's tuned MAPPO policy phase, the paper's network, one actor
# per agent, 10M env steps; see that file's header) is the MAPPG file's.
# Measured with this file at 10M (results/table2, 2-core machine, greedy last 10
# evaluations): MAPPG 5,245.9 +- 275.5 (2 seeds), MAPPO 1,451.9 +- 488.6 (3 seeds);
# HARL's published MAPPO (Walker2d-v2, read off its figure) about 5,000.
mappo-walker2d-2x3:
  base: mappg_walker.yaml
  run: MAPPO
  config:
    use_aux_phase: false
