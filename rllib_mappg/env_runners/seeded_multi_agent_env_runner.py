"""RLlib's stock ``MultiAgentEnvRunner`` with independent streams per sub-env and a
fixed agent order."""

from __future__ import annotations

import logging

from typing import Any, List, Optional, Tuple

from ray.rllib.callbacks.utils import make_callback
from ray.rllib.env.env_context import EnvContext
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.utils.annotations import override
from ray.rllib.utils.pre_checks.env import check_multiagent_environments

from rllib_mappg.connectors.agent_order import insert_agent_order
from rllib_mappg.env_runners.episode_quota import EpisodeQuotaVectorEnv
from rllib_mappg.env_runners.seeding import make_seeder
from rllib_mappg.envs.base import EnvOutputError
from rllib_mappg.envs.vector_mpe_env import make_vector_env
from rllib_mappg.rllib_internals import env_runner as rllib_env_runner

logger = logging.getLogger(__name__)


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
    per-process set order (see ``rllib_mappg.connectors.agent_order``), and that
    ``make_env`` builds the numpy MPE's batched vector env for ``env="mpe"``
    (``rllib_mappg.envs.vector_mpe_env``). ``MAPPGConfig`` uses this class for
    ``use_lean_env_runner=False``.
    """

    @override(MultiAgentEnvRunner)
    def __init__(self, config, **kwargs):
        super().__init__(config=config, **kwargs)
        self._sub_env_seeder = make_seeder(self)
        # How many times this runner handed an EnvOutputError back (the driver
        # should stop at the first: tests/envs/test_base.py).
        self.env_output_errors_returned = 0
        insert_agent_order(rllib_env_runner.env_to_module(self))

    @override(MultiAgentEnvRunner)
    def make_env(self) -> None:
        """RLlib's ``make_env``, except for envs with a batched vector env of their own.

        RLlib 2.61 builds every runner's vector env with ``make_vec``, which knows only
        ``SyncVectorMultiAgentEnv`` over separately made sub-envs. For ``env="mpe"``
        with ``backend="numpy"`` this builds ``VectorMPEEnv`` instead (one world for
        all sub-envs; see ``rllib_mappg.envs.vector_mpe_env``), with the rest of
        RLlib's steps: the env pre-check, the initial-reset flag and the
        ``on_environment_created`` callback.
        """
        env_ctx = self.config.env_config
        if not isinstance(env_ctx, EnvContext):
            env_ctx = EnvContext(env_ctx, worker_index=self.worker_index,
                                 num_workers=self.config.num_env_runners,
                                 remote=self.config.remote_worker_envs)
        vector_env = make_vector_env(self.config.env, env_ctx, self.config.num_envs_per_env_runner)
        if vector_env is None:
            return super().make_env()
        mode = self.config.gym_env_vectorize_mode
        if str(getattr(mode, "value", mode)).lower() != "sync":
            raise ValueError(
                "For `MultiAgentEnv` only synchronous environment vectorization is implemented "
                f"(the numpy MPE steps all sub-envs in one call); got gym_env_vectorize_mode={mode!r}. "
                "Use gym_env_vectorize_mode='sync'."
            )
        if self.env is not None:
            try:
                self.env.close()
            except Exception as e:  # as RLlib's make_env: a failing close must not stop a rebuild
                logger.warning("Closing the previous vector env failed: %s", e)
        self.env = vector_env
        self.num_envs = vector_env.num_envs
        if not self.config.disable_env_checking:
            for env in vector_env.envs:
                check_multiagent_environments(env.unwrapped)
        rllib_env_runner.set_needs_initial_reset(self, True)
        make_callback(
            "on_environment_created",
            callbacks_objects=rllib_env_runner.callbacks(self),
            callbacks_functions=self.config.callbacks_on_environment_created,
            kwargs=dict(env_runner=self, metrics_logger=self.metrics, env=vector_env.unwrapped,
                        env_context=env_ctx),
        )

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
            self.env_output_errors_returned += 1
            return [bad]

    @override(MultiAgentEnvRunner)
    def _sample(self, *, num_timesteps: Optional[int] = None, num_episodes: Optional[int] = None,
                explore: bool, random_actions: bool = False, force_reset: bool = False) -> List[Any]:
        """RLlib's loop; asked for ``num_episodes`` it starts exactly that many and
        returns when all have ended (see ``rllib_mappg.env_runners.episode_quota``)."""
        kwargs = dict(num_timesteps=num_timesteps, num_episodes=num_episodes, explore=explore,
                      random_actions=random_actions, force_reset=force_reset)
        if num_episodes is None or self.num_envs == 1:
            return super()._sample(**kwargs)
        if num_episodes < 1:
            raise ValueError(f"sample(num_episodes=...) needs at least 1 episode, got {num_episodes}.")
        vector_env = self.env
        self.env = EpisodeQuotaVectorEnv(vector_env, num_episodes)
        try:
            return super()._sample(**kwargs)
        finally:
            if isinstance(self.env, EpisodeQuotaVectorEnv):  # else a failed env was rebuilt
                self.env = vector_env

    @override(MultiAgentEnvRunner)
    def _try_env_reset(self, *, seed: Optional[int] = None,
                       options: Optional[dict] = None) -> Tuple[Any, Any]:
        # RLlib passes `self._seed` exactly at the initial reset and None at
        # every later one (which must keep each sub-env's running stream).
        if (rllib_env_runner.needs_initial_reset(self)
                and getattr(self, "_sub_env_seeder", None) is not None):
            seed = self._sub_env_seeder.next_seeds(self.num_envs)
        return super()._try_env_reset(seed=seed, options=options)
