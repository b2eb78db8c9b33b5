# MAPPO on Multi-Agent MuJoCo Walker2d 2x3 with PKU-MARL/HARL's tuned MAPPO settings
# where they are a config choice here (shared MLP 3x128 actor, no GRU, 20 envs x 200
# steps per update; see mappg_walker_harl.yaml's header): mappg_walker_harl.yaml with
# the aux phase off, the side-by-side run against HARL's own code (results/mamujoco/).
mappo-walker2d-2x3-harl:
  base: mappg_walker_harl.yaml
  run: MAPPO
  config:
    use_aux_phase: false
