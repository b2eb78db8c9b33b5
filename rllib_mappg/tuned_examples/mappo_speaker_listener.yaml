# MAPPO on MPE Speaker-Listener: mappg_speaker_listener.yaml with the aux phase off.
mappo-speaker-listener:
  base: mappg_speaker_listener.yaml
  run: MAPPO
  config:
    use_aux_phase: false
