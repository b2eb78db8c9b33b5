"""Private state of RLlib's ``ConnectorV2`` pieces (checked against RLlib 2.61.0).

The package's array versions of two learner pieces (``connectors/zero_pad.py``,
``connectors/add_states.py``) subclass RLlib's and take over only in learner
pipelines; which pipeline a piece sits in, and the padding length, RLlib keeps
private. The learner pieces also tell each other what they did through private keys
of the pipeline's ``shared_data`` dict, which the package's pieces must read and set
as RLlib's do.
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


#: ``AddOneTsToEpisodesAndTruncate`` sets it once it has added ``loss_mask``;
#: ``AddTimeDimToBatchAndZeroPad`` then pads that mask instead of making its own.
_LOSS_MASK_ADDED = "_added_loss_mask_for_valid_episode_ts"


def loss_mask_added(shared_data: Optional[dict]) -> bool:
    """Whether the bootstrap-step piece has added the ``loss_mask`` column (and, with
    it, suffixed the episode ids) in this pipeline call."""
    return bool((shared_data or {}).get(_LOSS_MASK_ADDED))


def mark_loss_mask_added(shared_data: dict) -> None:
    """Tells the later pieces (RLlib's zero-padding among them) that ``loss_mask`` is
    in the batch, as RLlib's bootstrap-step piece does."""
    shared_data[_LOSS_MASK_ADDED] = True


def mark_zero_padded(shared_data: dict, module_id: Any) -> None:
    """Tells the learner that ``module_id``'s rows are zero-padded into sequences
    (``Learner`` then keeps the padding when it splits the batch into minibatches),
    as RLlib's ``AddTimeDimToBatchAndZeroPad`` does."""
    shared_data[f"_zero_padded_for_mid={module_id}"] = True
