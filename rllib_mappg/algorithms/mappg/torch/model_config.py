"""Defaults and validation of the MAPPG networks' ``model_config`` keys."""

from __future__ import annotations

import math
from typing import Any, Dict, Mapping

#: Actor (policy network) defaults. Paper footnote 1: MLP 2x64, ReLU, plus a GRU;
#: MAPPO's recurrent MPE setting uses data_chunk_length 10 and hidden size 64.
ACTOR_DEFAULTS: Dict[str, Any] = {
    "input_size": 64,
    "hidden": [64, 64],
    "gru_hidden": 64,
    "max_seq_len": 10,
    "feature_norm": True,
    "activation": "relu",
    "layer_norm": False,
    "orthogonal_init": False,
    "log_std_init": -0.5,
    "std_sigmoid_max": None,
}

#: Centralised critic defaults: MLP on the global state, same widths as the actor.
CRITIC_DEFAULTS: Dict[str, Any] = {
    "critic_hidden": [64, 64],
    "feature_norm": True,
    "activation": "relu",
    "layer_norm": False,
    "orthogonal_init": False,
    "critic_gru_hidden": 0,
    "value_norm_beta": 0.99999,
}

# RLlib adds its own keys (e.g. from DefaultModelConfig) to every module's
# model_config; only our own keys are validated and read.
_RLLIB_KEYS_TO_IGNORE = {
    "fcnet_hiddens", "fcnet_activation", "fcnet_kernel_initializer",
    "fcnet_kernel_initializer_kwargs", "fcnet_bias_initializer",
    "fcnet_bias_initializer_kwargs", "conv_filters", "conv_activation",
    "conv_kernel_initializer", "conv_kernel_initializer_kwargs",
    "conv_bias_initializer", "conv_bias_initializer_kwargs",
    "head_fcnet_hiddens", "head_fcnet_activation",
    "head_fcnet_kernel_initializer", "head_fcnet_kernel_initializer_kwargs",
    "head_fcnet_bias_initializer", "head_fcnet_bias_initializer_kwargs",
    "free_log_std", "log_std_clip_param", "vf_share_layers", "use_lstm",
    "lstm_cell_size", "lstm_use_prev_action", "lstm_use_prev_reward",
    "lstm_kernel_initializer", "lstm_kernel_initializer_kwargs",
    "lstm_bias_initializer", "lstm_bias_initializer_kwargs",
}

VALID_KEYS = set(ACTOR_DEFAULTS) | set(CRITIC_DEFAULTS)


def check_model_config(model_config: Mapping[str, Any]) -> None:
    """Raises ValueError for keys neither MAPPG nor RLlib know, and for bad values."""
    unknown = set(model_config) - VALID_KEYS - _RLLIB_KEYS_TO_IGNORE
    if unknown:
        raise ValueError(
            f"Unknown MAPPG model_config key(s) {sorted(unknown)}; valid keys are "
            f"{sorted(VALID_KEYS)}."
        )
    cfg = {**ACTOR_DEFAULTS, **CRITIC_DEFAULTS, **model_config}
    if int(cfg["max_seq_len"]) < 1:
        raise ValueError(f"model_config['max_seq_len'] must be >= 1, got {cfg['max_seq_len']}.")
    if cfg["activation"] not in ("relu", "tanh"):
        raise ValueError(
            f"model_config['activation'] must be 'relu' or 'tanh', got {cfg['activation']!r}.")
    for key in ("feature_norm", "layer_norm", "orthogonal_init"):
        if not isinstance(cfg[key], bool):
            raise ValueError(f"model_config[{key!r}] must be a bool, got {cfg[key]!r}.")
    for key, role in (("gru_hidden", "actor"), ("critic_gru_hidden", "critic")):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], int) or cfg[key] < 0:
            raise ValueError(f"model_config[{key!r}] must be an int >= 0 (0: MLP {role}, "
                             f"> 0: GRU width), got {cfg[key]!r}.")
    smax = cfg["std_sigmoid_max"]
    if smax is not None:
        if isinstance(smax, bool) or not isinstance(smax, (int, float)) or not smax > 0:
            raise ValueError("model_config['std_sigmoid_max'] must be None (std = exp(param)) "
                             f"or a number > 0 (std = that * sigmoid(param)), got {smax!r}.")
        if not math.exp(float(cfg["log_std_init"])) < float(smax):
            raise ValueError(
                f"model_config['log_std_init'] {cfg['log_std_init']!r} gives an initial std of "
                f"{math.exp(float(cfg['log_std_init'])):.3g}, not below std_sigmoid_max {smax!r}: "
                "lower log_std_init or raise std_sigmoid_max.")
    for key in ("hidden", "critic_hidden"):
        if not all(int(s) > 0 for s in cfg[key]):
            raise ValueError(f"model_config[{key!r}] must be a list of positive widths.")


def actor_model_config(model_config: Mapping[str, Any]) -> Dict[str, Any]:
    cfg = dict(ACTOR_DEFAULTS)
    cfg.update({k: model_config[k] for k in ACTOR_DEFAULTS if k in model_config})
    return cfg


def critic_model_config(model_config: Mapping[str, Any]) -> Dict[str, Any]:
    cfg = dict(CRITIC_DEFAULTS)
    cfg.update({k: model_config[k] for k in CRITIC_DEFAULTS if k in model_config})
    return cfg
