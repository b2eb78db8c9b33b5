"""The package's algorithms, one folder each in RLlib's layout (``ray/rllib/algorithms/ppo/``):
the config and the algorithm, the learner, and the torch learner and RL modules."""
