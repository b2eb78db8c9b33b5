"""Env runners of rllib_mappg: :class:`LeanMultiAgentEnvRunner` (MAPPG's default) and
:class:`SeededMultiAgentEnvRunner` (RLlib's stock runner with per-sub-env seeding)."""

from rllib_mappg.env_runners.seeded_multi_agent_env_runner import SeededMultiAgentEnvRunner
from rllib_mappg.env_runners.lean_multi_agent_env_runner import LeanMultiAgentEnvRunner

__all__ = ["LeanMultiAgentEnvRunner", "SeededMultiAgentEnvRunner"]
