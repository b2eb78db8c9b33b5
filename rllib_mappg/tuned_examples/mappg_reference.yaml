# MAPPG on MPE Reference: two agents, each told (by the other) which landmark to reach,
# one shared actor (paper V.B: parameter sharing in MPE).
# Policy-phase values: marlbenchmark/on-policy onpolicy/scripts/train_mpe_scripts/
# train_mpe_reference.sh, which differs from train_mpe_spread.sh (mappg_spread.yaml's
# source: see its header) only in ppo_epoch 15 instead of 10 and a 3M-step budget (it
# shares the policy: no --share_policy flag). So this is mappg_spread.yaml with those
# changed; the aux phase as on Spread-3, t_k annealed over the 3M steps.
# Actions as the official env gives them: a move and a word from two independent
# categoricals (MultiDiscrete([5, 10])), not mpe2's joint Discrete(50). With the joint
# action MAPPO trailed the official code in the middle of the run (training team return
# at 500k / 1M: -20.9 / -15.1 over 3 seeds, official -15.1 / -10.4 over 2); factored, its
# 3 seeds -18.9 / -10.8, the official curve's. Table I here, 3M, greedy last 10
# evaluations over 3 seeds: MAPPG -9.6 ± 0.2, MAPPO -9.5 ± 0.4, official -9.4 ± 0.1 over 2
# (results/table1/README.md).
mappg-reference:
  base: mappg_spread.yaml
  stop:
    num_env_steps_sampled_lifetime: 3000000
  config:
    env_config:
      scenario: simple_reference_v3
      N: null
      factored_actions: true
    num_epochs: 15
    md_anneal_timesteps: 3000000
