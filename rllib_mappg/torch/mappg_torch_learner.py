"""Moved to :mod:`rllib_mappg.algorithms.mappg.torch.mappg_torch_learner`.

This name stays importable, as that module itself, because checkpoints written by
rllib-mappg 0.2.0 and earlier pickle their classes under it.
"""

import sys

from rllib_mappg.algorithms.mappg.torch import mappg_torch_learner as _moved

sys.modules[__name__] = _moved
