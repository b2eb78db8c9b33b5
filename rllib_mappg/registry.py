"""The package's algorithms, listed once: trainable name -> the class that runs it.

Torch-free until a class is asked for: the CLI checks ``run:`` names and the package
root resolves its lazy attributes from this list without loading RLlib.
"""

from __future__ import annotations

import importlib
from typing import Dict, Tuple

#: Trainable name (``run:`` in YAML files, Tune's registry) -> (module, class name).
ALGORITHMS: Dict[str, Tuple[str, str]] = {
    "MAPPG": ("rllib_mappg.algorithms.mappg.mappg", "MAPPG"),
    "MAPPO": ("rllib_mappg.algorithms.mappg.mappg", "MAPPO"),
    "MADDPG": ("rllib_mappg.algorithms.maddpg.maddpg", "MADDPG"),
}


def algorithm_class(name: str) -> type:
    """The Algorithm subclass registered as ``name`` (a key of ALGORITHMS).

    Raises:
        ValueError: an unknown name; the message lists the known ones.
    """
    try:
        module, attr = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"Unknown algorithm {name!r}; this package runs "
                         f"{', '.join(ALGORITHMS)}.") from None
    return getattr(importlib.import_module(module), attr)


def register_algorithms() -> None:
    """Register every algorithm of ALGORITHMS as a Tune trainable, and the envs.

    `run: MAPPG` in YAML files and Tune look trainables up by name. Importing an
    algorithm's module (which any use of its classes does) registers it; call this
    where only names are used. Tune's registry forgets registrations across a
    ``ray.shutdown()``: call it again after starting a new Ray session in the same
    process.
    """
    from ray.tune.registry import register_trainable

    from rllib_mappg.envs import register_envs

    register_envs()
    for name in ALGORITHMS:
        register_trainable(name, algorithm_class(name))
