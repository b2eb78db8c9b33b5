"""Environment adapters: cooperative PettingZoo envs as RLlib ``MultiAgentEnv``.

Every agent observes ``{"obs": local obs, "state": global state}`` and receives
the team reward. Envs are registered with Ray Tune by name ("mpe", "mamujoco")
because RLlib's new env runners cannot build envs from dotted class paths.
"""

from __future__ import annotations

from rllib_mappg.envs.base import EnvOutputError, GlobalStateMultiAgentEnv, check_action_space
from rllib_mappg.envs.mamujoco import MaMuJoCoEnv
from rllib_mappg.envs.mpe import MPEEnv
from rllib_mappg.envs.registry import (  # noqa: F401 (_create_*: pickled by older Tune states)
    ENV_CREATORS,
    _create_mamujoco,
    _create_mpe,
    make_env,
    register_envs,
)
from rllib_mappg.envs.vector_mpe_env import VectorMPEEnv

__all__ = ["GlobalStateMultiAgentEnv", "MPEEnv", "MaMuJoCoEnv", "VectorMPEEnv", "ENV_CREATORS", "EnvOutputError",
           "check_action_space", "make_env", "register_envs"]
