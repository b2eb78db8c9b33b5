"""The package's env names: "mpe" and "mamujoco" -> their adapter classes, and
their registration with Ray Tune (RLlib's new env runners build envs by name)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rllib_mappg.envs.base import GlobalStateMultiAgentEnv
from rllib_mappg.envs.mamujoco import MaMuJoCoEnv
from rllib_mappg.envs.mpe import MPEEnv


#: Registered env name -> env class (each takes the env_config dict).
ENV_CREATORS: dict[str, type[GlobalStateMultiAgentEnv]] = {"mpe": MPEEnv, "mamujoco": MaMuJoCoEnv}


def make_env(name: str, env_config: Mapping[str, Any] | None = None) -> GlobalStateMultiAgentEnv:
    """Build the env registered as ``name`` ("mpe" or "mamujoco") from ``env_config``."""
    try:
        cls = ENV_CREATORS[name]
    except (KeyError, TypeError):
        raise ValueError(f"Unknown env name {name!r}. Valid names: {sorted(ENV_CREATORS)}.") from None
    return cls(dict(env_config or {}))


# Module-level creators (not lambdas) so Tune's registry pickles them by reference.
def _create_mpe(env_config: Mapping[str, Any] | None) -> MPEEnv:
    return MPEEnv(dict(env_config or {}))


def _create_mamujoco(env_config: Mapping[str, Any] | None) -> MaMuJoCoEnv:
    return MaMuJoCoEnv(dict(env_config or {}))


_REGISTRY_CREATORS = {"mpe": _create_mpe, "mamujoco": _create_mamujoco}


def register_envs() -> None:
    """Register "mpe" and "mamujoco" with ``ray.tune.registry.register_env``.

    Safe to call any number of times. It always re-registers (cheap) instead of
    remembering an earlier call, because Tune's registry forgets registrations
    made before a ``ray.shutdown()`` when a new Ray session starts.
    """
    from ray.tune.registry import register_env

    for name, creator in _REGISTRY_CREATORS.items():
        register_env(name, creator)
