"""Zero-padding of episodes into ``max_seq_len`` sequences with array copies.

RLlib 2.61's ``AddTimeDimToBatchAndZeroPad`` pads every (episode, agent) item list
of every column with ``split_and_zero_pad``, a Python loop over the items and
their leaves. In MAPPG's learner pipeline on Spread-3 (384 agent episodes x 9
columns per iteration) that is ~3,500 calls and more than half of the learner
connector's time (benchmarks/profile_learner_connector.py). The piece here gives
the same output (same dict layout, chunk arrays, dtypes, ``seq_lens``,
``loss_mask`` and shared-data flags) with one copy into a zero array per leaf and
item list; item lists it does not recognise (mixed batched and single items,
differently nested items) still go through RLlib's function.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import tree

from ray.rllib.connectors.common.add_time_dim_to_batch_and_zero_pad import (
    AddTimeDimToBatchAndZeroPad,
)
from ray.rllib.connectors.connector_pipeline_v2 import ConnectorPipelineV2
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.utils.annotations import override
from ray.rllib.utils.postprocessing.zero_padding import split_and_zero_pad
from ray.rllib.utils.spaces.space_utils import BatchedNdArray

from rllib_mappg.rllib_internals import connectors as rllib_connectors

__all__ = ["ArrayZeroPad", "pad_episodes", "unpad_episodes", "use_array_zero_pad"]


def _is_flat_dict(x: Any) -> bool:
    return type(x) is dict and not any(isinstance(v, (dict, tuple, list)) for v in x.values())


def _flatten(item: Any) -> List[Any]:
    # dm-tree's leaf order (sorted keys) without its per-call overhead for the common
    # case, a flat dict such as {"obs": ..., "state": ...}.
    if _is_flat_dict(item):
        return [item[k] for k in sorted(item)]
    return tree.flatten(item) if isinstance(item, (dict, tuple, list)) else [item]


def _unflatten(template: Any, leaves: List[Any]) -> Any:
    if _is_flat_dict(template):
        by_key = dict(zip(sorted(template), leaves))
        return {k: by_key[k] for k in template}
    return tree.unflatten_as(template, leaves)


def _stack_steps(values: List[Any]) -> np.ndarray:
    # One value per time step (e.g. AddOneTsToEpisodesAndTruncate's flags), in the
    # dtype RLlib's stacking gives: the first value's if it is an array, else numpy's.
    first = values[0]
    return np.array(values, dtype=first.dtype if isinstance(first, np.ndarray) else None)


def _leaf_rows(items: List[Any]) -> Optional[List[np.ndarray]]:
    """Per leaf, all items' rows as one array (time on axis 0); None if irregular."""
    first = items[0]
    if not isinstance(first, (dict, tuple, list)):
        if isinstance(first, BatchedNdArray):
            if len(items) == 1:
                return [np.asarray(first)]
            if all(isinstance(x, BatchedNdArray) for x in items):
                return [np.concatenate(items, axis=0)]
            return None
        if any(isinstance(x, (BatchedNdArray, dict, tuple, list)) for x in items):
            return None
        return [_stack_steps(items)]
    leaves = [_flatten(it) for it in items]
    width = len(leaves[0])
    if any(len(lv) != width for lv in leaves):
        return None
    batched = [isinstance(x, BatchedNdArray) for x in leaves[0]]
    if all(batched):
        if not all(isinstance(x, BatchedNdArray) for lv in leaves for x in lv):
            return None
        if len(items) == 1:
            return [np.asarray(x) for x in leaves[0]]
        return [np.concatenate([lv[j] for lv in leaves], axis=0) for j in range(width)]
    if any(batched) or any(isinstance(x, BatchedNdArray) for lv in leaves for x in lv):
        return None
    return [_stack_steps([lv[j] for lv in leaves]) for j in range(width)]


def _pad_items(items: List[Any], max_seq_len: int) -> List[Any]:
    rows = _leaf_rows(items) if items else None
    if rows is None:
        return split_and_zero_pad(items, max_seq_len=max_seq_len)
    chunked = [pad_episodes(r, (len(r),), max_seq_len) for r in rows]
    first = items[0]
    if not isinstance(first, (dict, tuple, list)):
        return list(chunked[0])
    return [_unflatten(first, [c[i] for c in chunked]) for i in range(len(chunked[0]))]


def _row_positions(episode_lens: Sequence[int], max_seq_len: int) -> Tuple[np.ndarray, int]:
    """Where each episode row lands in the flattened [chunks * T] padded layout."""
    lens = np.asarray(episode_lens, dtype=np.int64)
    chunks = -(-lens // max_seq_len)
    first_slot = (np.cumsum(chunks) - chunks) * max_seq_len
    first_row = np.cumsum(lens) - lens
    return np.repeat(first_slot - first_row, lens) + np.arange(int(lens.sum())), int(chunks.sum())


def pad_episodes(rows: np.ndarray, episode_lens: Sequence[int], max_seq_len: int) -> np.ndarray:
    """Episode-concatenated ``rows`` [sum(L), ...] as zero-padded chunks [C, T, ...].

    The same as stacking RLlib's ``split_and_zero_pad_n_episodes``, in one scatter.
    """
    rows = np.asarray(rows)
    # One episode (the padding piece's case, thousands of calls): a slice, no index.
    if len(episode_lens) == 1:
        pos, n_chunks = slice(0, len(rows)), -(-len(rows) // max_seq_len)
    else:
        pos, n_chunks = _row_positions(episode_lens, max_seq_len)
    out = np.zeros((n_chunks * max_seq_len,) + rows.shape[1:], dtype=rows.dtype)
    out[pos] = rows
    return out.reshape((n_chunks, max_seq_len) + rows.shape[1:])


def unpad_episodes(data: np.ndarray, episode_lens: Sequence[int]) -> np.ndarray:
    """Inverse of :func:`pad_episodes` for [C, T] data (RLlib's
    ``unpad_data_if_necessary`` in one gather); 1-D data is returned as it is."""
    data = np.asarray(data)
    if data.ndim == 1:
        return data
    pos, _ = _row_positions(episode_lens, data.shape[1])
    return data.reshape((-1,) + data.shape[2:])[pos]


def mask_and_seq_lens(episode_len: int, max_seq_len: int):
    """As RLlib's ``create_mask_and_seq_lens``: per chunk its length and a bool row mask."""
    n = max(1, math.ceil(episode_len / max_seq_len))
    seq_lens = np.minimum(max_seq_len, episode_len - max_seq_len * np.arange(n))
    mask = np.arange(max_seq_len)[None, :] < seq_lens[:, None]
    return list(mask), [int(s) for s in seq_lens]


class ArrayZeroPad(AddTimeDimToBatchAndZeroPad):
    """``AddTimeDimToBatchAndZeroPad`` for learner pipelines, padded with array copies.

    Output identical to RLlib's piece (tests/connectors/test_zero_pad.py compares them
    on sampled MPE batches); env-to-module use is RLlib's code path unchanged.
    """

    @override(AddTimeDimToBatchAndZeroPad)
    def __call__(self, *, rl_module, batch: Dict[str, Any], episodes, explore=None,
                 shared_data: Optional[dict] = None, **kwargs) -> Any:
        if (not rllib_connectors.is_learner_connector(self) or rl_module is None
                or not rl_module.is_stateful() or Columns.STATE_IN in batch):
            return super().__call__(rl_module=rl_module, batch=batch, episodes=episodes,
                                    explore=explore, shared_data=shared_data, **kwargs)
        seq_len_of: Dict[Any, Optional[int]] = {}

        def max_seq_len(mid) -> Optional[int]:
            # None: a stateless module's items stay unpadded, as in RLlib's piece.
            if mid not in seq_len_of:
                stateful = mid is None or rl_module[mid].is_stateful()
                seq_len_of[mid] = rllib_connectors.max_seq_len(self, rl_module, mid) if stateful else None
            return seq_len_of[mid]

        for column, column_data in list(batch.items()):
            if column == Columns.INFOS:
                continue
            for key, items in column_data.items():
                mid = key[2] if len(key) == 3 else None
                t = max_seq_len(mid)
                if t is None:
                    continue
                column_data[key] = _pad_items(items, t)
                rllib_connectors.mark_zero_padded(shared_data, mid if mid is not None else DEFAULT_MODULE_ID)

        add_mask = not rllib_connectors.loss_mask_added(shared_data)
        # Most agent episodes share a few lengths (25-step MPE episodes, cut chunks):
        # their masks and sequence lengths are made once per length. The batch holds
        # views of the same rows; BatchIndividualItems copies them when it stacks.
        layouts: Dict[Tuple[int, int], Tuple[list, list]] = {}
        for sa_episode in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False):
            if sa_episode.module_id is not None:
                module = rl_module[sa_episode.module_id]
            else:
                module = rl_module[DEFAULT_MODULE_ID] if isinstance(rl_module, MultiRLModule) else rl_module
            if not module.is_stateful():
                continue
            key = (len(sa_episode), module.model_config["max_seq_len"])
            if key not in layouts:
                layouts[key] = mask_and_seq_lens(*key)
            mask, seq_lens = layouts[key]
            self.add_n_batch_items(batch=batch, column=Columns.SEQ_LENS, items_to_add=seq_lens,
                                   num_items=len(seq_lens), single_agent_episode=sa_episode)
            if add_mask:
                self.add_n_batch_items(batch=batch, column=Columns.LOSS_MASK, items_to_add=mask,
                                       num_items=len(mask), single_agent_episode=sa_episode)
        return batch


def use_array_zero_pad(pipeline: ConnectorPipelineV2) -> None:
    """Puts :class:`ArrayZeroPad` in place of RLlib's padding piece in ``pipeline``."""
    if any(type(c) is AddTimeDimToBatchAndZeroPad for c in pipeline.connectors):
        pipeline.insert_before(AddTimeDimToBatchAndZeroPad, ArrayZeroPad(as_learner_connector=True))
        pipeline.remove(AddTimeDimToBatchAndZeroPad)
