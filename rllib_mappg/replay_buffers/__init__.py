"""Replay buffers for the package's off-policy algorithm (MADDPG)."""

from rllib_mappg.replay_buffers.joint_transition_buffer import (
    JointTransitionBuffer,
    action_dim,
    episodes_to_joint_transitions,
)

__all__ = ["JointTransitionBuffer", "action_dim", "episodes_to_joint_transitions"]
