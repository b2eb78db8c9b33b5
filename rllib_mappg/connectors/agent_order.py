"""One agent order for every batch, the same in every process.

RLlib 2.61's connectors walk a multi-agent episode's agents through
``ConnectorV2.single_agent_episode_iterator``, which iterates
``MultiAgentEpisode.get_agents_that_stepped()`` (env-to-module) or
``MultiAgentEpisode.agent_ids`` (learner): both are ``set``s of agent ids, and a set
of strings iterates in an order that follows the per-process string hash
(``PYTHONHASHSEED``). That order decides which row of a shared module's forward
batch (and so which random draw of the action sampler) each agent gets, in which
order per-agent modules run (and consume the RNG), the row order of every train
batch and the module order of the learner's batches (and so which module gets
which minibatch permutation). A seeded run therefore differed between processes.

Rather than subclass every RLlib connector piece that iterates episodes, the
pieces here fix the order where it takes effect: ``OrderAgentsInBatch`` sits just
before ``AgentToModuleMapping`` (which turns the per-agent items into module
batches), and consumers that match module batch rows back to episodes (the
centralised-critic GAE, the lean env runner) walk agents in the same order.
"""

from __future__ import annotations

from typing import Any, Dict, Iterable, List, Optional, Tuple

from ray.rllib.connectors.common.agent_to_module_mapping import AgentToModuleMapping
from ray.rllib.connectors.connector_pipeline_v2 import ConnectorPipelineV2
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.utils.annotations import override


def _agent_key(agent_id: Any) -> Tuple[str, str]:
    # str() orders ids of any type (ints, strings, tuples) without comparing them
    # directly; the type name separates ids that print alike (1 and "1").
    return str(agent_id), type(agent_id).__name__


def agent_order(agent_ids: Iterable[Any]) -> Tuple[Any, ...]:
    """``agent_ids`` in the package's fixed order (sorted by their ``str``)."""
    return tuple(sorted(agent_ids, key=_agent_key))


def ordered_single_agent_episodes(episodes: List[Any]) -> List[Any]:
    """The single-agent episodes of ``episodes`` in the rows' order after ``OrderAgentsInBatch``.

    As ``ConnectorV2.single_agent_episode_iterator(episodes,
    agents_that_stepped_only=False)``, with every episode's agents in
    ``agent_order`` instead of set order.
    """
    out = []
    for episode in episodes:
        if isinstance(episode, MultiAgentEpisode):
            out.extend(episode.agent_episodes[aid] for aid in agent_order(episode.agent_ids))
        else:
            out.append(episode)
    return out


class OrderAgentsInBatch(ConnectorV2):
    """Puts each column's per-agent items in episode order, then ``agent_order``.

    Runs just before ``AgentToModuleMapping``, whose module batches take their
    row order and module order from the order of these items. Episodes keep the
    order in which the upstream pieces added them (the order of ``episodes``).
    Module-level columns (keyed by module id, not by (episode, agent, module)) are
    left alone.
    """

    @override(ConnectorV2)
    def __call__(self, *, rl_module: Any, batch: Dict[str, Any], episodes: List[Any],
                 explore: Optional[bool] = None, shared_data: Optional[dict] = None,
                 **kwargs) -> Any:
        for column, items in batch.items():
            if not isinstance(items, dict) or not items:
                continue
            keys = list(items)
            if not all(isinstance(k, tuple) and len(k) == 3 for k in keys):
                continue
            episode_rank: Dict[Any, int] = {}
            for eps_id, _, _ in keys:
                episode_rank.setdefault(eps_id, len(episode_rank))
            ordered = sorted(keys, key=lambda k: (episode_rank[k[0]], _agent_key(k[1])))
            if ordered != keys:
                batch[column] = {k: items[k] for k in ordered}
        return batch


def insert_agent_order(pipeline: Optional[ConnectorPipelineV2]) -> None:
    """Adds ``OrderAgentsInBatch`` before the pipeline's ``AgentToModuleMapping``, once.

    A pipeline without ``AgentToModuleMapping`` (single-agent, or default pieces
    switched off) is left alone. (RLlib's ``insert_before`` would insert before
    the last piece when the named one is missing, hence the explicit check.)
    """
    if pipeline is None:
        return
    classes = [type(c) for c in pipeline.connectors]
    if AgentToModuleMapping in classes and OrderAgentsInBatch not in classes:
        pipeline.insert_before(AgentToModuleMapping, OrderAgentsInBatch())
