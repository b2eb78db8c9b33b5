"""MAPPG (Multi-agent Phasic Policy Gradient), MAPPO and MADDPG for Ray RLlib.

Importing the package registers the envs ``"mpe"`` and ``"mamujoco"`` with Ray
Tune, so a checkpoint can be restored in a fresh process with only this package
imported (RLlib unpickles the config, which imports this module).
"""

from rllib_mappg.envs import register_envs
from rllib_mappg.maddpg import MADDPG, MADDPGConfig
from rllib_mappg.mappg import MAPPG, MAPPO, MAPPGConfig, MAPPOConfig

register_envs()


def _register_algorithms() -> None:
    # `run: MAPPG` in YAML files and Tune look trainables up by name.
    from ray.tune.registry import register_trainable

    register_trainable("MAPPG", MAPPG)
    register_trainable("MAPPO", MAPPO)
    register_trainable("MADDPG", MADDPG)


_register_algorithms()

__all__ = ["MADDPG", "MADDPGConfig", "MAPPG", "MAPPO", "MAPPGConfig", "MAPPOConfig",
           "register_envs"]
__version__ = "0.1.0"
