"""Episode metrics in the cooperative (team-reward) convention."""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback

from rllib_mappg.names import (  # noqa: F401 (TEAM_RETURN_KEY re-exported)
    EVALUATION_EPISODE_LENS_KEY, EVALUATION_TEAM_RETURNS_KEY, TEAM_RETURN_KEY)


class TeamReturnCallback(RLlibCallback):
    """Logs the team return: the sum over an episode of the team reward.

    Every agent of the package's envs receives the same team reward, so RLlib's
    ``episode_return_mean`` (summed over agents) is ``n_agents`` times the team
    return. ``team_episode_return_mean`` is the number to compare with the MAPPO
    and HARL papers (see docs/results.md, "Return conventions"). It is a mean over
    the last ``metrics_num_episodes_for_smoothing`` episodes (RLlib's option, default
    100), like RLlib's own episode metrics: with 1,000-step MaMuJoCo episodes, 100
    episodes span ~25 iterations of 4,000 env steps, so a study set beside per-update
    returns (as the official MAPPO and HARL codes log them) sets it lower.
    """

    def on_episode_end(self, *, episode, prev_episode_chunks=None, metrics_logger=None,
                       env_runner=None, **kwargs) -> None:
        if metrics_logger is None:
            return
        # An episode cut across sample() calls arrives as its last chunk plus the
        # earlier chunks.
        returns = episode.get_return() + sum(c.get_return() for c in prev_episode_chunks or [])
        n_agents = max(1, len(episode.agent_episodes))
        config = getattr(env_runner, "config", None)
        window = getattr(config, "metrics_num_episodes_for_smoothing", None) or 100
        metrics_logger.log_value(TEAM_RETURN_KEY, returns / n_agents, reduce="mean", window=window)
        if getattr(config, "in_evaluation", False):
            # An evaluation's result lists each of its episodes (in the order they
            # ended), so that a score can be checked episode by episode.
            length = len(episode) + sum(len(c) for c in prev_episode_chunks or [])
            metrics_logger.log_value(EVALUATION_TEAM_RETURNS_KEY, float(returns / n_agents),
                                     reduce="item_series")
            metrics_logger.log_value(EVALUATION_EPISODE_LENS_KEY, length, reduce="item_series")
