# MADDPG on MPE Reference: maddpg_spread.yaml (EPyMARL's MADDPG values; see its header)
# with the scenario changed. Budget: a fifth of the on-policy 3M (the paper's off-policy
# convention on MaMuJoCo, V.C, applied to MPE here). mpe2's joint Discrete(50) action,
# unlike mappg_reference.yaml's factored one: this MADDPG's actor serves Discrete only.
maddpg-reference:
  base: maddpg_spread.yaml
  stop:
    num_env_steps_sampled_lifetime: 600000
  config:
    env_config:
      scenario: simple_reference_v3
      N: null
