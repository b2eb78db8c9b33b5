"""Decentralised MAPPG actor: observation and global-state input layers, a shared
MLP + GRU trunk, a policy head and an auxiliary value head (paper IV.A, Fig. 1)."""

from __future__ import annotations

from typing import Any, Dict, Tuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import (
    TorchCategorical,
    TorchDiagGaussian,
    TorchMultiCategorical,
)
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.annotations import override

from rllib_mappg.torch.layers import dense_stack, init_linear, optional_gru
from rllib_mappg.names import AUX_VALUES
from rllib_mappg.algorithms.mappg.torch.model_config import actor_model_config



def to_env_actions(actions: np.ndarray, space: gym.Space, *, normalize_actions: bool,
                   clip_actions: bool) -> np.ndarray:
    """A batch of module actions as RLlib's ``NormalizeAndClipActions`` sends them to
    the env: Box actions unsquashed from [-1, 1] to the bounds (``normalize_actions``)
    or clipped to them (``clip_actions``); other spaces unchanged."""
    from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

    if isinstance(space, gym.spaces.Box):
        if normalize_actions:
            return unsquash_action(actions, space)
        if clip_actions:
            return clip_action(actions, space)
    return actions


class MAPPGActorTorchRLModule(TorchRLModule):
    """One agent's (or one group of parameter-sharing agents') policy network.

    Observation space: ``Dict({"obs": Box(o_dim), "state": Box(s_dim)})`` as produced
    by the package's env adapters. Action space: ``Discrete`` (Categorical policy),
    ``MultiDiscrete`` (one independent Categorical per entry) or ``Box`` (diagonal
    Gaussian with a state-independent, learned log-std).

    Acting (``forward_inference``/``forward_exploration``) and the policy phase read
    ``obs["obs"]`` only, so execution stays decentralised. The state branch is used
    only by :meth:`compute_aux_outputs` in the auxiliary phase, where the state
    features run through the same trunk and GRU, starting from the agent's own GRU
    hidden state of the previous step (paper IV.A).

    ``model_config`` keys (defaults in ``rllib_mappg.algorithms.mappg.torch.model_config``):
        input_size (64): width of the observation and the state input layers.
        hidden (``[64, 64]``): shared trunk MLP widths, ReLU (paper footnote 1).
        gru_hidden (64): GRU hidden size; 0: no GRU, the heads read the trunk
            (an MLP actor, as PKU-MARL/HARL's tuned MaMuJoCo MAPPO). The module
            then carries a 1-wide zero placeholder state, so its batches keep the
            recurrent layout that the learner, connectors and aux buffer are built
            on (``max_seq_len`` chunks); per row it computes what a flat batch would.
        max_seq_len (10): BPTT chunk length in steps (MAPPO's data_chunk_length).
        feature_norm (True): LayerNorm on each raw input (MAPPO's
            use_feature_normalization): keeps unnormalised MuJoCo observations
            (velocities of order 10) from saturating the first layer.
        activation ("relu"): "relu" (paper footnote 1) or "tanh" (what the
            official MPE scripts run: their ``--use_ReLU`` is a store_false flag).
        layer_norm (False): LayerNorm after every hidden layer and on the GRU
            output, as the official MAPPO networks.
        orthogonal_init (False): orthogonal init of every layer and the GRU (gain
            per activation, value heads 1), as the official code; False keeps
            PyTorch's defaults. The policy head is orthogonal with gain 0.01 always.
        log_std_init (-0.5): initial log standard deviation for Box actions.
        std_sigmoid_max (None): None: the std is exp(parameter), RLlib's diagonal
            Gaussian; a number s: the std is s * sigmoid(parameter), bounded by s,
            as PKU-MARL/HARL's DiagGaussian (its std_y_coef 0.5, std_x_coef 1). The
            parameter starts where the std is exp(log_std_init), which must be
            below s. Under Adam the sigmoid form moves the std by (1 - std / s)
            times the exp form's relative step: slower as the std nears s.
    """

    @override(TorchRLModule)
    def setup(self) -> None:
        cfg = actor_model_config(self.model_config)
        if not isinstance(self.observation_space, gym.spaces.Dict) or not {
            "obs",
            "state",
        } <= set(self.observation_space.spaces):
            raise ValueError(
                "MAPPG's actor needs observations of the form "
                "Dict({'obs': <local observation>, 'state': <global state>}); got "
                f"{self.observation_space}. Use the package's 'mpe' or 'mamujoco' envs, "
                "or wrap your env in rllib_mappg.envs.GlobalStateMultiAgentEnv."
            )
        obs_dim = int(np.prod(self.observation_space["obs"].shape))
        state_dim = int(np.prod(self.observation_space["state"].shape))
        layer_opts = dict(activation=cfg["activation"], layer_norm=cfg["layer_norm"],
                          orthogonal=cfg["orthogonal_init"])
        # The observation and the state branch get input layers of their own.
        self._obs_in, _ = dense_stack(obs_dim, [cfg["input_size"]],
                                      input_norm=cfg["feature_norm"], **layer_opts)
        self._state_in, _ = dense_stack(state_dim, [cfg["input_size"]],
                                        input_norm=cfg["feature_norm"], **layer_opts)
        self._trunk, trunk_out = dense_stack(cfg["input_size"], cfg["hidden"], **layer_opts)
        self._gru_hidden = int(cfg["gru_hidden"])
        # Without a GRU the heads read the trunk, whose last layer has its own LayerNorm.
        self._gru, self._gru_out_norm, head_in = optional_gru(
            trunk_out, self._gru_hidden, orthogonal=cfg["orthogonal_init"],
            layer_norm=cfg["layer_norm"])

        if isinstance(self.action_space, gym.spaces.Discrete):
            self._pi_head = nn.Linear(head_in, int(self.action_space.n))
            self._log_std = None
            self.action_dist_cls = TorchCategorical
        elif isinstance(self.action_space, gym.spaces.MultiDiscrete):
            # One categorical per entry, log-probs, entropies and KLs summed (the
            # official MAPPO's MultiDiscrete actor): the logits are the entries' concatenated.
            lens = [int(n) for n in self.action_space.nvec]
            self._pi_head = nn.Linear(head_in, sum(lens))
            self._log_std = None
            self.action_dist_cls = TorchMultiCategorical.get_partial_dist_cls(input_lens=lens)
        elif isinstance(self.action_space, gym.spaces.Box):
            act_dim = int(np.prod(self.action_space.shape))
            self._pi_head = nn.Linear(head_in, act_dim)
            std_max = cfg["std_sigmoid_max"]
            # log(s), added to logsigmoid(param) on every forward pass; None: exp form.
            self._log_std_max = None if std_max is None else float(np.log(std_max))
            if std_max is None:
                init = float(cfg["log_std_init"])
            else:
                # The sigmoid's argument whose std is exp(log_std_init).
                frac = float(np.exp(cfg["log_std_init"])) / float(std_max)
                init = float(np.log(frac / (1.0 - frac)))
            self._log_std = nn.Parameter(torch.full((act_dim,), init))
            self.action_dist_cls = TorchDiagGaussian
        else:
            raise ValueError(
                f"MAPPG supports Discrete, MultiDiscrete and Box action spaces, got {self.action_space}."
            )
        # Small output gain keeps the initial policy close to uniform / zero-mean, as
        # MAPPO's orthogonal init with gain 0.01 does.
        nn.init.orthogonal_(self._pi_head.weight, gain=0.01)
        nn.init.zeros_(self._pi_head.bias)
        self._aux_value_head = init_linear(nn.Linear(head_in, 1), 1.0,
                                           cfg["orthogonal_init"])

    @override(TorchRLModule)
    def get_initial_state(self) -> Dict[str, np.ndarray]:
        # An MLP actor's placeholder: one zero, passed through unchanged.
        return {"h": np.zeros((self._gru_hidden or 1,), dtype=np.float32)}

    def _dist_inputs(self, features: torch.Tensor) -> torch.Tensor:
        out = self._pi_head(self._gru_out_norm(features))
        if self._log_std is None:
            return out
        log_std = self._log_std if self._log_std_max is None else (
            self._log_std_max + nn.functional.logsigmoid(self._log_std))
        return torch.cat([out, log_std.expand_as(out)], dim=-1)

    def _obs_sequence(
        self, batch: Dict[str, Any]
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        """GRU outputs [B, T, H] of the observation branch and the final hidden state."""
        obs = batch[Columns.OBS]["obs"]
        x = self._trunk(self._obs_in(obs))
        if self._gru is None:
            return x, batch[Columns.STATE_IN]["h"]
        out, h_last = self._gru(x, batch[Columns.STATE_IN]["h"].unsqueeze(0))
        return out, h_last.squeeze(0)

    # TorchRLModule's forward_inference/forward_exploration call self.eval() on every
    # call, a walk over all submodules even when nothing changes: ~0.11 of the ~0.84 ms
    # that one forward pass of a runner's batch takes (Spread-3, 96 rows). A module
    # already in eval mode (the lean runner puts its modules there once) skips it.
    @override(TorchRLModule)
    def forward_inference(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        if self.training:
            return super().forward_inference(batch, **kwargs)
        return self._forward_inference(batch, **kwargs)

    @override(TorchRLModule)
    def forward_exploration(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        if self.training:
            return super().forward_exploration(batch, **kwargs)
        return self._forward_exploration(batch, **kwargs)

    @override(TorchRLModule)
    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        out, h_last = self._obs_sequence(batch)
        return {
            Columns.ACTION_DIST_INPUTS: self._dist_inputs(out),
            Columns.STATE_OUT: {"h": h_last},
        }

    def compute_actions(
        self,
        local_obs: Any,
        state: Dict[str, Any],
        *,
        explore: bool = False,
        normalize_actions: bool = True,
        clip_actions: bool = False,
    ) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
        """One step for a batch of agents, from local observations only.

        The one acting path outside the env runners (``rllib evaluate`` and a
        deployed policy both call it), doing what RLlib's env-to-module and
        module-to-env pipelines do for this module: a time axis of length 1,
        ``forward_inference`` (greedy: the distribution's deterministic action,
        argmax or the Gaussian mean) or ``forward_exploration`` (a sample), and the
        action as ``NormalizeAndClipActions`` sends it to the env.

        Args:
            local_obs: [B, obs_dim] local observations (``obs["obs"]`` of the env
                adapters; the global state is never needed to act).
            state: ``{"h": [B, gru_hidden]}``, from :meth:`get_initial_state`
                (stacked) at an episode start, then the returned state.
            explore: False: greedy; True: sampled with torch's global RNG.
            normalize_actions (True, RLlib's default): Box actions unsquashed from
                [-1, 1] to the space's bounds; clip_actions (False): clipped to them
                instead. Discrete actions pass unchanged.

        Returns:
            (actions [B, ...] as numpy, next state ``{"h": [B, gru_hidden]}``).
        """
        device = next(self.parameters()).device
        obs = torch.as_tensor(np.asarray(local_obs, dtype=np.float32), device=device)
        h = torch.as_tensor(np.asarray(state["h"], dtype=np.float32), device=device)
        if obs.ndim != 2 or h.ndim != 2 or obs.shape[0] != h.shape[0]:
            raise ValueError(
                f"compute_actions takes local_obs [B, obs_dim] and state['h'] [B, "
                f"gru_hidden] for the same B; got {tuple(obs.shape)} and {tuple(h.shape)}."
            )
        batch = {Columns.OBS: {"obs": obs[:, None]}, Columns.STATE_IN: {"h": h}}
        with torch.no_grad():
            if explore:
                out = self.forward_exploration(batch)
                dist_cls = self.get_exploration_action_dist_cls()
            else:
                out = self.forward_inference(batch)
                dist_cls = self.get_inference_action_dist_cls()
            dist = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS][:, 0])
            if not explore:
                dist = dist.to_deterministic()
            actions = dist.sample().cpu().numpy()
        actions = to_env_actions(actions, self.action_space, normalize_actions=normalize_actions,
                                 clip_actions=clip_actions)
        return actions, {"h": out[Columns.STATE_OUT]["h"].cpu().numpy()}

    def compute_aux_outputs(self, batch: Dict[str, Any]) -> Dict[str, torch.Tensor]:
        """Policy inputs from the observation branch and V_aux from the state branch.

        For each step t the state features go through the trunk and one GRU step
        from h_{t-1}, the hidden state the agent itself had from its own
        observations (``STATE_IN`` at the chunk start, then the observation
        branch's outputs), so the value target shapes the same recurrent features
        the policy acts on.

        Returns ``ACTION_DIST_INPUTS`` [B, T, d] and ``AUX_VALUES`` [B, T].
        """
        obs_out, _ = self._obs_sequence(batch)
        x_state = self._trunk(self._state_in(batch[Columns.OBS]["state"]))
        if self._gru is None:
            # An MLP actor: V_aux reads the trunk's features of the state alone.
            return {
                Columns.ACTION_DIST_INPUTS: self._dist_inputs(obs_out),
                AUX_VALUES: self._aux_value_head(x_state).squeeze(-1),
            }
        h_prev = torch.cat(
            [batch[Columns.STATE_IN]["h"].unsqueeze(1), obs_out[:, :-1]], dim=1
        )
        B, T, H = h_prev.shape
        # One GRU step for all B*T positions at once: far cheaper than a loop over t.
        aux_out, _ = self._gru(
            x_state.reshape(B * T, 1, -1), h_prev.reshape(1, B * T, H).contiguous()
        )
        aux_values = self._aux_value_head(
            self._gru_out_norm(aux_out.reshape(B, T, H))).squeeze(-1)
        return {
            Columns.ACTION_DIST_INPUTS: self._dist_inputs(obs_out),
            AUX_VALUES: aux_values,
        }
