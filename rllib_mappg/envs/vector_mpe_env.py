"""The numpy MPE as the vector env of an RLlib env runner: all sub-envs in one world.

RLlib 2.61's ``MultiAgentEnvRunner.make_env`` builds every runner's vector env with
``make_vec``, which only knows ``SyncVectorMultiAgentEnv`` over independently made
sub-envs. ``SeededMultiAgentEnvRunner.make_env`` (and so the lean runner) asks
:func:`make_vector_env` first; for ``env="mpe"`` with ``backend="numpy"`` it gets a
:class:`VectorMPEEnv`, whose sub-envs are ordinary ``MPEEnv`` objects sharing one
:class:`~rllib_mappg.envs.vector_mpe.VectorMPEWorld`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from ray.rllib.env.vector.sync_vector_multi_agent_env import SyncVectorMultiAgentEnv

from rllib_mappg.envs.mpe import MPEEnv, make_vector_mpe_world, parse_mpe_config
from rllib_mappg.rllib_internals import envs as rllib_envs

__all__ = ["IDLE", "VectorMPEEnv", "make_vector_env", "step_sub_envs"]

#: A ``step_envs`` request that leaves its sub-env alone (neither reset nor stepped;
#: its result is None): the lean runner's sub-envs idle once a
#: ``sample(num_episodes=n)`` call has started its n episodes.
IDLE = "idle"


def step_sub_envs(vector_env: Any, requests: Sequence[Any]) -> List[Optional[tuple]]:
    """Resets (request None), steps (an action dict) or leaves alone (``IDLE``: result
    None) each sub-env of ``vector_env``: one ``step_envs`` call where it has one (the
    numpy MPE's batched physics), else each sub-env's own ``reset()``/``step()``."""
    step_envs = getattr(vector_env, "step_envs", None)
    if step_envs is not None:
        return step_envs(requests)
    return [None if r is IDLE else env.reset() if r is None else env.step(r)
            for env, r in zip(vector_env.envs, requests)]


class VectorMPEEnv(SyncVectorMultiAgentEnv):
    """``num_envs`` MPE sub-envs stepped with one array operation per physics step.

    A ``SyncVectorMultiAgentEnv`` (same reset/step/auto-reset contract, so the
    sampling loop of RLlib's ``MultiAgentEnvRunner`` works with it unchanged) whose
    ``envs`` are ``MPEEnv`` instances with ``backend="numpy"``, all views of one
    world. :meth:`step` and :meth:`step_envs` first advance every stepping sub-env
    of the world together, then let each ``MPEEnv`` build its own outputs
    (observation dicts, team reward, episode flags and all of the adapter's checks)
    from the staged result.

    The package's runners (``SeededMultiAgentEnvRunner`` and the lean runner) build
    it; RLlib's own ``MultiAgentEnvRunner`` (or any runner that does not override
    ``make_env`` this way) makes one single-env world per sub-env instead: the same
    episodes, without the batching.

    Use one driving style per instance: :meth:`reset`/:meth:`step` (the vector-env
    contract with next-step auto-reset) or :meth:`step_envs` (explicit reset
    requests, as the lean runner drives it); ``step_envs`` does not update the
    auto-reset flags that ``step`` keeps.

    Args:
        env_config: an "mpe" env_config; ``backend`` must be "numpy" (or unset:
            this class is the numpy backend).
        num_envs: the number of sub-envs (>= 1).
    """

    def __init__(self, env_config: Mapping[str, Any] | None, num_envs: int) -> None:
        cfg = dict(env_config or {})
        if cfg.get("backend", "numpy") != "numpy":
            raise ValueError(f"VectorMPEEnv is the numpy backend; env_config has backend={cfg['backend']!r}.")
        cfg["backend"] = "numpy"
        self.world = make_vector_mpe_world(parse_mpe_config(cfg), int(num_envs))
        views = [MPEEnv(cfg, vector_world=self.world, index=i) for i in range(int(num_envs))]
        super().__init__(env_fns=[(lambda e=e: e) for e in views])
        self._views = [env.par_env for env in self.envs]

    def _stage(self, requests: Sequence[Optional[Dict[str, Any]]]) -> None:
        """One world step for every sub-env with an action dict (None, IDLE: not stepped).

        Sub-envs whose episode is over are left alone: their own step() raises."""
        envs = self.envs
        idx = [i for i, r in enumerate(requests)
               if r is not None and r is not IDLE and not envs[i].episode_over]
        if not idx:
            return
        views = self._views
        acts = np.array([views[i].step_actions(requests[i]) for i in idx], dtype=np.int64)
        rewards = self.world.step(np.array(idx), acts)
        obs = self.world.observations(np.array(idx))
        state = np.concatenate(obs, axis=1)
        for k, i in enumerate(idx):
            views[i].stage([o[k] for o in obs], state[k], rewards[k])

    def _unstage(self) -> None:
        # After a sub-env's step raised, the later ones must not keep a staged
        # result that a later step would return in place of their own.
        for view in self._views:
            view.clear_staged()

    def step(self, actions: List[Dict[str, Any]]):
        """``SyncVectorMultiAgentEnv.step`` (next-step auto-reset), physics batched."""
        resetting = rllib_envs.autoreset_flags(self)
        self._stage([None if resetting[i] else a for i, a in enumerate(actions)])
        try:
            return super().step(actions)
        finally:
            self._unstage()

    def step_envs(self, requests: Sequence[Optional[Dict[str, Any]]]) -> List[tuple]:
        """Reset (request None), step (request: the action dict) or leave alone
        (request ``IDLE``) every sub-env.

        Returns one ``(obs, infos)`` per reset sub-env, one
        ``(obs, rewards, terminateds, truncateds, infos)`` per stepped one and None
        per idle one, in sub-env order: what calling each sub-env's ``reset()``/``step()`` in turn
        returns, with the physics of all stepped sub-envs done in one call. Used by
        ``LeanMultiAgentEnvRunner``.
        """
        if len(requests) != self.num_envs:
            raise ValueError(f"step_envs needs one request per sub-env ({self.num_envs}), got {len(requests)}.")
        self._stage(requests)
        envs = self.envs
        try:
            return [None if r is IDLE else envs[i].reset() if r is None else envs[i].step(r)
                    for i, r in enumerate(requests)]
        finally:
            self._unstage()


def make_vector_env(env: Any, env_config: Mapping[str, Any] | None, num_envs: int) -> Optional[VectorMPEEnv]:
    """The package's batched vector env for a runner's ``config.env``, or None.

    ``env`` is what ``AlgorithmConfig.environment(env=...)`` holds: the name "mpe"
    (registered by this package, not re-registered by the user) or the ``MPEEnv``
    class select :class:`VectorMPEEnv` when ``env_config["backend"]`` is "numpy"
    (the default); everything else returns None (the runner then builds RLlib's own
    vector env).
    """
    if env == "mpe":
        from rllib_mappg.envs.registry import _create_mpe
        from rllib_mappg.rllib_internals.algorithm import registered_env

        # A user's own registration under "mpe" (e.g. a wrapper around MPEEnv) wins,
        # as it does in RLlib's make_env.
        creator = registered_env("mpe")
        if creator is not None and creator is not _create_mpe:
            return None
    elif env is not MPEEnv:
        return None
    if dict(env_config or {}).get("backend", "numpy") != "numpy":
        return None
    return VectorMPEEnv(env_config, num_envs)
