# MAPPG on Multi-Agent MuJoCo Walker2d 2x3 with PKU-MARL/HARL's tuned MAPPO settings
# (tuned_configs/mamujoco/Walker2d-v2-2x3/mappo/config.json) wherever they are a config
# choice here; mappo_walker_harl.yaml (this file with the aux phase off) is the
# side-by-side run against HARL's own code (results/mamujoco/).
# Over mappg_walker.yaml (which already has HARL's policy phase, learning rates, clip,
# epochs, minibatches, ValueNorm, Huber loss, time-limit bootstrapping and the
# observation rule): one actor shared by both agents (share_param true; the one-hot
# agent id is in each observation), HARL's MLP 3x128 with ReLU, LayerNorm after every
# layer and on the raw input (feature normalisation) for the actor and the critic, no
# GRU in the actor (use_recurrent_policy false), and 20 envs x 200 steps per update.
# The Gaussian's std is HARL's 0.5 * sigmoid(parameter) (std_sigmoid_max 0.5), started
# at exp(-1.0) = 0.37 as HARL's sigmoid(1.0) * 0.5. As in HARL, the critic and the
# actor have Adam optimisers of their own. The aux phase is mappg_walker.yaml's; with no GRU, V_aux reads the
# trunk's features of the global state.
mappg-walker2d-2x3-harl:
  base: mappg_walker.yaml
  config:
    share_policy: true
    model_config:
      input_size: 128
      hidden: [128, 128]
      gru_hidden: 0
      critic_hidden: [128, 128, 128]
      layer_norm: true
      std_sigmoid_max: 0.5
    # Rows of the shared actor's batch (both agents': 8,000 per update): HARL's 2
    # minibatches of a shared actor's concatenated data. (mappg_walker.yaml's 2,000 is
    # per agent's module; kept with sharing, it would make 4 actor and critic steps
    # per epoch.)
    minibatch_size: 4000
    # HARL logs the mean return of the episodes each update finished (~4 here); the
    # team return over the last 10 episodes stays as close to that as RLlib's
    # smoothing allows (its default 100 episodes span ~25 updates).
    metrics_num_episodes_for_smoothing: 10
    num_env_runners: 2
    num_envs_per_env_runner: 10
