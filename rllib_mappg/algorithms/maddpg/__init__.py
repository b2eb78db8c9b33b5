"""MADDPG, the paper's off-policy baseline: ``maddpg.py`` (config and algorithm) and
``torch/`` (its torch learner and RL modules)."""
