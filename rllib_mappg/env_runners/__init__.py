"""Env runners of rllib_mappg: :class:`LeanMultiAgentEnvRunner`, MAPPG's default."""

from rllib_mappg.env_runners.lean_multi_agent_env_runner import LeanMultiAgentEnvRunner

__all__ = ["LeanMultiAgentEnvRunner"]
