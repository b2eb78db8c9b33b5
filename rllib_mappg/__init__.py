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

from rllib_mappg.registry import ALGORITHMS, register_algorithms  # noqa: F401 (public)

__version__ = "0.2.0"

#: Public name -> the module that defines it (loaded on first use).
_LAZY = {
    **{name: module for name, (module, _) in ALGORITHMS.items()},
    **{f"{name}Config": module for name, (module, _) in ALGORITHMS.items()},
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


__all__ = ["MADDPG", "MADDPGConfig", "MAPPG", "MAPPO", "MAPPGConfig", "MAPPOConfig",
           "register_algorithms", "register_envs", "__version__"]
