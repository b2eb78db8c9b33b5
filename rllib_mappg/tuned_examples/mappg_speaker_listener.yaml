# MAPPG on MPE Speaker-Listener: a speaker that sees the goal landmark's colour and
# can only talk, a listener that hears it and must reach the landmark.
# Policy-phase values: marlbenchmark/on-policy onpolicy/scripts/train_mpe_scripts/
# train_mpe_comm.sh, which differs from train_mpe_spread.sh (mappg_spread.yaml's source:
# see its header) only in ppo_epoch 15 instead of 10, separate policies (the script's
# --share_policy is a store_false flag, and the speaker's and listener's action spaces
# differ anyway) and a 2M-step budget. So this is mappg_spread.yaml with those three
# changed; the aux phase as on Spread-3, t_k annealed over the 2M steps.
mappg-speaker-listener:
  base: mappg_spread.yaml
  stop:
    num_env_steps_sampled_lifetime: 2000000
  config:
    env_config:
      scenario: simple_speaker_listener_v4
      N: null
    share_policy: false
    num_epochs: 15
    md_anneal_timesteps: 2000000
