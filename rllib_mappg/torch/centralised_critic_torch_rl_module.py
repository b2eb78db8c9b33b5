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

from rllib_mappg.torch.layers import dense_stack, init_linear
from rllib_mappg.torch.model_config import critic_model_config

#: ModuleID of the critic inside the learner's MultiRLModule.
CRITIC_MODULE_ID = "shared_critic"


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
        w = self.beta
        self.running_mean.mul_(w).add_(x.mean() * (1.0 - w))
        self.running_mean_sq.mul_(w).add_((x**2).mean() * (1.0 - w))
        self.debiasing_term.mul_(w).add_(1.0 - w)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return (x - mean) / torch.sqrt(var)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return x * torch.sqrt(var) + mean


class CentralisedCriticTorchRLModule(TorchRLModule, ValueFunctionAPI):
    """V_phi(s): an MLP on the global state, trained only on the learner.

    Built with ``learner_only=True``, so env runners never hold it: acting never
    sees the state. ``compute_values`` returns *normalised* values (see
    :class:`ValueNorm`); :meth:`denormalized_values` gives returns-scale values.

    Observation space: the global-state ``Box``, or the agents' ``Dict`` space
    (its ``"state"`` entry is used). ``model_config`` keys:
        critic_hidden (``[64, 64]``): MLP widths.
        feature_norm (True): LayerNorm on the raw state.
        activation ("relu"), layer_norm (False), orthogonal_init (False): as for
            the actor (``MAPPGActorTorchRLModule``); the value head gets gain 1.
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
        self._v_head = init_linear(nn.Linear(out_size, 1), 1.0, cfg["orthogonal_init"])
        self.value_norm = ValueNorm(beta=cfg["value_norm_beta"])

    def values_from_state(self, state: torch.Tensor) -> torch.Tensor:
        """Normalised V(s) for a state tensor of shape [..., s_dim] -> [...]."""
        return self._v_head(self._net(state)).squeeze(-1)

    @override(ValueFunctionAPI)
    def compute_values(
        self, batch: Dict[str, Any], embeddings: Optional[Any] = None
    ) -> torch.Tensor:
        obs = batch[Columns.OBS]
        state = obs["state"] if isinstance(obs, dict) else obs
        return self.values_from_state(state)

    def denormalized_values(self, state: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalize(self.values_from_state(state))

    @override(TorchRLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        # The critic takes no part in acting; the learner calls it explicitly.
        return {Columns.VF_PREDS: self.compute_values(batch)}
