"""GAE for every actor module from the one centralised critic V_phi(s)."""

from __future__ import annotations

from typing import Any, Dict, List

import numpy as np
import torch

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets
from ray.rllib.utils.postprocessing.zero_padding import (
    split_and_zero_pad_n_episodes,
    unpad_data_if_necessary,
)
from ray.rllib.utils.typing import EpisodeType

from rllib_mappg.torch.centralised_critic_torch_rl_module import CRITIC_MODULE_ID


class CentralisedCriticGAE(ConnectorV2):
    """Learner connector piece: advantages and value targets from V_phi(s).

    RLlib's ``GeneralAdvantageEstimation`` asks each module for its own values; in
    MAPPO every actor module is scored by the one learner-only critic on the
    global state ``obs["state"]`` instead. Must run last in the learner pipeline,
    after ``AddOneTsToEpisodesAndTruncate`` elongated every episode by the
    bootstrap step. Adds, per actor module:

    - ``advantages``: GAE(gamma, lambda) on de-normalised critic values,
      standardised over the module's batch (MAPPO's advantage normalisation);
    - ``value_targets``: the returns R_hat (returns scale, not normalised), the
      targets of both the critic and the aux value head;
    - ``vf_preds``: the critic's normalised predictions, for value clipping.

    Args:
        gamma: discount factor.
        lambda_: GAE lambda.
    """

    def __init__(self, input_observation_space=None, input_action_space=None, *,
                 gamma: float, lambda_: float):
        super().__init__(input_observation_space, input_action_space)
        self.gamma = gamma
        self.lambda_ = lambda_

    @override(ConnectorV2)
    def __call__(self, *, rl_module: MultiRLModule, episodes: List[EpisodeType],
                 batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        critic = rl_module[CRITIC_MODULE_ID].unwrapped()
        sa_episodes = list(
            self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False)
        )
        for module_id, module_batch in batch.items():
            if module_id == CRITIC_MODULE_ID:
                continue
            module = rl_module[module_id].unwrapped()
            state = module_batch[Columns.OBS]["state"]
            with torch.no_grad():
                vf_norm = critic.values_from_state(state)
                vf = critic.value_norm.denormalize(vf_norm)
            episode_lens = [len(e) for e in sa_episodes if e.module_id in (None, module_id)]

            def unpad(x):
                if isinstance(x, torch.Tensor):
                    x = x.detach().cpu().numpy()
                return unpad_data_if_necessary(episode_lens, np.asarray(x))

            values = unpad(vf)
            targets = compute_value_targets(
                values=values,
                rewards=unpad(module_batch[Columns.REWARDS]),
                terminateds=unpad(module_batch[Columns.TERMINATEDS]).astype(np.float32),
                truncateds=unpad(module_batch[Columns.TRUNCATEDS]).astype(np.float32),
                gamma=self.gamma,
                lambda_=self.lambda_,
            )
            advantages = targets - values
            advantages = (advantages - advantages.mean()) / max(1e-4, advantages.std())
            if module.is_stateful():
                max_seq_len = module.model_config["max_seq_len"]
                advantages, targets = (
                    np.stack(split_and_zero_pad_n_episodes(
                        x, episode_lens=episode_lens, max_seq_len=max_seq_len), axis=0)
                    for x in (advantages, targets)
                )
            device = state.device
            module_batch[Postprocessing.ADVANTAGES] = torch.as_tensor(
                advantages, dtype=torch.float32, device=device)
            module_batch[Postprocessing.VALUE_TARGETS] = torch.as_tensor(
                targets, dtype=torch.float32, device=device)
            module_batch[Columns.VF_PREDS] = vf_norm
        return batch
