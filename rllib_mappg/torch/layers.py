"""Layer builders shared by the actor and the critic, with MAPPO's optional details.

The official MAPPO code (marlbenchmark/on-policy, ``onpolicy/algorithms/utils``)
puts a LayerNorm after every hidden layer and on the GRU output, initialises every
layer orthogonally (gain per activation; the policy head 0.01) and uses Tanh on its
MPE scripts. ``model_config`` exposes each of these as its own switch
(``activation``, ``layer_norm``, ``orthogonal_init``) so their effect can be measured
one at a time.
"""

from __future__ import annotations

from typing import Optional, Tuple

from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


def init_linear(layer: nn.Linear, gain: float, orthogonal: bool) -> nn.Linear:
    """Orthogonal weights with ``gain`` and zero bias if ``orthogonal``; else PyTorch's default."""
    if orthogonal:
        nn.init.orthogonal_(layer.weight, gain=gain)
        nn.init.zeros_(layer.bias)
    return layer


def init_gru(gru: nn.GRU, orthogonal: bool) -> nn.GRU:
    """Orthogonal GRU weights and zero biases (MAPPO's RNNLayer) if ``orthogonal``."""
    if orthogonal:
        for name, param in gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(param)
            else:
                nn.init.zeros_(param)
    return gru


def dense_stack(in_size: int, sizes: list[int], *, activation: str, layer_norm: bool,
                orthogonal: bool, input_norm: bool = False) -> Tuple[nn.Sequential, int]:
    """[LayerNorm(in)] then per width: Linear, activation, [LayerNorm].

    Returns the stack and its output width.
    """
    act_cls = ACTIVATIONS[activation]
    gain = nn.init.calculate_gain(activation)
    layers: list[nn.Module] = [nn.LayerNorm(in_size)] if input_norm else []
    for size in sizes:
        layers += [init_linear(nn.Linear(in_size, size), gain, orthogonal), act_cls()]
        if layer_norm:
            layers.append(nn.LayerNorm(size))
        in_size = size
    return nn.Sequential(*layers), in_size


def optional_gru(in_size: int, hidden: int, *, orthogonal: bool,
                 layer_norm: bool) -> Tuple[Optional[nn.GRU], nn.Module, int]:
    """(GRU, the norm on its output, the width the heads read): a ``hidden``-wide GRU
    with LayerNorm on its output if ``layer_norm`` (it normalises what the heads read,
    not the hidden state carried forward); ``hidden`` 0: no GRU, Identity, ``in_size``."""
    if not hidden:
        return None, nn.Identity(), in_size
    gru = init_gru(nn.GRU(in_size, hidden, batch_first=True), orthogonal)
    return gru, nn.LayerNorm(hidden) if layer_norm else nn.Identity(), hidden
