# MAPPO on MPE Spread, 8 agents: mappg_spread8.yaml with the aux phase off.
mappo-spread-8:
  base: mappg_spread8.yaml
  run: MAPPO
  config:
    use_aux_phase: false
