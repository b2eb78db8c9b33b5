# MAPPO on MPE Reference: mappg_reference.yaml with the aux phase off.
mappo-reference:
  base: mappg_reference.yaml
  run: MAPPO
  config:
    use_aux_phase: false
