"""RLlib's stock ``MultiAgentEnvRunner`` with independent streams per sub-env and a
fixed agent order."""

from __future__ import annotations

from typing import Any, List, Optional, Tuple

from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.utils.annotations import override

from rllib_mappg.connectors.agent_order import insert_agent_order
from rllib_mappg.env_runners.seeding import make_seeder
from rllib_mappg.envs.base import EnvOutputError


def env_output_error_in(error: BaseException) -> Optional[EnvOutputError]:
    """The EnvOutputError that caused ``error`` (RLlib wraps env errors), or None."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, EnvOutputError):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


class SeededMultiAgentEnvRunner(MultiAgentEnvRunner):
    """The stock runner, except how sub-envs are seeded at their initial reset.

    RLlib seeds sub-env i of runner k with ``seed + k + i`` and, without a seed,
    leaves every sub-env on the stream its env pre-check set with ``reset(seed=42)``
    (see ``rllib_mappg.env_runners.seeding``). Only the seed handed to the initial
    reset changes here; sampling is RLlib's own, except that its env-to-module
    pipeline batches each env's agents in ``agent_order`` rather than in the
    per-process set order (see ``rllib_mappg.connectors.agent_order``).
    ``MAPPGConfig`` uses this class for ``use_lean_env_runner=False``.
    """

    @override(MultiAgentEnvRunner)
    def __init__(self, config, **kwargs):
        super().__init__(config=config, **kwargs)
        self._sub_env_seeder = make_seeder(self)
        insert_agent_order(self._env_to_module)

    @override(MultiAgentEnvRunner)
    def sample(self, **kwargs) -> List[Any]:
        """RLlib's ``sample``; a remote training runner hands an EnvOutputError back.

        RLlib 2.61's actor manager terminates a remote runner on any exception in a
        call, so the driver would see only "The actor died unexpectedly" (the env
        adapter's message naming agent, key and step stays in the worker's log) and,
        with ``restart_failed_env_runners`` (RLlib's default), train on with fresh
        runners that meet the same bad data. Returned as the sample's only element,
        the error reaches ``MAPPG.training_step``, which raises it at the driver.
        The local runner and evaluation runners raise it as before.
        """
        try:
            return super().sample(**kwargs)
        except Exception as e:
            bad = env_output_error_in(e)
            if bad is None or self.worker_index == 0 or self.config.in_evaluation:
                raise
            return [bad]

    @override(MultiAgentEnvRunner)
    def _try_env_reset(self, *, seed: Optional[int] = None,
                       options: Optional[dict] = None) -> Tuple[Any, Any]:
        # RLlib passes `self._seed` exactly at the initial reset and None at
        # every later one (which must keep each sub-env's running stream).
        if self._needs_initial_reset and getattr(self, "_sub_env_seeder", None) is not None:
            seed = self._sub_env_seeder.next_seeds(self.num_envs)
        return super()._try_env_reset(seed=seed, options=options)
