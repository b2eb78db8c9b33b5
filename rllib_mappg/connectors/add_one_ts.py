"""RLlib's bootstrap-step piece with its three flag columns added as arrays."""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np

from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.utils.annotations import override
from ray.rllib.utils.postprocessing.episodes import add_one_ts_to_episodes_and_truncate

__all__ = ["ArrayAddOneTs"]


class ArrayAddOneTs(AddOneTsToEpisodesAndTruncate):
    """``AddOneTsToEpisodesAndTruncate`` that adds ``loss_mask``, ``terminateds`` and
    ``truncateds`` as one bool array per agent episode.

    RLlib 2.61's piece adds them one Python bool per step (~100,000
    ``add_batch_item`` calls per Spread-3 iteration, a quarter of the learner
    connector's time); the episodes are changed exactly as there (ids suffixed with
    the position, one step appended, unfinished chunks truncated), and after
    padding the batch holds the same bool arrays (tests/connectors/test_zero_pad.py).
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
            add_one_ts_to_episodes_and_truncate([sa_episode])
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
        shared_data["_added_loss_mask_for_valid_episode_ts"] = True
        return batch
