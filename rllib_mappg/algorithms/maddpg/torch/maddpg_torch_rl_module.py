"""MADDPG's networks: a decentralised actor on local observations with its target
copy, and a learner-only centralised critic Q_i(s, a_1..a_n) with its target copy."""

from __future__ import annotations

import copy
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import (
    TorchCategorical,
    TorchDiagGaussian,
)
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.annotations import override

from rllib_mappg.torch.layers import dense_stack
from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import to_env_actions

#: MADDPG module options and their defaults (``model_config`` keys).
MADDPG_MODEL_DEFAULTS: Dict[str, Any] = {
    # The MAPPG paper's footnote 1: MADDPG's actor is an MLP with 2 hidden layers
    # of 400 units (EPyMARL's maddpg.yaml says hidden_dim 128; the paper wins).
    "actor_hidden": [400, 400],
    # EPyMARL's MADDPGCritic: two hidden layers of hidden_dim 128.
    "critic_hidden": [128, 128],
    "activation": "relu",
}


def maddpg_model_config(model_config: Optional[Dict[str, Any]]) -> Dict[str, Any]:
    """``model_config`` over :data:`MADDPG_MODEL_DEFAULTS`, checked."""
    cfg = {**MADDPG_MODEL_DEFAULTS, **{k: v for k, v in (model_config or {}).items()
                                      if k in MADDPG_MODEL_DEFAULTS or k in _CRITIC_KEYS}}
    for key in ("actor_hidden", "critic_hidden"):
        sizes = cfg[key]
        if (not isinstance(sizes, (list, tuple)) or not sizes
                or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in sizes)):
            raise ValueError(f"model_config.{key} must be a non-empty list of ints > 0, got {sizes!r}.")
    if cfg["activation"] not in ("relu", "tanh"):
        raise ValueError(f"model_config.activation must be 'relu' or 'tanh', got {cfg['activation']!r}.")
    return cfg


# Filled in by MADDPGConfig for the critic module only.
_CRITIC_KEYS = ("state_dim", "action_dims", "num_agents")


class MADDPGActorTorchRLModule(TorchRLModule, InferenceOnlyAPI):
    """One agent's (or parameter-sharing agents') deterministic MADDPG actor.

    Observation space ``Dict({"obs": Box(o_dim), "state": Box(s_dim)})`` as the
    package's env adapters produce it; only ``obs["obs"]`` is ever read (the global
    state reaches the critic through the replay buffer), so execution stays
    decentralised. An MLP (``model_config.actor_hidden``, default [400, 400], ReLU)
    maps the local observation to:

    - ``Discrete(n)``: logits. Acting samples the categorical (the forward value of
      a hard Gumbel-softmax sample); greedy acting takes the argmax; the learner
      differentiates through a straight-through Gumbel-softmax.
    - ``Box``: ``tanh`` of the output, in [-1, 1] (RLlib's ``normalize_actions``
      scales it to the space), plus a fixed exploration noise: the action
      distribution is a diagonal Gaussian around the tanh mean whose log-std is
      the buffer ``noise_log_std`` (set by the algorithm's noise schedule, synced to
      the env runners with the weights); greedy acting takes the mean.

    The learner's copy also holds a target network (``target_outputs``), which the
    env runners' inference-only copies leave out.
    """

    @override(TorchRLModule)
    def setup(self) -> None:
        cfg = maddpg_model_config(self.model_config)
        obs_space = self.observation_space
        if not (isinstance(obs_space, gym.spaces.Dict) and "obs" in obs_space.spaces):
            raise ValueError(
                "MADDPG's actor needs Dict(obs=..., state=...) observations (the package's "
                f"env adapters); got {obs_space}."
            )
        obs_dim = int(np.prod(obs_space["obs"].shape))
        space = self.action_space
        if isinstance(space, gym.spaces.Discrete):
            out_dim = int(space.n)
            self._discrete = True
        elif isinstance(space, gym.spaces.Box):
            out_dim = int(np.prod(space.shape))
            self._discrete = False
        else:
            raise ValueError(f"MADDPG supports Discrete and Box action spaces, got {space}.")
        trunk, width = dense_stack(obs_dim, list(cfg["actor_hidden"]),
                                   activation=cfg["activation"], layer_norm=False,
                                   orthogonal=False)
        self._pi = nn.Sequential(trunk, nn.Linear(width, out_dim))
        self.register_buffer("noise_log_std", torch.zeros(()))
        if not self.inference_only:
            self._target_pi = copy.deepcopy(self._pi)
            for p in self._target_pi.parameters():
                p.requires_grad_(False)

    @override(InferenceOnlyAPI)
    def get_non_inference_attributes(self) -> List[str]:
        return ["_target_pi"]

    def raw_outputs(self, local_obs: torch.Tensor) -> torch.Tensor:
        """Logits (Discrete) or pre-tanh outputs (Box), [B, out_dim]."""
        return self._pi(local_obs)

    def target_outputs(self, local_obs: torch.Tensor) -> torch.Tensor:
        """The target network's raw outputs, as :meth:`raw_outputs`."""
        return self._target_pi(local_obs)

    def target_pairs(self) -> List[Tuple[nn.Module, nn.Module]]:
        """(online, target) networks for the Polyak update."""
        return [(self._pi, self._target_pi)]

    def _dist_inputs(self, raw: torch.Tensor) -> torch.Tensor:
        if self._discrete:
            return raw
        mean = torch.tanh(raw)
        return torch.cat([mean, self.noise_log_std.expand_as(mean)], dim=-1)

    @override(TorchRLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return {Columns.ACTION_DIST_INPUTS: self._dist_inputs(self._pi(batch[Columns.OBS]["obs"]))}

    @override(TorchRLModule)
    def get_inference_action_dist_cls(self):
        return TorchCategorical if self._discrete else TorchDiagGaussian

    @override(TorchRLModule)
    def get_exploration_action_dist_cls(self):
        return TorchCategorical if self._discrete else TorchDiagGaussian

    @override(TorchRLModule)
    def get_train_action_dist_cls(self):
        return TorchCategorical if self._discrete else TorchDiagGaussian

    def compute_actions(
        self,
        local_obs: Any,
        state: Optional[Dict[str, Any]] = None,
        *,
        explore: bool = False,
        normalize_actions: bool = True,
        clip_actions: bool = False,
    ) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
        """One step for a batch of agents from local observations [B, obs_dim].

        Same contract as ``MAPPGActorTorchRLModule.compute_actions`` (``state`` is
        ignored: the actor is feed-forward, the returned state is empty): greedy
        (argmax / tanh mean) or, with ``explore``, sampled with the exploration
        noise; Box actions scaled to the space with ``normalize_actions``.
        """
        obs = torch.as_tensor(np.asarray(local_obs, dtype=np.float32),
                              device=next(self.parameters()).device)
        if obs.ndim != 2:
            raise ValueError(
                f"compute_actions takes local_obs [B, obs_dim]; got {tuple(obs.shape)}."
            )
        with torch.no_grad():
            dist = self.get_inference_action_dist_cls().from_logits(
                self._dist_inputs(self._pi(obs)))
            if not explore:
                dist = dist.to_deterministic()
            actions = dist.sample().cpu().numpy()
        actions = to_env_actions(actions, self.action_space, normalize_actions=normalize_actions,
                                 clip_actions=clip_actions)
        return actions, {}


class MADDPGCriticTorchRLModule(TorchRLModule):
    """Centralised critic Q_i(s, a_1..a_n) for every agent i, with a target copy.

    One network for all agents (EPyMARL's MADDPGCritic): the input is the global
    state, the joint action (one-hot for Discrete agents, the [-1, 1] action for
    Box agents, concatenated in the algorithm's agent order) and agent i's one-hot
    id, so each agent has its own Q_i. Learner-only. ``model_config`` carries
    ``state_dim``, ``action_dims`` (per agent, in agent order), ``num_agents`` and
    ``critic_hidden`` (default [128, 128]).
    """

    @override(TorchRLModule)
    def setup(self) -> None:
        cfg = maddpg_model_config(self.model_config)
        for key in _CRITIC_KEYS:
            if key not in cfg:
                raise ValueError(f"MADDPG's critic needs model_config[{key!r}] (set by MADDPGConfig).")
        self._num_agents = int(cfg["num_agents"])
        in_dim = int(cfg["state_dim"]) + int(sum(cfg["action_dims"])) + self._num_agents
        trunk, width = dense_stack(in_dim, list(cfg["critic_hidden"]),
                                   activation=cfg["activation"], layer_norm=False,
                                   orthogonal=False)
        self._q = nn.Sequential(trunk, nn.Linear(width, 1))
        self._target_q = copy.deepcopy(self._q)
        for p in self._target_q.parameters():
            p.requires_grad_(False)

    def _inputs(self, state: torch.Tensor, joint_actions: torch.Tensor) -> torch.Tensor:
        """[B, n, in_dim]: (s, a, one-hot i) for every agent i."""
        B, n = state.shape[0], self._num_agents
        ids = torch.eye(n, dtype=state.dtype, device=state.device).expand(B, n, n)
        s = state.unsqueeze(1).expand(B, n, state.shape[-1])
        if joint_actions.ndim == 2:
            joint_actions = joint_actions.unsqueeze(1).expand(B, n, joint_actions.shape[-1])
        return torch.cat([s, joint_actions, ids], dim=-1)

    def q_values(self, state: torch.Tensor, joint_actions: torch.Tensor) -> torch.Tensor:
        """Q_i for every agent: [B, n].

        ``joint_actions`` is [B, A] (one joint action for all agents) or [B, n, A]
        (agent i's own copy in row i, as the actor update builds it).
        """
        return self._q(self._inputs(state, joint_actions)).squeeze(-1)

    def target_q_values(self, state: torch.Tensor, joint_actions: torch.Tensor) -> torch.Tensor:
        """The target critic's Q_i, as :meth:`q_values`."""
        return self._target_q(self._inputs(state, joint_actions)).squeeze(-1)

    def target_pairs(self) -> List[Tuple[nn.Module, nn.Module]]:
        """(online, target) networks for the Polyak update."""
        return [(self._q, self._target_q)]

    @override(TorchRLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        raise NotImplementedError(
            "MADDPG's critic is trained by MADDPGTorchLearner.maddpg_update, not by "
            "RLlib's forward_train; call q_values(state, joint_actions)."
        )
