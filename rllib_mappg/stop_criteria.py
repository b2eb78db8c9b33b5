"""Checks a Tune ``stop`` mapping against the keys this package's results hold.

Tune ignores a stop key that no result contains (``--stop '{"foo_bar": 1}'`` runs
forever) and accepts any value (``training_iteration: -1`` stops after the first
iteration and exits 0). ``check_stop`` refuses both before anything starts.
"""

from __future__ import annotations

import difflib
import math
import numbers
from typing import Any, Dict, Mapping

#: Top-level result keys that count up from 0 (a stop value must be > 0).
COUNTERS = (
    "training_iteration", "time_total_s", "timesteps_total", "episodes_total",
    "num_env_steps_sampled_lifetime", "num_env_steps_trained_lifetime",
    "num_agent_steps_sampled_lifetime", "num_agent_steps_trained_lifetime",
)
#: Other top-level scalars of a result.
SCALARS = ("time_this_iter_s", "time_since_restore", "iterations_since_restore",
           "num_training_step_calls_per_iteration")
#: Top-level groups whose inner keys depend on modules or agents (checked by prefix).
OPEN_GROUPS = ("learners", "timers", "fault_tolerance", "perf", "env_runner_group",
               "mappg", "maddpg")
#: Keys inside ``env_runners/`` (and ``evaluation/env_runners/``); per-agent and
#: per-module keys go one level deeper (``agent_episode_returns_mean/agent_0``).
ENV_RUNNER_KEYS = (
    "team_episode_return_mean", "episode_return_mean", "episode_return_min",
    "episode_return_max", "episode_len_mean", "episode_len_min", "episode_len_max",
    "episode_duration_sec_mean", "num_episodes", "num_episodes_lifetime",
    "num_env_steps_sampled", "num_env_steps_sampled_lifetime",
    "num_agent_steps_sampled", "num_agent_steps_sampled_lifetime",
    "num_module_steps_sampled", "num_module_steps_sampled_lifetime",
    "agent_episode_returns_mean", "module_episode_returns_mean", "agent_steps",
    "weights_seq_no",
)


def flatten_stop(stop: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """``{"env_runners": {"x": 1}}`` -> ``{"env_runners/x": 1}`` (Tune's flat form)."""
    out: Dict[str, Any] = {}
    for key, value in stop.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_stop(value, prefix=path + "/"))
        else:
            out[path] = value
    return out


def _known(path: str) -> bool:
    parts = path.split("/")
    if len(parts) == 1:
        return path in COUNTERS + SCALARS
    if parts[0] in OPEN_GROUPS:
        return True
    if parts[0] == "evaluation":
        parts = parts[1:]
        if not parts or parts[0] != "env_runners":
            return bool(parts)  # other evaluation figures are RLlib's own
    return parts[0] == "env_runners" and len(parts) >= 2 and parts[1] in ENV_RUNNER_KEYS


def _suggestions() -> list:
    return list(COUNTERS + SCALARS) + [f"env_runners/{k}" for k in ENV_RUNNER_KEYS]


def check_stop(stop: Mapping[str, Any], where: str = "stop") -> Dict[str, Any]:
    """The stop criteria in Tune's flat form; ValueError for a key no result holds
    or a value that is not a finite number (counters: not > 0)."""
    if not isinstance(stop, Mapping):
        raise ValueError(f"{where} must be a mapping of result key to value, got {stop!r}.")
    flat = flatten_stop(stop)
    for key, value in flat.items():
        if not _known(key):
            close = difflib.get_close_matches(key, _suggestions(), n=1, cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ValueError(
                f"{where}: no result holds the key {key!r}, so the run would never stop on "
                f"it.{hint} Use e.g. training_iteration, num_env_steps_sampled_lifetime, "
                "time_total_s or env_runners/team_episode_return_mean.")
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(float(value)):
            raise ValueError(f"{where}: {key} must be a finite number, got {value!r}.")
        if key in COUNTERS and not value > 0:
            raise ValueError(
                f"{where}: {key} must be > 0 (it counts up from 0), got {value!r}.")
    return flat
