# MAPPG on Walker2d 2x3 with gymnasium-robotics' partial observation: each agent sees
# its own three joints only (agent_obsk 0), the critic the whole robot. Everything
# else is mappg_walker.yaml's (which observes as the HAPPO paper's code does).
mappg-walker2d-2x3-partial:
  base: mappg_walker.yaml
  config:
    env_config:
      observation_rule: mamujoco
      agent_obsk: 0
