# MADDPG on MPE Speaker-Listener: maddpg_spread.yaml (EPyMARL's MADDPG values; see its
# header) with separate actors (the speaker's and listener's action spaces differ).
# Budget: a fifth of the on-policy 2M (the paper's off-policy convention on MaMuJoCo,
# V.C, applied to MPE here).
maddpg-speaker-listener:
  base: maddpg_spread.yaml
  stop:
    num_env_steps_sampled_lifetime: 400000
  config:
    env_config:
      scenario: simple_speaker_listener_v4
      N: null
    share_policy: false
