"""RLlib's bootstrap-step piece: flag columns added as arrays, episodes elongated
with one copy per buffer."""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np

from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.annotations import override
from ray.rllib.utils.postprocessing.episodes import add_one_ts_to_episodes_and_truncate

from rllib_mappg.rllib_internals import connectors as rllib_connectors

__all__ = ["ArrayAddOneTs", "elongate_by_one_ts"]


def _repeat_last(data: Any) -> Any:
    # One np.concatenate per leaf; None where a leaf is not a non-empty array.
    if isinstance(data, np.ndarray):
        return np.concatenate([data, data[-1:]]) if len(data) else None
    if type(data) is dict:
        out = {k: _repeat_last(v) for k, v in data.items()}
        return None if any(v is None for v in out.values()) else out
    return None


def elongate_by_one_ts(sa_episode: SingleAgentEpisode) -> None:
    """What RLlib's ``add_one_ts_to_episodes_and_truncate`` does to one episode.

    The last observation, info, action and every extra model output are repeated
    once, a 0.0 reward appended, ``t`` advanced and an unfinished episode marked
    truncated. RLlib's function appends through ``InfiniteLookbackBuffer.append``,
    which maps dm-tree over each buffer and reads its last item through the
    buffer's generic indexing: ~0.07 s per Spread-3 iteration (384 agent
    episodes), a quarter of the learner connector. Here each finalized buffer's
    ``data`` (a public attribute) is replaced by one ``np.concatenate`` per leaf.
    Buffers of another shape (list data of a non-numpy episode, tuples, empty
    arrays) go through RLlib's function, so the result is the same either way
    (tests/connectors/test_add_one_ts.py).
    """
    buffers = [sa_episode.observations, sa_episode.actions,
               *sa_episode.extra_model_outputs.values()]
    new_data = [_repeat_last(b.data) if b.finalized else None for b in buffers]
    if any(d is None for d in new_data) or not isinstance(sa_episode.rewards.data, np.ndarray):
        add_one_ts_to_episodes_and_truncate([sa_episode])
        return
    for buffer, data in zip(buffers, new_data):
        buffer.data = data
    sa_episode.infos.append(sa_episode.infos[-1])
    sa_episode.rewards.append(0.0)
    sa_episode.t += 1
    if not sa_episode.is_done:
        sa_episode.is_truncated = True


class ArrayAddOneTs(AddOneTsToEpisodesAndTruncate):
    """``AddOneTsToEpisodesAndTruncate`` that adds ``loss_mask``, ``terminateds`` and
    ``truncateds`` as one bool array per agent episode.

    RLlib 2.61's piece adds them one Python bool per step (~100,000
    ``add_batch_item`` calls per Spread-3 iteration, a quarter of the learner
    connector's time) and elongates the episodes through dm-tree (another quarter,
    see :func:`elongate_by_one_ts`); the episodes are changed exactly as there (ids
    suffixed with the position, one step appended, unfinished chunks truncated),
    and after padding the batch holds the same bool arrays
    (tests/connectors/test_zero_pad.py).
    """

    @override(AddOneTsToEpisodesAndTruncate)
    def __call__(self, *, rl_module, batch: Dict[str, Any], episodes: List[Any],
                 explore: Optional[bool] = None, shared_data: Optional[dict] = None,
                 **kwargs) -> Any:
        # Suffixed ids keep chunks of one episode in one batch apart, as in RLlib.
        if episodes and isinstance(episodes[0], MultiAgentEpisode):
            for i, ma_episode in enumerate(episodes):
                ma_episode.id_ += f"_{i}"
                for sa_episode in ma_episode.agent_episodes.values():
                    sa_episode.multi_agent_episode_id = ma_episode.id_
        for i, sa_episode in enumerate(
                self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False)):
            sa_episode.id_ += f"_{i}"
            n = len(sa_episode)
            elongate_by_one_ts(sa_episode)
            # Real steps, then the appended bootstrap step (masked, never an end).
            mask = np.ones(n + 1, dtype=bool)
            mask[n] = False
            ends = {Columns.TERMINATEDS: sa_episode.is_terminated,
                    Columns.TRUNCATEDS: sa_episode.is_truncated}
            self.add_n_batch_items(batch, Columns.LOSS_MASK, mask, n + 1, sa_episode)
            for column, at_end in ends.items():
                flags = np.zeros(n + 1, dtype=bool)
                if n:
                    flags[n - 1] = at_end
                self.add_n_batch_items(batch, column, flags, n + 1, sa_episode)
        rllib_connectors.mark_loss_mask_added(shared_data)
        return batch
