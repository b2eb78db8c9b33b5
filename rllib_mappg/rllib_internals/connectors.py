"""Private state of RLlib's ``ConnectorV2`` pieces (checked against RLlib 2.61.0).

The package's array versions of two learner pieces (``connectors/zero_pad.py``,
``connectors/add_states.py``) subclass RLlib's and take over only in learner
pipelines; which pipeline a piece sits in, and the padding length, RLlib keeps
private.
"""

from __future__ import annotations

from typing import Any, Optional


def is_learner_connector(piece) -> bool:
    """Whether ``piece`` was built for a learner pipeline (``as_learner_connector=True``;
    the constructor argument is stored only as ``_as_learner_connector``)."""
    return bool(piece._as_learner_connector)


def max_seq_len(piece, rl_module, module_id: Optional[Any]) -> int:
    """The sequence length RLlib's ``AddTimeDimToBatchAndZeroPad`` pads ``module_id``'s
    rows to (its ``_get_max_seq_len``: the module's ``model_config["max_seq_len"]``,
    with RLlib's error when it is missing)."""
    return piece._get_max_seq_len(rl_module, module_id=module_id)
