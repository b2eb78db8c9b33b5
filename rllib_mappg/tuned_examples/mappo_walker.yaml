# MAPPO on Multi-Agent MuJoCo Walker2d 2x3: mappg_walker.yaml with the aux phase off.
# Every other setting (HARL's tuned MAPPO policy phase, the paper's network, one actor
# per agent, 10M env steps; see that file's header) is the MAPPG file's.
# Measured at 10M with both files, and HARL's published value: mappg_walker.yaml's header.
mappo-walker2d-2x3:
  base: mappg_walker.yaml
  run: MAPPO
  config:
    use_aux_phase: false
