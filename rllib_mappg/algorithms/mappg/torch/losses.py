"""Loss pieces both of MAPPG's phases use: masked means, MAPPO's value loss, and the
critic's rows of an actor module's batch. Pure functions of tensors and modules."""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import torch

from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing

from rllib_mappg.names import CRITIC_ROWS, CRITIC_STATE_IN


def masked_mean(x: torch.Tensor, mask: torch.Tensor,
                count: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Mean of ``x`` over ``mask``; 0 for an all-masked batch instead of 0/0 = NaN.

    RLlib turns the bootstrap step of an episode whose length is a multiple of
    max_seq_len into a chunk of its own with nothing unmasked in it.

    ``count``: the denominator to use instead of this mask's count: the whole
    minibatch's (see :func:`mask_count`) when ``x`` is one thread shard of it, so the
    shards' terms add up to the minibatch's mean.
    """
    mask = mask.to(x.dtype)
    return (x * mask).sum() / (mask_count(mask) if count is None else count)


def mask_count(mask: torch.Tensor) -> torch.Tensor:
    """The number of unmasked steps, at least 1 (masked_mean's denominator)."""
    return mask.to(torch.float32).sum().clamp(min=1.0)


def value_error_loss(err: torch.Tensor, use_huber: bool, huber_delta: float) -> torch.Tensor:
    """MAPPO's element-wise value loss: Huber(delta), or err^2 / 2."""
    if use_huber:
        abs_err = err.abs()
        quadratic = (abs_err <= huber_delta).to(err.dtype)
        return quadratic * err**2 / 2 + (1 - quadratic) * huber_delta * (abs_err - huber_delta / 2)
    return err**2 / 2


def critic_part(batch: Dict[str, Any]) -> Dict[str, Any]:
    """The part of an actor module's (mini)batch that the critic trains on.

    The rows ``CentralisedCriticGAE`` marked in ``critic_rows``: with a shared
    policy every agent's rows repeat the same V(s) regression (Spread-3: three
    copies of every env step), and the critic's mean loss over one copy is the
    same number at a third of the forward and backward passes. The whole batch
    where nothing repeats (or the column is absent).
    """
    rows = batch.get(CRITIC_ROWS)
    if rows is None or bool(rows.all()):
        return batch
    view = {col: batch[col][rows] for col in (
        Columns.LOSS_MASK, Postprocessing.VALUE_TARGETS, Columns.VF_PREDS, CRITIC_STATE_IN)
        if col in batch}
    view[Columns.OBS] = {"state": batch[Columns.OBS]["state"][rows]}
    return view


def critic_loss_mask(batch: Dict[str, Any]) -> torch.Tensor:
    """The loss mask of the rows :func:`critic_part` keeps, without gathering the
    other columns (to count the critic's steps)."""
    rows = batch.get(CRITIC_ROWS)
    mask = batch[Columns.LOSS_MASK]
    return mask if rows is None or bool(rows.all()) else mask[rows]


def critic_error_sum(critic, batch: Dict[str, Any], *, use_huber: bool,
                     huber_delta: float) -> Tuple[torch.Tensor, torch.Tensor]:
    """The critic's aux-phase value loss on one module's minibatch: the sum of the
    element-wise loss against the ValueNorm-normalised targets over the unmasked
    steps (of the rows in ``critic_rows``), and the number of those steps."""
    batch = critic_part(batch)
    mask = batch[Columns.LOSS_MASK].float()
    target = critic.value_norm.normalize(batch[Postprocessing.VALUE_TARGETS])
    values = critic.batch_values(batch)
    err = value_error_loss(target - values, use_huber, huber_delta)
    return (err * mask).sum(), mask.sum()
