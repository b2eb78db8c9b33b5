# MAPPO on MPE Spread, 3 agents: mappg_spread.yaml with the aux phase off. Every
# other setting (the official MAPPO code's policy phase, network and budget; see that
# file's header) is the MAPPG file's, so the two differ only in the aux phase.
mappo-spread-3:
  base: mappg_spread.yaml
  run: MAPPO
  config:
    use_aux_phase: false
