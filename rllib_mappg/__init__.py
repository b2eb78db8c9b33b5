"""MAPPG (Multi-agent Phasic Policy Gradient), MAPPO and MADDPG for Ray RLlib.

Importing the package registers the envs ``"mpe"`` and ``"mamujoco"`` with Ray
Tune, so a checkpoint can be restored in a fresh process with only this package
imported (RLlib unpickles the config, which imports this module).
"""

from rllib_mappg.envs import register_envs
from rllib_mappg.maddpg import MADDPG, MADDPGConfig
from rllib_mappg.mappg import MAPPG, MAPPO, MAPPGConfig, MAPPOConfig

register_envs()


def register_algorithms() -> None:
    """Register "MAPPG", "MAPPO" and "MADDPG" as Tune trainables (done at import).

    `run: MAPPG` in YAML files and Tune look trainables up by name. Tune's registry
    forgets registrations across a ``ray.shutdown()``: call this (and
    :func:`register_envs`) again after starting a new Ray session in the same process.
    """
    from ray.tune.registry import register_trainable

    register_trainable("MAPPG", MAPPG)
    register_trainable("MAPPO", MAPPO)
    register_trainable("MADDPG", MADDPG)


register_algorithms()

__all__ = ["MADDPG", "MADDPGConfig", "MAPPG", "MAPPO", "MAPPGConfig", "MAPPOConfig",
           "register_algorithms", "register_envs"]
__version__ = "0.1.0"
