# MAPPO on Walker2d 2x3 with partial observation: mappg_walker_partial.yaml with the
# aux phase off.
mappo-walker2d-2x3-partial:
  base: mappg_walker_partial.yaml
  run: MAPPO
  config:
    use_aux_phase: false
