# MADDPG on MPE Spread, 6 agents: maddpg_spread.yaml (EPyMARL's MADDPG values; see its
# header) with N: 6. Budget: a fifth of the on-policy 20M (the paper's off-policy
# convention on MaMuJoCo, V.C, applied to MPE here).
maddpg-spread-6:
  base: maddpg_spread.yaml
  config:
    env_config:
      N: 6
