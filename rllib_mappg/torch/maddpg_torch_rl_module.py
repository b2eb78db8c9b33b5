"""Moved to :mod:`rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module`.

This name stays importable, as that module itself, because checkpoints written by
rllib-mappg 0.2.0 and earlier pickle their classes under it.
"""

import sys

from rllib_mappg.algorithms.maddpg.torch import maddpg_torch_rl_module as _moved

sys.modules[__name__] = _moved
