"""The torch learner's setup."""

import pytest


def test_auto_learner_threads_count_the_cpus_reserved_for_updates(monkeypatch):
    import os

    from rllib_mappg import MAPPGConfig, MADDPGConfig
    from rllib_mappg.multi_agent_config import learner_torch_threads

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)), raising=False)
    config = MAPPGConfig()
    assert config.torch_threads_per_learner == "auto"
    # Defaults: driver 1 CPU + 2 runners x 0.5, idle while the learner updates.
    assert learner_torch_threads(config) == 2
    config.env_runners(num_env_runners=3, num_cpus_per_env_runner=1)
    assert learner_torch_threads(config) == 4
    config.env_runners(num_env_runners=8)
    assert learner_torch_threads(config) == 4  # never more than the cores
    # Fractional layouts that share cores with other trials: one thread.
    config.env_runners(num_env_runners=0).resources(num_cpus_for_main_process=0.9)
    assert learner_torch_threads(config) == 1
    # Remote learners: their own bundle.
    config.learners(num_learners=2, num_cpus_per_learner=2)
    assert learner_torch_threads(config) == 2
    config.learners(num_cpus_per_learner="auto")
    assert learner_torch_threads(config) == 1
    for explicit in (3, None):
        assert learner_torch_threads(MAPPGConfig().training(torch_threads_per_learner=explicit)) == explicit
    assert MADDPGConfig().torch_threads_per_learner == 1
    with pytest.raises(ValueError, match=r"torch_threads_per_learner must be an int >= 1 \(or 'auto' or None\)"):
        MAPPGConfig().environment("mpe").training(torch_threads_per_learner="two").validate()
