# MADDPG on MPE Spread, 8 agents: maddpg_spread.yaml (EPyMARL's MADDPG values; see its
# header) with N: 8. Budget: a fifth of the on-policy 20M (the paper's off-policy
# convention on MaMuJoCo, V.C, applied to MPE here).
maddpg-spread-8:
  base: maddpg_spread.yaml
  config:
    env_config:
      N: 8
