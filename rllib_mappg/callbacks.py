"""Episode metrics in the cooperative (team-reward) convention."""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback

#: Key under ``result["env_runners"]`` of the mean team return per episode.
TEAM_RETURN_KEY = "team_episode_return_mean"


class TeamReturnCallback(RLlibCallback):
    """Logs the team return: the sum over an episode of the team reward.

    Every agent of the package's envs receives the same team reward, so RLlib's
    ``episode_return_mean`` (summed over agents) is ``n_agents`` times the team
    return. ``team_episode_return_mean`` is the number to compare with the MAPPO
    and HARL papers (see docs/results.md, "Return conventions").
    """

    def on_episode_end(self, *, episode, prev_episode_chunks=None, metrics_logger=None,
                       **kwargs) -> None:
        if metrics_logger is None:
            return
        # An episode cut across sample() calls arrives as its last chunk plus the
        # earlier chunks.
        returns = episode.get_return() + sum(c.get_return() for c in prev_episode_chunks or [])
        n_agents = max(1, len(episode.agent_episodes))
        metrics_logger.log_value(TEAM_RETURN_KEY, returns / n_agents, reduce="mean", window=100)
