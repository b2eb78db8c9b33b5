"""Framework-independent part of MAPPG's learner: connectors and the aux-phase buffer."""

from __future__ import annotations

import abc
from typing import Any, Dict, List, Optional

import numpy as np
import tree

from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.learner import Learner
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override

from rllib_mappg.connectors.add_one_ts import ArrayAddOneTs
from rllib_mappg.connectors.add_states import use_array_add_states
from rllib_mappg.connectors.agent_order import insert_agent_order
from rllib_mappg.connectors.centralised_critic_gae import CentralisedCriticGAE
from rllib_mappg.connectors.zero_pad import use_array_zero_pad
from rllib_mappg.names import AUX_BUFFER_COMPONENT, CRITIC_MODULE_ID, CRITIC_ROWS, CRITIC_STATE_IN
from rllib_mappg.rllib_internals import learner as rllib_learner
from rllib_mappg.torch import distributed

#: Columns of each policy-phase train batch kept for the aux phase.
AUX_COLUMNS = (
    Columns.OBS,
    Columns.STATE_IN,
    Columns.LOSS_MASK,
    Postprocessing.VALUE_TARGETS,
    # A recurrent critic's GRU states at the sequence starts, for its aux epochs.
    CRITIC_STATE_IN,
    # Which rows the critic's aux epochs train on (the others repeat them).
    CRITIC_ROWS,
)



def _to_numpy(x):
    return x.detach().cpu().numpy() if hasattr(x, "detach") else x


AuxBufferState = Dict[str, List[Dict[str, Any]]]


def merge_aux_buffers(buffers: List[AuxBufferState]) -> AuxBufferState:
    """One checkpointable aux buffer from several learners' (numpy) buffers.

    Iteration k of the merged buffer holds the rows of every learner's iteration
    k, so the count of buffered iterations (which sets the aux minibatch count)
    survives; a restore into N learners gives each a 1/N row share of each.
    """
    merged: AuxBufferState = {}
    for mid in sorted({mid for b in buffers for mid in b}, key=str):
        per_learner = [b[mid] for b in buffers if mid in b]
        merged[mid] = [
            tree.map_structure(lambda *xs: np.concatenate(xs, axis=0),
                               *[chunks[k] for chunks in per_learner if len(chunks) > k])
            for k in range(max(len(chunks) for chunks in per_learner))
        ]
    return merged


class MAPPGLearner(Learner, abc.ABC):
    """Learner with a centralised-critic GAE pipeline and an aux-phase data buffer.

    Every policy-phase train batch (after the learner connector, so with value
    targets, zero-padded sequences and GRU states at chunk starts) is kept until
    the next aux phase, which trains on all of them and then drops them. The
    buffer is part of the learner's state (``mappg_aux_buffer``), so a run restored
    mid-cycle runs its next aux phase on the same iterations as without the
    interruption.
    """

    @override(Learner)
    def build(self) -> None:
        super().build()
        self._aux_buffer: Dict[str, List[Dict[str, Any]]] = {}
        # All learners' buffers, merged by the algorithm for a multi-learner checkpoint.
        self._staged_aux_buffer: Optional[AuxBufferState] = None
        pipeline = rllib_learner.learner_connector(self)
        if (
            pipeline is not None
            and self.config.add_default_connectors_to_learner_pipeline
        ):
            arrays = self.config.use_array_connectors
            # As in PPOLearner: elongate episodes by one step so the bootstrap value
            # comes out of the same critic pass (RLlib's piece, or the same with
            # flags as arrays), and compute GAE last.
            pipeline.prepend(
                ArrayAddOneTs() if arrays else AddOneTsToEpisodesAndTruncate())
            pipeline.append(
                CentralisedCriticGAE(
                    gamma=self.config.gamma,
                    lambda_=self.config.lambda_,
                    bootstrap_time_limit=self.config.bootstrap_time_limit,
                )
            )
            # Rows and modules in a fixed agent order, not in the per-process set
            # order of RLlib's episode iteration (CentralisedCriticGAE reads the
            # rows back in that order).
            insert_agent_order(pipeline)
            if arrays:
                # RLlib's padding piece with array copies (the same batch, a fraction
                # of the time), and its GRU-state piece with array slices (the same
                # states).
                use_array_zero_pad(pipeline)
                use_array_add_states(pipeline)

    @classmethod
    @override(Learner)
    def rl_module_required_apis(cls) -> list[type]:
        # The actors need no value function: the critic is a module of its own.
        return []

    @override(Learner)
    def _make_batch_if_necessary(self, training_data):
        # The one place where the finished train batch of an update() is visible
        # before minibatching: keep what the aux phase needs. (Re-running the
        # connector later is not an option: it mutates the episodes.)
        batch = super()._make_batch_if_necessary(training_data)
        if self.config.use_aux_phase and batch is not None:
            for module_id, module_batch in batch.policy_batches.items():
                if module_id == CRITIC_MODULE_ID or len(module_batch) == 0:
                    continue
                kept = {
                    col: tree.map_structure(lambda x: x, module_batch[col])
                    for col in AUX_COLUMNS
                    if col in module_batch
                }
                self._aux_buffer.setdefault(module_id, []).append(kept)
        return batch

    @override(Learner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        if rllib_learner.wants_component(self, AUX_BUFFER_COMPONENT, components, not_components):
            state[AUX_BUFFER_COMPONENT] = (
                self._staged_aux_buffer if self._staged_aux_buffer is not None
                else self.aux_buffer_state())
        return state

    @override(Learner)
    def set_state(self, state) -> None:
        super().set_state(state)
        if AUX_BUFFER_COMPONENT in state:
            # Every learner of a group receives the same (merged) buffer and keeps
            # its own row share of each buffered iteration.
            n, r = distributed.world_size(), distributed.rank()
            self._aux_buffer = {
                mid: [tree.map_structure(
                    lambda x: self._to_tensor(np.array_split(np.asarray(x), n)[r]), chunk)
                    for chunk in chunks]
                for mid, chunks in state[AUX_BUFFER_COMPONENT].items()
            }

    def aux_buffer_state(self) -> AuxBufferState:
        """This learner's aux buffer as numpy arrays (its checkpoint form)."""
        return {
            mid: [tree.map_structure(_to_numpy, chunk) for chunk in chunks]
            for mid, chunks in self._aux_buffer.items()
        }

    def stage_aux_buffer(self, merged: Optional[AuxBufferState]) -> None:
        """Makes ``get_state`` return ``merged`` (all learners' buffers) instead of
        this learner's own until called with None: RLlib writes a multi-learner
        checkpoint from the first learner's state alone."""
        self._staged_aux_buffer = merged

    @abc.abstractmethod
    def _to_tensor(self, array):
        """A numpy array from a checkpoint as a tensor on this learner's device."""

    def aux_buffer_size(self) -> Dict[str, int]:
        """Number of buffered sequences (rows of the padded batch) per module."""
        return {
            mid: sum(int(chunk[Columns.LOSS_MASK].shape[0]) for chunk in chunks)
            for mid, chunks in self._aux_buffer.items()
        }

    def clear_aux_buffer(self) -> None:
        self._aux_buffer = {}

    @abc.abstractmethod
    def run_aux_phase(self, *, kl_coeff: float) -> Dict[str, Dict[str, float]]:
        """Runs one auxiliary phase on the buffered data and clears the buffer.

        Args:
            kl_coeff: weight of the KL term: 1/t_k for mirror descent, beta_clone
                for ``aux_kl="ppg"``.

        Returns:
            Phase means per module: ``aux_value_loss``, ``aux_kl``, ``aux_loss``
            for actors, ``aux_critic_loss`` for the critic, and ``md_beta``,
            ``aux_num_sequences`` under ``ALL_MODULES``.
        """
