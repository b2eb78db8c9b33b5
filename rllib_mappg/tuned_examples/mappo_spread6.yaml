# MAPPO on MPE Spread, 6 agents: mappg_spread6.yaml with the aux phase off.
mappo-spread-6:
  base: mappg_spread6.yaml
  run: MAPPO
  config:
    use_aux_phase: false
