"""The team return: per-agent share of the episode return, over RLlib's smoothing window."""

from types import SimpleNamespace

import pytest

from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

from rllib_mappg.callbacks import TeamReturnCallback
from rllib_mappg.names import TEAM_RETURN_KEY


def episode(ret, n_agents=2):
    return SimpleNamespace(get_return=lambda: ret, agent_episodes={i: None for i in range(n_agents)})


@pytest.mark.parametrize("window,expected", [(2, (30 + 50) / 2), (None, (10 + 30 + 50) / 3)])
def test_team_return_is_over_the_configured_smoothing_window(window, expected):
    logger = MetricsLogger()
    runner = None if window is None else SimpleNamespace(
        config=SimpleNamespace(metrics_num_episodes_for_smoothing=window))
    cb = TeamReturnCallback()
    # Two agents, each with the team reward: RLlib's return is twice the team return.
    for ret in (20.0, 60.0, 100.0):
        cb.on_episode_end(episode=episode(ret), metrics_logger=logger, env_runner=runner)
    assert logger.peek(TEAM_RETURN_KEY) == pytest.approx(expected)


def test_an_episode_cut_across_samples_adds_its_earlier_chunks():
    logger = MetricsLogger()
    TeamReturnCallback().on_episode_end(episode=episode(6.0, 3), metrics_logger=logger,
                                        prev_episode_chunks=[episode(3.0, 3)])
    assert logger.peek(TEAM_RETURN_KEY) == pytest.approx(3.0)
