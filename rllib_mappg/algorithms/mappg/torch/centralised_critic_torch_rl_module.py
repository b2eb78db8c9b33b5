"""The centralised critic V_phi(s) shared by all agents, and its value normaliser."""

from __future__ import annotations

from typing import Any, Dict, Optional

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.annotations import override

from rllib_mappg.names import CRITIC_MODULE_ID, CRITIC_STATE_IN  # noqa: F401  (re-exported)
from rllib_mappg.torch.layers import dense_stack, init_linear, optional_gru
from rllib_mappg.algorithms.mappg.torch.model_config import critic_model_config


class ValueNorm(nn.Module):
    """Running mean/std of value targets with debiasing (MAPPO's ValueNorm).

    The critic predicts normalised values; targets are normalised with these
    statistics before the loss and predictions are de-normalised before GAE. The
    statistics are buffers, so they live in the module's state dict and travel
    with checkpoints and weight syncs.

    Args:
        beta: EMA decay per update (default 0.99999, as MAPPO).
        epsilon: floor of the debiasing term and of the variance.
    """

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5):
        super().__init__()
        self.beta = beta
        self.epsilon = epsilon
        self.register_buffer("running_mean", torch.zeros(()))
        self.register_buffer("running_mean_sq", torch.zeros(()))
        self.register_buffer("debiasing_term", torch.zeros(()))

    def mean_var(self) -> tuple[torch.Tensor, torch.Tensor]:
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        mean_sq = self.running_mean_sq / debias
        var = (mean_sq - mean**2).clamp(min=1e-2)
        return mean, var

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().reshape(-1).to(self.running_mean.dtype)
        if x.numel() == 0:
            return
        self.update_moments(x.mean(), (x**2).mean())

    @torch.no_grad()
    def update_moments(self, mean: torch.Tensor, mean_sq: torch.Tensor) -> None:
        """One EMA step from a batch's mean and mean of squares (e.g. pooled
        over several learners' shards)."""
        w = self.beta
        self.running_mean.mul_(w).add_(mean.to(self.running_mean.dtype) * (1.0 - w))
        self.running_mean_sq.mul_(w).add_(mean_sq.to(self.running_mean.dtype) * (1.0 - w))
        self.debiasing_term.mul_(w).add_(1.0 - w)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return (x - mean) / torch.sqrt(var)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return x * torch.sqrt(var) + mean


class CentralisedCriticTorchRLModule(TorchRLModule, ValueFunctionAPI):
    """V_phi(s): an MLP (optionally + GRU) on the global state, trained only on the learner.

    Built with ``learner_only=True``, so env runners never hold it: acting never
    sees the state. ``compute_values`` returns *normalised* values (see
    :class:`ValueNorm`); :meth:`denormalized_values` gives returns-scale values.

    Observation space: the global-state ``Box``, or the agents' ``Dict`` space
    (its ``"state"`` entry is used). ``model_config`` keys:
        critic_hidden (``[64, 64]``): MLP widths.
        feature_norm (True): LayerNorm on the raw state.
        activation ("relu"), layer_norm (False), orthogonal_init (False): as for
            the actor (``MAPPGActorTorchRLModule``); the value head gets gain 1.
        critic_gru_hidden (0): 0 keeps the critic an MLP of the current state;
            > 0 adds a GRU of that width after the MLP (then LayerNorm if
            ``layer_norm``), as the official MAPPO's recurrent critic (R_Critic): its
            value can depend on the state history, e.g. count steps to a time limit.
            The GRU runs on the learner only: ``CentralisedCriticGAE`` carries its
            state through every episode and stores it at each training sequence's
            start (``CRITIC_STATE_IN``), computed by the critic before the update, as
            the official code stores rollout states.
        value_norm_beta (0.99999): ValueNorm EMA decay.
    """

    @override(TorchRLModule)
    def setup(self) -> None:
        cfg = critic_model_config(self.model_config)
        space = self.observation_space
        if isinstance(space, gym.spaces.Dict):
            space = space["state"]
        self._net, out_size = dense_stack(
            int(np.prod(space.shape)), cfg["critic_hidden"], input_norm=cfg["feature_norm"],
            activation=cfg["activation"], layer_norm=cfg["layer_norm"],
            orthogonal=cfg["orthogonal_init"])
        self.gru_hidden = int(cfg["critic_gru_hidden"])
        self._gru, self._gru_out_norm, out_size = optional_gru(
            out_size, self.gru_hidden, orthogonal=cfg["orthogonal_init"],
            layer_norm=cfg["layer_norm"])
        self._v_head = init_linear(nn.Linear(out_size, 1), 1.0, cfg["orthogonal_init"])
        self.value_norm = ValueNorm(beta=cfg["value_norm_beta"])

    @property
    def is_recurrent(self) -> bool:
        return self.gru_hidden > 0

    def values_from_state(self, state: torch.Tensor) -> torch.Tensor:
        """Normalised V(s) of an MLP critic for states [..., s_dim] -> [...]."""
        if self.is_recurrent:
            raise ValueError("A recurrent critic needs its GRU state: use sequence_values().")
        return self._v_head(self._net(state)).squeeze(-1)

    def sequence_values(self, state: torch.Tensor, h0: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """Recurrent critic over sequences: states [B, T, s_dim], GRU states [B, H].

        Returns the normalised values [B, T] and the GRU output after each step
        [B, T, H] (the state the next step starts from).
        """
        out, _ = self._gru(self._net(state), h0.unsqueeze(0).contiguous())
        return self._v_head(self._gru_out_norm(out)).squeeze(-1), out

    def batch_values(self, module_batch: Dict[str, Any]) -> torch.Tensor:
        """Normalised values for an actor module's train batch ([B, T] or [N])."""
        state = module_batch[Columns.OBS]["state"]
        if not self.is_recurrent:
            return self.values_from_state(state)
        return self.sequence_values(state, module_batch[CRITIC_STATE_IN])[0]

    @override(ValueFunctionAPI)
    def compute_values(
        self, batch: Dict[str, Any], embeddings: Optional[Any] = None
    ) -> torch.Tensor:
        obs = batch[Columns.OBS]
        if self.is_recurrent:
            return self.batch_values(batch)
        state = obs["state"] if isinstance(obs, dict) else obs
        return self.values_from_state(state)

    def denormalized_values(self, state: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalize(self.values_from_state(state))

    @override(TorchRLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        # The critic takes no part in acting; the learner calls it explicitly.
        return {Columns.VF_PREDS: self.compute_values(batch)}
