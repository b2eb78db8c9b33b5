"""MAPPG and MAPPO: ``mappg.py`` (configs and algorithms), ``mappg_learner.py`` (the
learner connector and the aux buffer), ``torch/`` (the torch learner, the aux phase,
the actor and the centralised critic)."""
