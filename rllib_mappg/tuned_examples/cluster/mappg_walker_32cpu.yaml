# MAPPG on Walker2d 2x3 for a Ray cluster with 32 CPUs (e.g. a head node and a few
# workers; see README "Running on a Ray cluster"). The same run as
# ../mappg_walker.yaml, sampled 12x wider and learned on 4 learners:
# - scaled: num_env_runners (2 -> 24, one CPU each), num_learners (0 -> 4, one CPU
#   each; set num_gpus_per_learner: 1 instead where the nodes have GPUs);
# - per learner (RLlib's batch options are per learner): train_batch_size_per_learner
#   4000 -> 1000 and minibatch_size 2000 -> 500, so each update still sees 4000 env
#   steps in 2 minibatches of 2000 (the learners' gradients are averaged);
# - unchanged: everything that defines the algorithm (lr schedule, epochs, clips,
#   aux cadence in iterations, t_k over env steps, the network), so learning per env
#   step matches the 2-core run while wall time per iteration drops.
# 24 runners x 8 envs: 192 envs, ~21 steps per env per iteration (episodes of 1000
# steps span iterations; chunk ends bootstrap from the critic).
# CPUs: 24 runners + 4 learners + the driver = 29 of 32.
mappg-walker2d-2x3-32cpu:
  base: ../mappg_walker.yaml
  config:
    train_batch_size_per_learner: 1000
    minibatch_size: 500
    num_learners: 4
    num_cpus_per_learner: 1
    num_env_runners: 24
    num_cpus_per_env_runner: 1
    num_envs_per_env_runner: 8
