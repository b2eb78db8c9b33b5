"""How much memory a trial needs at least, from its spaces and sizes, before it is built.

A config can ask for far more than the machine has: ``env_config: {N: 100}`` on
Spread gives every agent's observation a ~60,000-wide global state, and one worker
grew to 19.6 GB before Ray's memory monitor killed processes on the whole node
(including an unrelated run); ``model_config: {hidden: [100000, 100000]}`` asks for
10 billion parameters, 37 GiB of float32 weights before Adam's state. The estimate
(bytes throughout) counts only the arrays whose size the config sets:

- data: the observation rows of one train batch, held several times over on the
  learner (episodes, the padded batch, its tensors), plus what the algorithm buffers
  across iterations, and on the env runners the episodes of one sample plus each
  sub-env itself;
- networks: the parameters of every actor module (one shared, or one per agent)
  and of the critic, counted from the ``model_config`` widths as the modules build
  their layers, as float32, once per copy that exists at run time: on each learner
  the weights, their gradients and Adam's two moments (more for a second Adam or a
  target network), and on each env runner (training and evaluation, the local one
  in the driver included) the acting modules' weights;
- activations: the floats autograd keeps for one minibatch on each learner, rows
  x the summed layer widths x :data:`ACTIVATION_COPIES`.

Left out, so on top: Ray, torch and the Python processes themselves, pinned and
temporary buffers, the weights in flight to the env runners, the critic's no-grad
pass over the whole batch, the env runners' forward passes, and modules of a custom
class (counted as this package's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np

#: Copies of one train batch's observation rows the learner holds during an update
#: (the episodes, RLlib's batch, the zero-padded batch and its torch tensors).
LEARNER_BATCH_COPIES = 4
#: Copies of one sample's observation rows on the env runners (the running
#: episodes and the numpy'd chunks handed to the driver).
RUNNER_SAMPLE_COPIES = 2
#: float32 copies of every trained parameter on a learner: the weights, their
#: gradients and Adam's two moment buffers.
LEARNER_PARAM_COPIES = 4
#: Floats per minibatch row and layer width while one update runs: the layer
#: output autograd keeps for backward, and the gradient that flows back through it.
ACTIVATION_COPIES = 2
#: Bytes of one float32 (parameters, gradients, Adam's moments, activations).
FLOAT_BYTES = 4
GIB = 1024 ** 3


def space_bytes(space: gym.Space) -> int:
    """Bytes of one sample of ``space`` as numpy holds it (Dict/Tuple: summed)."""
    if isinstance(space, gym.spaces.Dict):
        return sum(space_bytes(s) for s in space.spaces.values())
    if isinstance(space, gym.spaces.Tuple):
        return sum(space_bytes(s) for s in space.spaces)
    if isinstance(space, gym.spaces.Discrete):
        return 8
    shape = getattr(space, "shape", None) or (1,)
    dtype = np.dtype(getattr(space, "dtype", None) or np.float32)
    return int(math.prod(shape)) * dtype.itemsize


def flat_size(space: gym.Space) -> int:
    """Width of a Box (or any shaped space) flattened, as the modules' input layers read it."""
    return int(math.prod(space.shape or (1,)))


# Parameter counts of the layers in rllib_mappg/torch/layers.py (torch's nn.Linear,
# nn.LayerNorm and a one-layer nn.GRU with both biases); tests check them against
# the built modules.

def linear_params(n_in: int, n_out: int) -> int:
    """Parameters of ``nn.Linear(n_in, n_out)``: weights and bias."""
    return int(n_in) * int(n_out) + int(n_out)


def gru_params(n_in: int, hidden: int) -> int:
    """Parameters of a one-layer ``nn.GRU(n_in, hidden)``: three gates, each with input
    and hidden weights and two biases. 0 for ``hidden`` 0 (no GRU)."""
    h = int(hidden)
    return 3 * (int(n_in) * h + h * h + 2 * h) if h else 0


def dense_stack_params(in_size: int, sizes: Sequence[int], *, layer_norm: bool,
                       input_norm: bool = False) -> int:
    """Parameters of ``layers.dense_stack``: [LayerNorm(in)], then per width a Linear
    [and a LayerNorm]."""
    total = 2 * int(in_size) if input_norm else 0
    for size in sizes:
        total += linear_params(in_size, size) + (2 * int(size) if layer_norm else 0)
        in_size = size
    return total


def action_head_sizes(space: gym.Space) -> Tuple[int, int]:
    """(outputs of a policy head, free parameters beside it) for an action space:
    Discrete n logits, MultiDiscrete the entries' logits, Box a mean per dimension
    plus MAPPG's state-independent log-std (one per dimension)."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.n), 0
    if isinstance(space, gym.spaces.MultiDiscrete):
        return int(np.sum(space.nvec)), 0
    dim = flat_size(space)
    return dim, dim


def mappg_actor_params(obs_dim: int, state_dim: int, action_space: gym.Space,
                       cfg: Mapping[str, Any]) -> Dict[str, int]:
    """Parameters of one ``MAPPGActorTorchRLModule`` by part: "input" (the observation
    and the state input layers), "hidden" (the trunk), "gru" and "heads" (policy head,
    Box log-std, aux value head). ``cfg``: ``actor_model_config(...)``."""
    width, norm = int(cfg["input_size"]), bool(cfg["layer_norm"])
    inputs = sum(dense_stack_params(dim, [width], layer_norm=norm,
                                    input_norm=bool(cfg["feature_norm"]))
                 for dim in (obs_dim, state_dim))
    hidden = list(cfg["hidden"])
    trunk = dense_stack_params(width, hidden, layer_norm=norm)
    trunk_out = int(hidden[-1]) if hidden else width
    g = int(cfg["gru_hidden"])
    gru = gru_params(trunk_out, g) + (2 * g if g and norm else 0)
    head_in = g or trunk_out
    logits, free = action_head_sizes(action_space)
    heads = linear_params(head_in, logits) + free + linear_params(head_in, 1)
    return {"input": inputs, "hidden": trunk, "gru": gru, "heads": heads}


def mappg_actor_row_floats(obs_dim: int, state_dim: int, action_space: gym.Space,
                           cfg: Mapping[str, Any], *, state_branch: bool) -> int:
    """Floats one row puts through a MAPPG actor: its input and every layer's output
    (a GRU's three gates and its output); with ``state_branch`` (the aux phase) the
    state's pass through the same trunk and GRU too."""
    g = 4 * int(cfg["gru_hidden"])
    branch = int(cfg["input_size"]) + sum(int(h) for h in cfg["hidden"]) + g + 1
    floats = obs_dim + branch + action_head_sizes(action_space)[0]
    return floats + (state_dim + branch if state_branch else 0)


def mappg_critic_params(state_dim: int, cfg: Mapping[str, Any]) -> Dict[str, int]:
    """Parameters of ``CentralisedCriticTorchRLModule`` by part: "layers" (the MLP on
    the state and the value head) and "gru". ``cfg``: ``critic_model_config(...)``."""
    hidden = list(cfg["critic_hidden"])
    norm = bool(cfg["layer_norm"])
    layers = dense_stack_params(state_dim, hidden, layer_norm=norm,
                                input_norm=bool(cfg["feature_norm"]))
    out = int(hidden[-1]) if hidden else int(state_dim)
    g = int(cfg["critic_gru_hidden"])
    gru = gru_params(out, g) + (2 * g if g and norm else 0)
    return {"layers": layers + linear_params(g or out, 1), "gru": gru}


def mappg_critic_row_floats(state_dim: int, cfg: Mapping[str, Any]) -> int:
    """Floats one row puts through the MAPPG critic (input, layer outputs, value)."""
    return (state_dim + sum(int(h) for h in cfg["critic_hidden"])
            + 4 * int(cfg["critic_gru_hidden"]) + 1)


def mlp_params(in_size: int, hidden: Sequence[int], out_size: int) -> int:
    """Parameters of MADDPG's networks: a dense stack without norms, then a Linear."""
    width = int(hidden[-1]) if hidden else int(in_size)
    return dense_stack_params(in_size, hidden, layer_norm=False) + linear_params(width, out_size)


@dataclass(frozen=True)
class NetworkPart:
    """One part of the networks a trial builds, for the memory estimate.

    Attributes:
        what: how a refusal names it, e.g. "the actor's hidden layers [64, 64]".
        params: its parameters over all modules that have it.
        learner_copies: float32 copies of each parameter on every learner
            (:data:`LEARNER_PARAM_COPIES`, more with a second Adam or a target network).
        copies_what: what those copies are, for the refusal.
        acts: whether the env runners hold it (acting modules; the critic is learner-only).
        lower: what shrinks it, e.g. "model_config hidden".
    """

    what: str
    params: int
    learner_copies: int
    copies_what: str
    acts: bool
    lower: str


@dataclass(frozen=True)
class Term:
    """One summand of the estimate: what it is, its bytes, and what lowers it."""

    what: str
    bytes: int
    detail: str
    lower: str


def _gib(n: float) -> str:
    return f"{n / GIB:,.1f} GiB"


def estimate_trial_bytes(*, agent_obs_bytes: Iterable[int], batch_env_steps: int,
                         learner_buffer_bytes: int, num_learners: int,
                         num_env_runners: int, num_envs_per_env_runner: int,
                         env_bytes: int, networks: Sequence[NetworkPart] = (),
                         module_runners: int = 1, minibatch_floats: int = 0,
                         minibatch_what: str = "") -> Dict[str, Any]:
    """A trial's memory in bytes, meant as a lower bound: every copy it counts exists
    at run time (the module docstring lists what it leaves out).

    Returns {"learner", "env_runners", "total"} (bytes) and "terms": the
    :class:`Term` summands of the total, largest first. ``networks`` empty and
    ``minibatch_floats`` 0 count the data only.

    Args:
        agent_obs_bytes: bytes of one observation of each agent (an env step holds
            one per agent).
        batch_env_steps: env steps of one train batch per learner.
        learner_buffer_bytes: bytes each learner keeps across iterations (MAPPG's
            aux buffer, MADDPG's replay buffer; 0 for MAPPO).
        num_learners: 0 means one learner in the driver.
        num_env_runners: 0 means one local runner in the driver.
        num_envs_per_env_runner: sub-envs per runner.
        env_bytes: memory of one sub-env (measured when the config built one).
        networks: the parts of every module, their parameter counts and copies.
        module_runners: env runners that hold the acting modules (training and
            evaluation, remote and local), each one float32 copy of them.
        minibatch_floats: floats one minibatch puts through the networks on one
            learner (rows x summed layer widths); the estimate keeps
            :data:`ACTIVATION_COPIES` of each.
        minibatch_what: how a refusal names that minibatch (its rows).
    """
    step = int(sum(agent_obs_bytes))
    learners = max(1, int(num_learners))
    runners = max(1, int(num_env_runners))
    batch = learners * step * LEARNER_BATCH_COPIES * int(batch_env_steps)
    buffered = learners * int(learner_buffer_bytes)
    samples = RUNNER_SAMPLE_COPIES * step * learners * int(batch_env_steps)
    sub_envs = runners * int(num_envs_per_env_runner) * int(env_bytes)
    per_learner = "the learner" if learners == 1 else f"each of {learners} learners"
    data_lower = "Lower the number of agents (env_config N)"
    terms = [
        Term("one train batch's observation rows", batch,
             f"held {LEARNER_BATCH_COPIES}x on {per_learner}",
             f"{data_lower} or train_batch_size_per_learner."),
        Term("what the algorithm buffers across iterations", buffered, "",
             f"{data_lower} or what the algorithm buffers (aux_interval; "
             "replay_buffer_capacity)."),
        Term("the env runners' samples", samples,
             f"held {RUNNER_SAMPLE_COPIES}x", f"{data_lower} or train_batch_size_per_learner."),
        Term("the sub-envs", sub_envs, f"{runners * int(num_envs_per_env_runner):,} of "
             f"{int(env_bytes) / 1024:,.0f} KiB", "Lower num_envs_per_env_runner or num_env_runners."),
    ]
    learner = batch + buffered
    env_runners = samples + sub_envs
    module_runners = max(0, int(module_runners))
    for part in networks:
        weights = int(part.params) * FLOAT_BYTES
        on_learners = learners * int(part.learner_copies) * weights
        on_runners = module_runners * weights if part.acts else 0
        learner += on_learners
        env_runners += on_runners
        where = f"x{part.learner_copies} on {per_learner}: {part.copies_what}"
        if on_runners:
            where += ("; x1 on the env runner" if module_runners == 1
                      else f"; x1 on each of {module_runners} env runners")
        terms.append(Term(part.what, on_learners + on_runners,
                          f"{int(part.params):,} parameters, {_gib(weights)} of float32 "
                          f"weights; {where}", f"Lower {part.lower}."))
    activations = learners * int(minibatch_floats) * ACTIVATION_COPIES * FLOAT_BYTES
    if activations:
        learner += activations
        terms.append(Term(f"one minibatch's activations ({minibatch_what})" if minibatch_what
                          else "one minibatch's activations", activations,
                          f"float32, x{ACTIVATION_COPIES} on {per_learner}: kept for "
                          "backward, and their gradients",
                          "Lower minibatch_size (or train_batch_size_per_learner) or the "
                          "widths in model_config."))
    terms.sort(key=lambda t: t.bytes, reverse=True)
    return {"learner": learner, "env_runners": env_runners, "total": learner + env_runners,
            "terms": terms}


#: Where Linux states the memory it can give new processes without swapping.
MEMINFO = Path("/proc/meminfo")


def available_bytes() -> Optional[int]:
    """Memory this machine can give a new trial now, or None where it cannot be read.

    The kernel's MemAvailable from /proc/meminfo (the number psutil's
    ``virtual_memory().available`` reports on Linux). Elsewhere psutil, where it
    imports: the package does not depend on it (Ray puts a copy of its own on the
    path once imported).
    """
    try:
        for line in MEMINFO.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                kib = line.split()[1]
                return int(kib) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import psutil
    except ImportError:
        return None
    return int(psutil.virtual_memory().available)


def check_trial_fits_memory(estimate: Mapping[str, Any], available: Optional[int], *,
                            what: str, name: str) -> None:
    """Raises ValueError when the estimate's total exceeds ``available`` bytes.

    ``what`` says where the numbers came from (agents, widths, batch); the message
    names the largest of the estimate's "terms" and what lowers it (without terms:
    every knob of the data). ``available`` None (not known on this machine): no check.
    """
    if available is None or estimate["total"] <= available:
        return
    terms: List[Term] = list(estimate.get("terms") or ())
    head = (f"Invalid {name}: this trial needs at least {estimate['total'] / GIB:.1f} GiB "
            f"(learner {estimate['learner'] / GIB:.1f} GiB, env runners "
            f"{estimate['env_runners'] / GIB:.1f} GiB; {what}), more than the "
            f"{available / GIB:.1f} GiB this machine has available")
    if not terms:
        raise ValueError(
            f"{head}. Lower the number of agents (env_config N), "
            "train_batch_size_per_learner, num_envs_per_env_runner, or what the algorithm "
            "buffers (aux_interval; replay_buffer_capacity).")
    top = max(terms, key=lambda t: t.bytes)
    detail = f" ({top.detail})" if top.detail else ""
    raise ValueError(f"{head}; the largest part is {top.what}: about {_gib(top.bytes)}"
                     f"{detail}. {top.lower}")
