"""The one list of the package's algorithms, and what reads it."""

import pytest

from rllib_mappg.registry import ALGORITHMS, algorithm_class


def test_every_listed_algorithm_resolves_to_its_class_and_config():
    import rllib_mappg
    from rllib_mappg.cli import RUNNABLE

    assert set(ALGORITHMS) == {"MAPPG", "MAPPO", "MADDPG"}
    assert RUNNABLE == tuple(ALGORITHMS)
    for name in ALGORITHMS:
        cls = algorithm_class(name)
        assert cls.__name__ == name and getattr(rllib_mappg, name) is cls
        assert cls.get_default_config().algo_class is cls
        assert type(cls.get_default_config()) is getattr(rllib_mappg, f"{name}Config")


def test_unknown_algorithm_names_the_known_ones():
    with pytest.raises(ValueError, match="Unknown algorithm 'PPO'; this package runs MAPPG, MAPPO, MADDPG"):
        algorithm_class("PPO")
