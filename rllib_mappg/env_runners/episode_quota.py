"""A vector env that starts at most n episodes: unbiased ``sample(num_episodes=n)`` in
RLlib's stock sampling loop.

RLlib's ``MultiAgentEnvRunner._sample(num_episodes=n)`` steps all sub-envs, restarts each
one as its episode ends, and returns at the n-th episode to *end*. With several sub-envs
the episodes that end early are kept and the long ones dropped; where short episodes are
the bad ones (a walker that falls), the mean return is biased low. The package's lean
runner starts exactly n episodes and waits for all of them; ``SeededMultiAgentEnvRunner``
gets the same rule from the stock loop by sampling through :class:`EpisodeQuotaVectorEnv`:
once n episodes have started, a sub-env whose episode ends is not reset again but frozen
(its last observation, zero rewards, never done), so the loop's n-th ended episode is the
last of the n that started.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np

from rllib_mappg.envs.vector_mpe_env import IDLE, step_sub_envs

__all__ = ["EpisodeQuotaVectorEnv"]


class EpisodeQuotaVectorEnv:
    """``vector_env`` (a ``SyncVectorMultiAgentEnv``, next-step auto-reset) for one
    ``sample(num_episodes=quota)`` call of the stock loop.

    Its ``reset`` starts an episode in the first ``quota`` sub-envs (all are reset, as
    the stock loop needs an observation from each); a sub-env past the quota, and one
    whose episode ended after ``quota`` episodes started, is frozen: each step returns
    its last observation with zero rewards and no episode end, and the sub-env itself
    is neither stepped nor reset. The stock loop acts for frozen sub-envs too and counts
    their steps in its ``num_env_steps_sampled``; their episodes never end, so no
    callback, metric or returned episode sees them. Everything else is the wrapped
    env's (attribute access is passed through).
    """

    def __init__(self, vector_env: Any, quota: int) -> None:
        self.vector_env, self.quota = vector_env, int(quota)
        self.num_envs = vector_env.num_envs
        self._frozen = np.zeros(self.num_envs, dtype=bool)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._last: List[tuple] = [({}, {})] * self.num_envs
        self.started = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.vector_env, name)

    def reset(self, *, seed: Optional[Any] = None, options: Optional[Dict] = None):
        obs, infos = self.vector_env.reset(seed=seed, options=options)
        self.started = min(self.quota, self.num_envs)
        self._frozen[:] = np.arange(self.num_envs) >= self.started
        self._ended[:] = False
        self._last = [(o, {}) for o in obs]
        return obs, infos

    def step(self, actions: List[Dict[Any, Any]]):
        requests: List[Any] = []
        for i, action in enumerate(actions):
            if self._ended[i] and not self._frozen[i]:
                if self.started < self.quota:
                    self.started += 1
                else:
                    self._frozen[i] = True
            requests.append(IDLE if self._frozen[i] else None if self._ended[i] else action)
        results = step_sub_envs(self.vector_env, requests)
        out = [], [], [], [], []
        for i, (request, result) in enumerate(zip(requests, results)):
            if request is IDLE:
                obs, _ = self._last[i]
                rewards = {a: 0.0 for a in obs}
                flags = {**{a: False for a in obs}, "__all__": False}
                row = (obs, rewards, flags, dict(flags), {})
            elif request is None:  # as SyncVectorMultiAgentEnv's next-step auto-reset
                obs, infos = result
                agents = self.vector_env.envs[i].unwrapped.possible_agents
                flags = {**{a: False for a in agents}, "__all__": False}
                row = (obs, {a: 0.0 for a in agents}, flags, dict(flags), infos)
            else:
                row = result
            self._last[i] = (row[0], row[4])
            self._ended[i] = bool(row[2].get("__all__") or row[3].get("__all__"))
            for column, value in zip(out, row):
                column.append(value)
        return (out[0],) + tuple(np.array(c, dtype=object) for c in out[1:])
