"""Private parts of RLlib's ``Algorithm`` and Tune's env registry (checked against
RLlib 2.61.0).
"""

from __future__ import annotations

from typing import Any, Callable, Optional


def env_creator(algorithm, env: Any, config) -> Callable:
    """The env creator RLlib's own env runner groups get for ``env`` (a registered
    name, a gymnasium id or a class): ``Algorithm._get_env_id_and_creator``, which
    the local evaluation runner built on demand must share with ``Algorithm.setup``."""
    _, creator = algorithm._get_env_id_and_creator(env, config)
    return creator


def registered_env(name: str) -> Optional[Callable]:
    """The creator registered under ``name`` with ``ray.tune.register_env``, or None.

    Tune exposes only ``register_env``; looking a name up (to tell a user's own
    registration from the package's, or to re-register after ``ray.shutdown()``
    emptied the registry) needs its ``_global_registry``.
    """
    from ray.tune.registry import ENV_CREATOR, _global_registry

    if _global_registry.contains(ENV_CREATOR, name):
        return _global_registry.get(ENV_CREATOR, name)
    return None
