"""Private state of RLlib's vector envs (checked against RLlib 2.61.0)."""

from __future__ import annotations

from typing import Sequence


def autoreset_flags(vector_env) -> Sequence[bool]:
    """Per sub-env, whether its next ``step()`` is a reset (next-step auto-reset):
    ``SyncVectorMultiAgentEnv._autoreset_envs``, which ``VectorMPEEnv`` must read to
    batch only the sub-envs that really step."""
    return vector_env._autoreset_envs
