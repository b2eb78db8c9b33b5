# MAPPG on MPE Spread, 6 agents and 6 landmarks, one shared actor (paper V.B: parameter
# sharing in MPE). The official MAPPO script for Spread (marlbenchmark/on-policy
# onpolicy/scripts/train_mpe_scripts/train_mpe_spread.sh) with num_agents and
# num_landmarks set to 6 and nothing else changed, so this is mappg_spread.yaml (see its
# header for every value and where it comes from) with N: 6: the same 3200 env steps
# per update (128 threads x 25 steps), 10 epochs, one minibatch, lr 7e-4, the same
# networks and aux phase, and its 20M-step budget.
mappg-spread-6:
  base: mappg_spread.yaml
  config:
    env_config:
      N: 6
