"""MAPPG (Multi-agent Phasic Policy Gradient), MAPPO and MADDPG for Ray RLlib.

``import rllib_mappg`` is cheap: torch and RLlib load when a class is first used
(``from rllib_mappg import MAPPGConfig``), so ``rllib --help`` and the torch-free
helpers (tuned-example files, reports) start in well under a second. Importing an
algorithm's module registers its trainables ("MAPPG", "MAPPO", "MADDPG") and the
envs ("mpe", "mamujoco") with Ray Tune, so a checkpoint restores in a fresh process
with only this package installed (RLlib unpickles the config, whose class lives in
that module). Code that names trainables by string without touching a class first
calls :func:`register_algorithms`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.2.0"

#: Public name -> the module that defines it (loaded on first use).
_LAZY = {
    "MAPPG": "rllib_mappg.mappg",
    "MAPPO": "rllib_mappg.mappg",
    "MAPPGConfig": "rllib_mappg.mappg",
    "MAPPOConfig": "rllib_mappg.mappg",
    "MADDPG": "rllib_mappg.maddpg",
    "MADDPGConfig": "rllib_mappg.maddpg",
    "register_envs": "rllib_mappg.envs",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rllib_mappg' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def register_algorithms() -> None:
    """Register "MAPPG", "MAPPO" and "MADDPG" as Tune trainables, and the envs.

    `run: MAPPG` in YAML files and Tune look trainables up by name. Importing
    ``rllib_mappg.mappg`` / ``rllib_mappg.maddpg`` (which any use of their classes
    does) registers them; call this where only names are used. Tune's registry
    forgets registrations across a ``ray.shutdown()``: call it again after starting a
    new Ray session in the same process.
    """
    from ray.tune.registry import register_trainable

    from rllib_mappg.envs import register_envs
    from rllib_mappg.maddpg import MADDPG
    from rllib_mappg.mappg import MAPPG, MAPPO

    register_envs()
    register_trainable("MAPPG", MAPPG)
    register_trainable("MAPPO", MAPPO)
    register_trainable("MADDPG", MADDPG)


__all__ = ["MADDPG", "MADDPGConfig", "MAPPG", "MAPPO", "MAPPGConfig", "MAPPOConfig",
           "register_algorithms", "register_envs", "__version__"]
