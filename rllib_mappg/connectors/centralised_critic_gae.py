"""GAE for every actor module from the one centralised critic V_phi(s)."""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets
from ray.rllib.utils.typing import EpisodeType

from rllib_mappg.connectors.agent_order import ordered_single_agent_episodes
from rllib_mappg.connectors.zero_pad import pad_episodes, unpad_episodes
from rllib_mappg.names import CRITIC_MODULE_ID, CRITIC_ROWS, CRITIC_STATE_IN
from rllib_mappg.rllib_internals import connectors as rllib_connectors
from rllib_mappg.torch import distributed


def _valid_rows(module_batch: Dict[str, Any], episode_lens: List[int], unpad) -> np.ndarray:
    """Boolean mask of the real steps in the unpadded (episode-concatenated) rows."""
    if Columns.LOSS_MASK in module_batch:
        return unpad(module_batch[Columns.LOSS_MASK]).astype(bool)
    # No loss mask (a pipeline without AddOneTsToEpisodesAndTruncate's column):
    # every episode still ends in its bootstrap row.
    valid = np.ones(int(sum(episode_lens)), dtype=bool)
    valid[np.cumsum(episode_lens) - 1] = False
    return valid


def _repeated_episodes(episodes: List[Any], n_units: List[int], state: torch.Tensor) -> np.ndarray:
    """Per agent episode, the index of the first agent episode of the same
    multi-agent episode chunk (same start, same length) with byte-identical
    global-state rows (itself if none): the candidates whose critic rows may repeat
    another agent's. Matching on the states pairs the agents that share a state even
    where an earlier agent of the chunk has one of its own. The state bytes are part
    of the dict key, so a match is exact (the dict compares keys whose hashes agree),
    and :func:`critic_rows` need not compare the state again."""
    rows = state.detach().cpu().numpy()
    starts = np.cumsum([0] + list(n_units[:-1]))
    first: Dict[Tuple[Any, int, int, bytes], int] = {}
    return np.array([
        first.setdefault((e.multi_agent_episode_id, e.t_started, n, rows[a:a + n].tobytes()), i)
        for i, (e, a, n) in enumerate(zip(episodes, starts, n_units))], dtype=np.int64)


def _unit_sources(ref: np.ndarray, n_units: List[int]) -> np.ndarray:
    """Per row (a sequence of a stateful module, a step otherwise), the row it
    repeats under the episode mapping ``ref`` (itself where ``ref[i] == i``)."""
    starts = np.cumsum([0] + list(n_units[:-1])).astype(np.int64)
    episode = np.repeat(np.arange(len(n_units)), n_units)
    offset = np.arange(int(sum(n_units))) - starts[episode]
    return starts[ref[episode]] + offset


def _equal_rows(columns: List[torch.Tensor], rows: np.ndarray, src: np.ndarray) -> np.ndarray:
    """For each pair (rows[j], src[j]): whether all ``columns`` agree exactly there."""
    if not len(rows):
        return np.zeros(0, dtype=bool)
    device = columns[0].device
    rows_t, src_t = (torch.as_tensor(x, device=device) for x in (rows, src))
    same = torch.ones(len(rows), dtype=torch.bool, device=device)
    for col in columns:
        same &= (col[rows_t] == col[src_t]).reshape(len(rows), -1).all(dim=1)
    return same.cpu().numpy()


def critic_rows(episodes: List[Any], episode_lens: List[int], seq_len: Optional[int],
                state: torch.Tensor, columns: List[torch.Tensor]) -> torch.Tensor:
    """``critic_rows`` of one module batch: False for each row (a sequence of a
    stateful module, a step otherwise) that repeats, in ``state`` and every one of
    ``columns``, the same row of an earlier agent episode of the same multi-agent
    episode chunk (same start and length). The check is exact, so envs whose
    agents see different global states or rewards keep all their rows."""
    n_units = [math.ceil(n / seq_len) if seq_len else n for n in episode_lens]
    src = _unit_sources(_repeated_episodes(episodes, n_units, state), n_units)
    keep = src == np.arange(len(src))
    dup = np.flatnonzero(~keep)
    # The state matched exactly in _repeated_episodes; the other columns here (on
    # Spread-8 the state's gather was most of this function's time).
    keep[dup[~_equal_rows(columns, dup, src[dup])]] = True
    return torch.as_tensor(keep, device=state.device)


class CentralisedCriticGAE(ConnectorV2):
    """Learner connector piece: advantages and value targets from V_phi(s).

    RLlib's ``GeneralAdvantageEstimation`` asks each module for its own values; in
    MAPPO every actor module is scored by the one learner-only critic on the
    global state ``obs["state"]`` instead. Must run last in the learner pipeline,
    after ``AddOneTsToEpisodesAndTruncate`` elongated every episode by the
    bootstrap step, in a pipeline where ``OrderAgentsInBatch`` precedes
    ``AgentToModuleMapping`` (rows are matched to episodes in ``agent_order``).
    Adds, per actor module:

    - ``advantages``: GAE(gamma, lambda) on de-normalised critic values,
      standardised with the mean and std of the module's *valid* steps (MAPPO's
      advantage normalisation over active steps). The bootstrap row that
      ``AddOneTsToEpisodesAndTruncate`` appends to every episode (and any zero
      padding) is left out: its "advantage" runs on into the next episode's
      values and is noise;
    - ``value_targets``: the returns R_hat (returns scale, not normalised), the
      targets of both the critic and the aux value head;
    - ``vf_preds``: the critic's normalised predictions, for value clipping;
    - ``critic_rows``: which rows the critic trains on (:func:`critic_rows`: not
      the copies that a shared policy's other agents hold of the same env steps);
    - ``critic_state_in`` (recurrent critic only, ``critic_gru_hidden`` > 0): the
      critic's GRU state at the start of every training sequence. The GRU runs
      through each episode chunk from zeros at the episode start; a chunk that
      continues an episode from the previous call starts from the state this
      connector kept at that chunk's end (zeros after a restore, or where another
      learner saw the previous chunk).

    Args:
        gamma: discount factor.
        lambda_: GAE lambda.
        bootstrap_time_limit: True (RLlib's rule): an episode the env truncated
            (time limit) bootstraps from V(s_T). False (the official MAPPO code's
            rule, ``use_proper_time_limits=False``): the time limit is treated as a
            terminal state, no bootstrap. Chunks of episodes that go on in the next
            ``sample()`` call always bootstrap.
    """

    def __init__(self, input_observation_space=None, input_action_space=None, *,
                 gamma: float, lambda_: float, bootstrap_time_limit: bool = True):
        super().__init__(input_observation_space, input_action_space)
        self.gamma = gamma
        self.lambda_ = lambda_
        self.bootstrap_time_limit = bootstrap_time_limit
        # Recurrent critic: GRU state entering each unfinished episode's next chunk,
        # keyed by (multi-agent episode id, agent id); only the last call's kept.
        self._critic_h: Dict[Tuple[Any, Any], torch.Tensor] = {}
        self._next_critic_h: Dict[Tuple[Any, Any], torch.Tensor] = {}

    def _recurrent_values(self, critic, state: torch.Tensor, episodes, episode_lens,
                          ids_suffixed: bool) -> Tuple[torch.Tensor, torch.Tensor]:
        """Normalised values [B, T] and GRU states at sequence starts [B, H].

        ``state`` holds each episode's rows split into consecutive zero-padded
        sequences of length T (RLlib's layout for stateful modules); the GRU state
        flows from one sequence of an episode into the next. All episodes' k-th
        sequences run as one batch.
        """
        T = state.shape[1]
        n_seqs = [math.ceil(n / T) for n in episode_lens]
        if sum(n_seqs) != state.shape[0]:
            raise ValueError(
                f"CentralisedCriticGAE: {state.shape[0]} sequences in the batch, but the "
                f"episodes make {sum(n_seqs)} of length {T}. The recurrent critic needs "
                "the actor's max_seq_len layout (run this connector last).")
        starts = np.cumsum([0] + n_seqs[:-1])
        zeros = torch.zeros(critic.gru_hidden, device=state.device)
        # AddOneTsToEpisodesAndTruncate appends "_<position in this batch>" to every
        # multi-agent episode's id, so the id an episode keeps across calls is the
        # part before that suffix.
        keys = [((e.multi_agent_episode_id or "").rsplit("_", 1)[0] if ids_suffixed
                 else e.multi_agent_episode_id, e.agent_id) for e in episodes]
        h = torch.stack([
            self._critic_h.get(key, zeros) if e.t_started > 0 else zeros
            for key, e in zip(keys, episodes)
        ])
        # Agent episodes that repeat another's (a shared policy's agents of one
        # env: the same global states, matched exactly, and the same GRU state in)
        # run once and are copied.
        ref = _repeated_episodes(episodes, n_seqs, state)
        maybe = np.flatnonzero(ref != np.arange(len(ref)))
        h_differs = maybe[~_equal_rows([h], maybe, ref[maybe])]
        ref[h_differs] = h_differs
        unique = ref == np.arange(len(ref))
        values = torch.zeros(state.shape[:2], device=state.device)
        h_in = torch.zeros((state.shape[0], critic.gru_hidden), device=state.device)
        outs = torch.zeros((*state.shape[:2], critic.gru_hidden), device=state.device)
        n_arr = np.asarray(n_seqs)
        for k in range(max(n_seqs, default=0)):
            eps = np.flatnonzero((n_arr > k) & unique)
            rows = torch.as_tensor(starts[eps] + k, device=state.device)
            eps_t = torch.as_tensor(eps, device=state.device)
            v, out = critic.sequence_values(state[rows], h[eps_t])
            values[rows], h_in[rows], outs[rows] = v, h[eps_t], out
            h[eps_t] = out[:, -1]
        src = _unit_sources(ref, n_seqs)
        copied = np.flatnonzero(src != np.arange(len(src)))
        if len(copied):
            to, frm = (torch.as_tensor(x, device=state.device) for x in (copied, src[copied]))
            values[to], h_in[to], outs[to] = values[frm], h_in[frm], outs[frm]
        # The state entering each chunk's bootstrap row is the one its next chunk
        # (same episode, next call) starts from.
        for i, key in enumerate(keys):
            last = episode_lens[i] - 1
            seq, offset = starts[i] + last // T, last % T
            self._next_critic_h[key] = h_in[seq] if offset == 0 else outs[seq, offset - 1]
        return values, h_in

    @override(ConnectorV2)
    def __call__(self, *, rl_module: MultiRLModule, episodes: List[EpisodeType],
                 batch: Dict[str, Any], shared_data: Optional[dict] = None,
                 **kwargs) -> Dict[str, Any]:
        critic = rl_module[CRITIC_MODULE_ID].unwrapped()
        # The rows' order: OrderAgentsInBatch ran before AgentToModuleMapping.
        sa_episodes = ordered_single_agent_episodes(episodes)
        # AddOneTsToEpisodesAndTruncate marks every single-agent chunk truncated, so
        # whether the *env* truncated it is read off its multi-agent episode.
        env_truncated_ids = set() if self.bootstrap_time_limit else {
            e.id_ for e in episodes if getattr(e, "is_truncated", False)
        }
        computed, module_episodes_of = {}, {}
        for module_id, module_batch in batch.items():
            if module_id == CRITIC_MODULE_ID:
                continue
            module = rl_module[module_id].unwrapped()
            state = module_batch[Columns.OBS]["state"]
            module_episodes = [e for e in sa_episodes if e.module_id in (None, module_id)]
            module_episodes_of[module_id] = module_episodes
            episode_lens = [len(e) for e in module_episodes]
            with torch.no_grad():
                if critic.is_recurrent:
                    vf_norm, critic_h = self._recurrent_values(
                        critic, state, module_episodes, episode_lens,
                        ids_suffixed=rllib_connectors.loss_mask_added(shared_data))
                    module_batch[CRITIC_STATE_IN] = critic_h
                else:
                    vf_norm = critic.values_from_state(state)
                vf = critic.value_norm.denormalize(vf_norm)

            def unpad(x):
                if isinstance(x, torch.Tensor):
                    x = x.detach().cpu().numpy()
                return unpad_episodes(x, episode_lens)

            values = unpad(vf)
            terminateds = unpad(module_batch[Columns.TERMINATEDS]).astype(np.float32)
            truncateds = unpad(module_batch[Columns.TRUNCATEDS]).astype(np.float32)
            if not self.bootstrap_time_limit:
                ends = np.cumsum(episode_lens) - 2  # last real step of each episode
                for end, e in zip(ends, module_episodes):
                    if e.multi_agent_episode_id in env_truncated_ids:
                        terminateds[end] = 1.0
            targets = compute_value_targets(
                values=values,
                rewards=unpad(module_batch[Columns.REWARDS]),
                terminateds=terminateds,
                truncateds=truncateds,
                gamma=self.gamma,
                lambda_=self.lambda_,
            )
            advantages = targets - values
            valid = _valid_rows(module_batch, episode_lens, unpad)
            computed[module_id] = (advantages, targets, advantages[valid], episode_lens)
            module_batch[Columns.VF_PREDS] = vf_norm

        moments = self._advantage_moments(rl_module, computed)
        for module_id, (advantages, targets, adv_valid, episode_lens) in computed.items():
            module_batch = batch[module_id]
            module = rl_module[module_id].unwrapped()
            mean, std = moments[module_id] if moments else (adv_valid.mean(), adv_valid.std())
            advantages = (advantages - mean) / max(1e-4, std)
            if module.is_stateful():
                max_seq_len = module.model_config["max_seq_len"]
                advantages, targets = (pad_episodes(x, episode_lens, max_seq_len)
                                       for x in (advantages, targets))
            device = module_batch[Columns.VF_PREDS].device
            module_batch[Postprocessing.ADVANTAGES] = torch.as_tensor(
                advantages, dtype=torch.float32, device=device)
            module_batch[Postprocessing.VALUE_TARGETS] = torch.as_tensor(
                targets, dtype=torch.float32, device=device)
            # Targets compared on the loss-masked steps only: a bootstrap row's target
            # runs on into whatever episode follows it in the batch.
            mask = module_batch.get(Columns.LOSS_MASK)
            if mask is None:
                continue
            module_batch[CRITIC_ROWS] = critic_rows(
                module_episodes_of[module_id], episode_lens,
                module.model_config["max_seq_len"] if module.is_stateful() else None,
                module_batch[Columns.OBS]["state"],
                [mask, torch.where(mask, module_batch[Postprocessing.VALUE_TARGETS], 0.0),
                 module_batch[Columns.VF_PREDS]]
                + ([module_batch[CRITIC_STATE_IN]] if CRITIC_STATE_IN in module_batch else []))
        self._critic_h, self._next_critic_h = self._next_critic_h, {}
        return batch

    @staticmethod
    def _advantage_moments(rl_module, computed) -> Optional[Dict[Any, Tuple[float, float]]]:
        """Per module mean and std of the valid advantages over all learners' shards
        (one all-reduce), so several learners standardise as one learner would;
        None with a single learner (numpy's own mean/std there)."""
        if distributed.world_size() == 1:
            return None
        # Every learner lists the same modules, with zeros where it has no rows.
        ids = sorted((mid for mid in rl_module.keys() if mid != CRITIC_MODULE_ID), key=str)
        local = np.zeros((len(ids), 3), dtype=np.float64)
        for i, mid in enumerate(ids):
            if mid in computed:
                adv = computed[mid][2].astype(np.float64)
                local[i] = (adv.size, adv.sum(), (adv**2).sum())
        total = distributed.all_reduce_sum(torch.from_numpy(local)).numpy()
        moments = {}
        for i, mid in enumerate(ids):
            n, s, ss = total[i]
            mean = s / max(n, 1.0)
            moments[mid] = (mean, float(np.sqrt(max(ss / max(n, 1.0) - mean**2, 0.0))))
        return moments
