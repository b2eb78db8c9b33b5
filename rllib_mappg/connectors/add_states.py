"""RLlib's GRU-state piece for learner pipelines, with array slices per episode.

RLlib 2.61's ``AddStatesFromEpisodesToBatch`` computes, for every agent episode of
a train batch, the module's initial state (a torch call and a numpy conversion)
and reads the episode's ``state_out`` column through the lookback buffer's generic
indexing and dm-tree: ~0.04 s per Spread-3 iteration (384 agent episodes), an
eighth of the learner connector. The piece here gives the same ``state_in``
items from one slice per state leaf, the initial state computed once per module
and call.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

import numpy as np

from ray.rllib.connectors.common.add_states_from_episodes_to_batch import (
    AddStatesFromEpisodesToBatch,
)
from ray.rllib.connectors.connector_pipeline_v2 import ConnectorPipelineV2
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.utils.annotations import override
from ray.rllib.utils.numpy import convert_to_numpy

from rllib_mappg.rllib_internals import connectors as rllib_connectors

__all__ = ["ArrayAddStates", "use_array_add_states"]


def _leaves(data: Any) -> Optional[Dict[Any, np.ndarray]]:
    # A state column this piece handles: one array, or a flat dict of arrays (the
    # GRU modules' {"h": ...}); None for anything else.
    if isinstance(data, np.ndarray):
        return {None: data}
    if type(data) is dict and all(isinstance(v, np.ndarray) for v in data.values()):
        return data
    return None


class ArrayAddStates(AddStatesFromEpisodesToBatch):
    """``AddStatesFromEpisodesToBatch`` for learner pipelines, by array slicing.

    For each stateful agent episode the ``state_in`` of its k-th ``max_seq_len``
    sequence is the ``state_out`` of the step before it: the module's initial
    state for an episode's first sequence, the previous chunk's last
    ``state_out`` (the lookback) for a chunk that continues an episode. Output
    identical to RLlib's piece (tests/connectors/test_add_one_ts.py); env-to-module
    use, batches with ``next_obs``, and episodes whose state column is not a
    finalized array (or flat dict of arrays) with its lookback go through RLlib's
    code.
    """

    @override(AddStatesFromEpisodesToBatch)
    def __call__(self, *, rl_module, batch: Dict[str, Any], episodes: List[Any],
                 explore: Optional[bool] = None, shared_data: Optional[dict] = None,
                 **kwargs) -> Any:
        # RLlib's early outs (stateless module, states already there) stay RLlib's.
        handled = (rllib_connectors.is_learner_connector(self) and rl_module is not None
                   and rl_module.is_stateful() and Columns.STATE_IN not in batch
                   and Columns.NEXT_OBS not in batch)
        plan = self._plan(rl_module, episodes) if handled else None
        if plan is None:
            return super().__call__(rl_module=rl_module, batch=batch, episodes=episodes,
                                    explore=explore, shared_data=shared_data, **kwargs)
        for sa_episode, module, initial, states, lookback in plan:
            first = initial if sa_episode.t_started == 0 else {
                k: v[lookback - 1] for k, v in states.items()}
            max_seq_len = module.model_config["max_seq_len"]
            # RLlib's concatenate([first], state_outs[:-1])[::max_seq_len], sliced.
            items = {k: np.concatenate([first[k][np.newaxis],
                                        states[k][lookback + max_seq_len - 1:-1:max_seq_len]])
                     for k in first}
            self.add_n_batch_items(
                batch=batch, column=Columns.STATE_IN,
                items_to_add=items[None] if None in items else items,
                num_items=int(math.ceil(len(sa_episode) / max_seq_len)),
                single_agent_episode=sa_episode,
            )
        return batch

    def _plan(self, rl_module, episodes) -> Optional[List[Any]]:
        """(episode, module, initial state, state leaves, lookback) per stateful
        agent episode, or None where any episode needs RLlib's code path."""
        plan, initial_of = [], {}
        for sa_episode in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False):
            mid = sa_episode.module_id
            if mid is not None:
                module = rl_module[mid]
            else:
                module = (rl_module[DEFAULT_MODULE_ID] if isinstance(rl_module, MultiRLModule)
                          else rl_module)
            if not module.is_stateful():
                continue
            if mid not in initial_of:
                initial_of[mid] = _leaves(convert_to_numpy(module.get_initial_state()))
            initial = initial_of[mid]
            buffer = sa_episode.extra_model_outputs.get(Columns.STATE_OUT)
            states = _leaves(buffer.data) if buffer is not None and buffer.finalized else None
            if (initial is None or states is None or list(states) != list(initial)
                    or (sa_episode.t_started > 0 and buffer.lookback < 1)):
                return None
            plan.append((sa_episode, module, initial, states, buffer.lookback))
        return plan


def use_array_add_states(pipeline: ConnectorPipelineV2) -> None:
    """Puts :class:`ArrayAddStates` in place of RLlib's state piece in ``pipeline``."""
    if any(type(c) is AddStatesFromEpisodesToBatch for c in pipeline.connectors):
        pipeline.insert_before(AddStatesFromEpisodesToBatch,
                               ArrayAddStates(as_learner_connector=True))
        pipeline.remove(AddStatesFromEpisodesToBatch)
