"""Private state of RLlib's ``MultiAgentEnvRunner`` and ``AlgorithmConfig`` (checked
against RLlib 2.61.0).

``LeanMultiAgentEnvRunner`` replaces the stock runner's sampling loop but keeps the
rest of the stock runner (``get_metrics``, weight sync, checkpoints, callbacks), so
it fills the same private bookkeeping the stock loop fills; the seeded runner
changes only the seed of the initial reset and the env-to-module pipeline's order.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional


def callbacks(runner) -> List[Any]:
    """The runner's ``RLlibCallback`` objects (``_callbacks``; no public accessor),
    for ``make_callback`` and to tell which callbacks a user implemented."""
    return runner._callbacks


def needs_initial_reset(runner) -> bool:
    """Whether the next ``sample()`` must reset all sub-envs first (``make_env`` and
    ``sample(num_episodes=...)`` set the stock runner's ``_needs_initial_reset``)."""
    return runner._needs_initial_reset


def set_needs_initial_reset(runner, value: bool) -> None:
    """Sets the flag :func:`needs_initial_reset` reads, as the stock loop does."""
    runner._needs_initial_reset = value


def ongoing_episodes_for_metrics(runner) -> Dict[Any, List[Any]]:
    """Episode id -> chunks already returned for that unfinished episode: the stock
    runner's ``_ongoing_episodes_for_metrics``, which ``get_metrics`` and the
    ``on_episode_end`` callback's ``prev_episode_chunks`` read."""
    return runner._ongoing_episodes_for_metrics


def done_episodes_for_metrics(runner) -> List[Any]:
    """Finished episodes ``get_metrics`` reports next (``_done_episodes_for_metrics``)."""
    return runner._done_episodes_for_metrics


def weights_seq_no(runner) -> int:
    """The sequence number of the weights the runner acts with (``_weights_seq_no``,
    set by ``set_state``); every step records it for the learner's off-policyness
    metrics."""
    return runner._weights_seq_no


def log_sampled_env_steps(runner, env_steps: int, env_calls: int) -> None:
    """Updates the stock runner's Ray (Prometheus) counters of sampled env steps and
    env ``step()`` calls, as its sampling loop does (``_log_env_steps`` on
    ``_metrics_num_env_steps_sampled`` / ``_metrics_num_try_env_step``)."""
    if env_steps:
        runner._log_env_steps(metric=runner._metrics_num_env_steps_sampled, num_steps=env_steps)
    if env_calls:
        runner._log_env_steps(metric=runner._metrics_num_try_env_step, num_steps=env_calls)


def env_to_module(runner) -> Any:
    """The runner's env-to-module connector pipeline (``_env_to_module``)."""
    return runner._env_to_module


def user_connector_builder(config, side: str) -> Optional[Any]:
    """The user's own connector builder for ``side`` ("env_to_module" or
    "module_to_env"), or None: ``AlgorithmConfig`` keeps the argument of
    ``env_runners(env_to_module_connector=...)`` only as ``_<side>_connector``."""
    return getattr(config, f"_{side}_connector", None)
