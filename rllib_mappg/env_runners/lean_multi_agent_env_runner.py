"""A lean multi-agent env runner: RLlib's ``MultiAgentEnvRunner`` without per-step
episode and connector bookkeeping.

Why: in ray 2.61 the stock ``MultiAgentEnvRunner._sample`` spends more time per env
step on Python bookkeeping than MPE or MaMuJoCo spend on physics: two connector
pipelines per step (about 0.7 ms), ``MultiAgentEpisode.add_env_step`` for every
sub-env, about ten ``MetricsLogger.log_value`` calls per agent, a ``deepcopy`` of
all observations in the vector env, and ``to_numpy()`` on every finished episode at
every step (quadratic in the finished episodes of a ``sample()`` call).

What this runner does instead, per step:

- steps the sub-envs of the (synchronous) vector env directly, in lockstep (with one
  ``step_envs`` call where the vector env has one, e.g. the numpy MPE), with
  the vector env's own "next step" auto-reset timing (an env that finished is
  reset in the following step and sits out that step's forward pass, exactly as
  in the stock runner);
- runs one batched forward pass per RLModule for all agents of all envs that act
  (one pass in all for a shared policy), with the same inputs the stock
  env-to-module pipeline builds (observations with a time axis for stateful
  modules, ``STATE_IN`` from the previous ``STATE_OUT`` or the initial state),
  samples with the module's action distribution exactly as ``GetActions`` does and
  unsquashes/clips as ``NormalizeAndClipActions`` does;
- appends one reference per env to per-env lists.

Episodes are built once per chunk (when an episode ends, or at the end of a
``sample()`` call for ongoing episodes) directly as numpy'ed ``MultiAgentEpisode``
objects, in the format the stock runner returns after ``to_numpy()``: the same
observation, action, reward, info and extra-model-output buffers (``action_logp``,
``action_dist_inputs``, ``state_out``, ``weights_seq_no``), ``env_t_to_agent_t``
maps, lookback buffers of ``episode_lookback_horizon`` steps for chunks that
continue an episode cut in an earlier call (same episode id, ``env_t_started``,
``t_started``), so RLlib's learner connector pipeline consumes them unchanged.
Metrics (``num_env_steps_sampled(_lifetime)``, ``num_agent_steps_sampled(_lifetime)``,
``num_module_steps_sampled(_lifetime)``, ``num_episodes(_lifetime)`` and the
per-episode returns/lengths computed by the inherited ``get_metrics()``) are the
stock runner's keys, logged once per ``sample()`` call instead of once per step.

Everything else is inherited: construction, ``get_state``/``set_state`` (weight
sync), ``get_spaces``, checkpointing, ``make_module``, fault tolerance of the
runner actor. Sub-envs are seeded at each initial reset as
``SeededMultiAgentEnvRunner`` seeds them (one independent stream per sub-env and
runner, see ``rllib_mappg.env_runners.seeding``); for the same seeds, module
weights and torch RNG state it produces the same episodes as that runner
(tests/env_runners).

Where the lean loop does not apply, ``sample()`` falls back to the stock loop
(decided once, logged once): custom env-to-module / module-to-env connectors or
disabled default connectors, callbacks that implement ``on_episode_step`` (they
need a per-step episode), a non-torch framework, no RLModule, or a vector env
without sub-envs. Envs must be simultaneous-move: every agent acts at every step
until ``__all__`` ends the episode (true for this package's "mpe" and "mamujoco"
envs); otherwise sampling raises an error that points at ``use_lean_env_runner``.
Returned episodes are always numpy'ed (``episodes_to_numpy`` is not consulted).
"""

from __future__ import annotations

import copy
import logging
import math
import time
import uuid
from collections import defaultdict
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
import tree

from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.callbacks.utils import make_callback
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import (
    TorchCategorical,
    TorchDiagGaussian,
)
from ray.rllib.env.env_runner import NUM_ENV_STEP_FAILURES_LIFETIME
from ray.rllib.env.env_errors import StepFailedRecreateEnvError
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.env.utils.infinite_lookback_buffer import InfiniteLookbackBuffer
from ray.rllib.utils.annotations import override
from ray.rllib.utils.framework import try_import_torch
from ray.rllib.utils.metrics import (
    ENV_RESET_TIMER,
    ENV_STEP_TIMER,
    NUM_AGENT_STEPS_SAMPLED,
    NUM_AGENT_STEPS_SAMPLED_LIFETIME,
    NUM_ENV_STEPS_SAMPLED,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_EPISODES,
    NUM_EPISODES_LIFETIME,
    NUM_MODULE_STEPS_SAMPLED,
    NUM_MODULE_STEPS_SAMPLED_LIFETIME,
    RLMODULE_INFERENCE_TIMER,
    WEIGHTS_SEQ_NO,
)
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.spaces.space_utils import (
    batch as batch_structs,
    clip_action,
    get_base_struct_from_space,
    unsquash_action,
)

from rllib_mappg.connectors.agent_order import agent_order
from rllib_mappg.env_runners.seeded_multi_agent_env_runner import SeededMultiAgentEnvRunner

torch, _ = try_import_torch()
logger = logging.getLogger(__name__)

__all__ = ["LeanMultiAgentEnvRunner"]

# The reward buffer space RLlib's SingleAgentEpisode gives every episode.
_REWARDS_SPACE = SingleAgentEpisode().rewards.space

# Per-episode callbacks the stock runner makes; `on_episode_step` is the one that
# needs a per-step episode (see the fallback in `_lean_unsupported_reason`).
_EPISODE_CALLBACKS = ("on_episode_created", "on_episode_start", "on_episode_step", "on_episode_end")


class _StepRecord:
    """One module's batched forward pass of one step: inputs and outputs, numpy."""

    __slots__ = ("obs", "out", "actions")

    def __init__(self, obs: List[np.ndarray], out: Dict[str, List[np.ndarray]], actions: List[np.ndarray]):
        self.obs = obs  # flat leaves of the observation struct, each [B, ...]
        self.out = out  # extra-model-output column -> flat leaves, each [B, ...]
        self.actions = actions  # flat leaves of the action struct, each [B, ...]


class _Slot:
    """Sampling state of one sub-env: the episode chunk being collected."""

    __slots__ = (
        "episode",  # MultiAgentEpisode shell: id, custom_data, module mapping
        "needs_reset",  # the env finished (or never started): reset next step
        "obs",  # latest observations (agent -> obs), waiting for actions
        "agents",  # agent order of the episode (the stock runner's row order)
        "group_index",  # module_id -> index in groups
        "groups",  # ((module_id, (agent, ...)), ...) in module order of appearance
        "steps",  # per step: (records list, ((module_index, first_row), ...))
        "rewards",  # per step: the env's reward dict
        "infos",  # the env's info dicts: the chunk's first obs, then per step
        "env_t_started",
        "lookback",  # None or dict with the last L steps of the previous chunk
        "start_time",
        "last_step_time",
        "last_step",  # (records, positions) of the last step, across chunks (or None)
        "is_terminated",
        "is_truncated",
        "agent_flags",  # agent -> (terminated, truncated) of the last step
    )

    def __init__(self) -> None:
        self.episode: Optional[MultiAgentEpisode] = None
        self.needs_reset = True
        self.obs: Optional[Dict[Any, Any]] = None
        self.agents: Tuple = ()
        self.groups: Tuple = ()
        self.group_index: Dict[Any, int] = {}
        self.steps: List = []
        self.rewards: List = []
        self.infos: List = []
        self.env_t_started = 0
        self.lookback: Optional[Dict[Any, Any]] = None
        self.start_time: Optional[float] = None
        self.last_step_time: Optional[float] = None
        self.last_step: Optional[Tuple] = None
        self.is_terminated = False
        self.is_truncated = False
        self.agent_flags: Dict[Any, Tuple[bool, bool]] = {}


def _stock_agent_order(agent_ids) -> Tuple:
    """The order in which the stock env-to-module pipeline batches an env's agents.

    RLlib's own pipeline takes a set's order, which follows the per-process string
    hash; ``SeededMultiAgentEnvRunner`` (this runner's base) reorders it into
    ``agent_order``, so the same seed gives the same rows in every process.
    """
    return agent_order(agent_ids)


def _squeeze_time(x: np.ndarray) -> np.ndarray:
    return x[:, 0] if x.ndim >= 2 else x


def _dict_keys(struct) -> Optional[List]:
    """Sorted keys (dm-tree's leaf order) of a flat dict of arrays, else None."""
    if isinstance(struct, dict) and all(isinstance(v, np.ndarray) for v in struct.values()):
        return sorted(struct)
    return None


def _unflatten(template, keys, leaves):
    if keys is not None:
        return dict(zip(keys, leaves))
    if isinstance(template, (dict, list, tuple)):
        return tree.unflatten_as(template, leaves)
    return leaves[0]


def _column(x: np.ndarray, j: int) -> np.ndarray:
    """Agent j's data [T, ...] of a stacked [T, n, ...] array, contiguous."""
    return x[:, j] if x.shape[1] == 1 else np.ascontiguousarray(x[:, j])


def _stack_structs(rows: List[Any]):
    """Stacks per-row (possibly dict) observations: (struct, flat leaves)."""
    first = rows[0]
    if isinstance(first, np.ndarray):
        leaf = _stack(rows)
        return leaf, [leaf]
    if isinstance(first, dict) and all(isinstance(v, np.ndarray) for v in first.values()):
        keys = sorted(first)  # tree.flatten's order of dict leaves
        leaves = [_stack([o[k] for o in rows]) for k in keys]
        return dict(zip(keys, leaves)), leaves
    struct = batch_structs(rows)
    return struct, tree.flatten(struct)


def _to_tensor(struct, time_dim: bool, device):
    """As NumpyToTensor (float64 -> float32), with an optional time axis."""
    on_cpu = device is None or str(device) == "cpu"

    def convert(x):
        if time_dim:
            x = x[:, None]
        tensor = torch.from_numpy(x)
        if tensor.is_floating_point() and tensor.dtype not in (torch.float32, torch.float16):
            tensor = tensor.float()
        return tensor if on_cpu else tensor.to(device)

    if isinstance(struct, np.ndarray):
        return convert(struct)
    if isinstance(struct, dict) and all(isinstance(v, np.ndarray) for v in struct.values()):
        return {k: convert(v) for k, v in struct.items()}
    return tree.map_structure(convert, struct)


def _stack(arrays: List[Any]) -> np.ndarray:
    """``np.stack`` of equally shaped arrays (``np.array`` does it in C, ~3x faster)."""
    try:
        out = np.array(arrays)
    except ValueError:
        out = None
    if out is None or out.dtype == object:
        return np.stack(arrays)
    return out


_F32 = np.dtype(np.float32)
_I32 = np.dtype(np.int32)


def _to_numpy(x):
    """As RLlib's convert_to_numpy: numpy, floats as float32, signed ints as int32."""
    if isinstance(x, torch.Tensor):
        if x.dim() == 0:
            return x.item()
        x = (x if x.device.type == "cpu" else x.cpu()).detach().numpy()
    else:
        x = np.asarray(x)
    kind = x.dtype.kind
    if kind == "f" and x.dtype != _F32:
        return x.astype(_F32)
    if kind == "i" and x.dtype != _I32:
        return x.astype(_I32)
    return x


def _sample_categorical(inputs):
    """TorchCategorical.from_logits(inputs).sample() and .logp() of the sample:
    torch.distributions.Categorical's own tensor operations, without building the
    distribution objects (same results, same RNG use). The index bookkeeping
    (reshape, gather) runs in numpy: the same values, fewer torch dispatches."""
    logits = inputs - inputs.logsumexp(dim=-1, keepdim=True)
    probs = torch.nn.functional.softmax(logits, dim=-1)
    n = logits.shape[-1]
    samples = torch.multinomial(probs.reshape(-1, n), 1, True).numpy()[:, 0]
    flat = logits.numpy().reshape(-1, n)
    logp = flat[np.arange(len(samples)), samples].reshape(logits.shape[:-1])
    return samples.reshape(logits.shape[:-1]), logp


_HALF_LOG_2PI = math.log(math.sqrt(2 * math.pi))


def _sample_diag_gaussian(inputs):
    """TorchDiagGaussian.from_logits(inputs).sample() and .logp() of the sample, with
    torch.distributions.Normal's own tensor operations (same results, same RNG use)."""
    loc, log_std = inputs.chunk(2, dim=-1)
    scale = log_std.exp()
    actions = torch.normal(loc, scale)
    logp = (-((actions - loc) ** 2) / (2 * scale**2) - scale.log() - _HALF_LOG_2PI).sum(-1)
    return actions, logp


# Exact distribution classes with a fast sampler; subclasses use the generic path.
_FAST_SAMPLERS = {TorchCategorical: _sample_categorical, TorchDiagGaussian: _sample_diag_gaussian}


# ------------------------------------------------------ episode construction
# RLlib's constructors validate and re-derive space structs for every buffer; the
# runner builds thousands of them per sample() call from data it already knows to
# be consistent. The fast paths set exactly the attributes the constructors set
# (ray 2.61's schemas, checked at import; any other version uses the constructors).
_ILB_FIELDS = ("_space", "_space_struct", "data", "finalized", "lookback")
_SA_SLOTS = frozenset((
    "actions", "agent_id", "extra_model_outputs", "id_", "infos", "is_terminated",
    "is_truncated", "module_id", "multi_agent_episode_id", "observations", "rewards", "t",
    "t_started", "_action_space", "_last_added_observation", "_last_added_infos",
    "_last_step_time", "_observation_space", "_start_time", "_custom_data",
))
_FAST_BUFFERS = sorted(vars(InfiniteLookbackBuffer(data=np.zeros(1)))) == sorted(_ILB_FIELDS)
_FAST_EPISODES = _FAST_BUFFERS and frozenset(getattr(SingleAgentEpisode, "__slots__", ())) == _SA_SLOTS
_SPACE_STRUCTS: Dict[int, Tuple[Any, Any]] = {}
_NONE_STRUCT = get_base_struct_from_space(None)


def _set_space(buf: InfiniteLookbackBuffer, space) -> None:
    """``buf.space = space`` (the property setter), with the struct cached."""
    if _FAST_BUFFERS:
        buf.__dict__["_space"] = space
        buf.__dict__["_space_struct"] = _space_struct(space)
    else:
        buf.space = space


def _space_struct(space):
    """get_base_struct_from_space(space), cached per space object."""
    if space is None:
        return _NONE_STRUCT
    hit = _SPACE_STRUCTS.get(id(space))
    if hit is None or hit[0] is not space:
        hit = (space, get_base_struct_from_space(space))
        _SPACE_STRUCTS[id(space)] = hit
    return hit[1]


def _buffer(data, lookback: int, space=None) -> InfiniteLookbackBuffer:
    """InfiniteLookbackBuffer(data, lookback) with ``lookback`` kept as given (the
    constructor caps it at len(data), which for dict data is the number of keys)."""
    if not _FAST_BUFFERS:
        buf = InfiniteLookbackBuffer(data=data, space=space)
        buf.lookback = lookback
        return buf
    buf = InfiniteLookbackBuffer.__new__(InfiniteLookbackBuffer)
    d = buf.__dict__
    d["data"] = data
    d["lookback"] = lookback
    d["finalized"] = not isinstance(data, list)
    d["_space"] = space
    d["_space_struct"] = _space_struct(space)
    return buf


def _single_agent_episode(*, id_, agent_id, module_id, multi_agent_episode_id, observations,
                          observation_space, infos, actions, action_space, rewards,
                          extra_model_outputs, terminated, truncated, t_started, length,
                          start_time, last_step_time) -> SingleAgentEpisode:
    """A SingleAgentEpisode of ready-made buffers, as its constructor would build it."""
    if not _FAST_EPISODES:
        sa = SingleAgentEpisode(
            id_=id_, agent_id=agent_id, module_id=module_id,
            multi_agent_episode_id=multi_agent_episode_id, observations=observations,
            observation_space=observation_space, infos=infos, actions=actions,
            action_space=action_space, rewards=rewards, extra_model_outputs=extra_model_outputs,
            terminated=terminated, truncated=truncated, t_started=t_started,
            len_lookback_buffer=observations.lookback,
        )
    else:
        sa = SingleAgentEpisode.__new__(SingleAgentEpisode)
        sa.id_ = id_ or uuid.uuid4().hex
        sa.agent_id = agent_id
        sa.module_id = module_id
        sa.multi_agent_episode_id = multi_agent_episode_id
        # As the observation_space / action_space setters: the buffers share them.
        _set_space(observations, observation_space)
        sa.observations = observations
        sa._observation_space = observation_space
        sa.infos = infos
        _set_space(actions, action_space)
        sa.actions = actions
        sa._action_space = action_space
        sa.rewards = rewards
        sa.is_terminated = terminated
        sa.is_truncated = truncated
        sa.extra_model_outputs = extra_model_outputs
        sa.t_started = t_started
        sa.t = t_started + length
        sa._custom_data = {}
        sa._last_added_observation = None
        sa._last_added_infos = None
    sa._start_time = start_time
    sa._last_step_time = last_step_time
    return sa


def _box_bounds(space):
    """(low, high, high - low, fully bounded, float dtype) of a Box, else None."""
    if not isinstance(space, gym.spaces.Box):
        return None
    bounded = bool(np.all(space.bounded_below) and np.all(space.bounded_above))
    is_float = space.dtype == np.float32 or space.dtype == np.float64
    if bounded and not is_float and not np.issubdtype(space.dtype, np.integer):
        return None
    return space.low, space.high, space.high - space.low, bounded, is_float


class LeanMultiAgentEnvRunner(SeededMultiAgentEnvRunner):
    """``MultiAgentEnvRunner`` with a lockstep, batched sampling loop (see module doc).

    Drop-in replacement: ``config.env_runners(env_runner_cls=LeanMultiAgentEnvRunner)``.
    ``MAPPGConfig`` uses it by default (``use_lean_env_runner=True``).

    Runners that sample (remote ones, or the local one when ``num_env_runners=0``)
    set torch to one intra-op thread: a runner owns (a share of) one core, and its
    forward passes are dispatch-bound.
    """

    @override(MultiAgentEnvRunner)
    def __init__(self, config, **kwargs):
        self._slots: List[_Slot] = []
        self._sub_envs: List[Any] = []
        self._step_envs = None
        self._layout_cache: Dict[Any, Any] = {}
        self._same_space_cache: Dict[Any, bool] = {}
        self._prev_forward = None
        # (module_id, column) -> structure template of nested module outputs.
        self._extra_structs: Dict[Tuple, Any] = {}
        super().__init__(config=config, **kwargs)
        # One torch thread wherever this runner samples (remote runners, or the
        # local one with num_env_runners=0): a runner owns at most one core and
        # its forward passes are dispatch-bound.
        if torch is not None and (self.worker_index or self.env is not None):
            if torch.get_num_threads() != 1:
                torch.set_num_threads(1)
        self._lean_reason = self._lean_unsupported_reason()
        if self._lean_reason is not None:
            logger.warning(
                "LeanMultiAgentEnvRunner: using the stock MultiAgentEnvRunner sampling "
                "loop because %s.", self._lean_reason
            )
        self._callback_needed = {
            name: self._callback_implemented(name) for name in _EPISODE_CALLBACKS
        }
        self._module_info: Dict[Any, Dict[str, Any]] = {}

    # ----------------------------------------------------------------- set-up
    def _callback_implemented(self, name: str) -> bool:
        if getattr(self.config, f"callbacks_{name}", None):
            return True
        base = getattr(RLlibCallback, name)
        return any(getattr(type(cb), name, base) is not base for cb in self._callbacks)

    def _lean_unsupported_reason(self) -> Optional[str]:
        cfg = self.config
        if cfg.framework_str != "torch" or torch is None:
            return f"the framework is {cfg.framework_str!r}, not torch"
        if getattr(cfg, "_env_to_module_connector", None) is not None:
            return "a custom env-to-module connector is configured"
        if getattr(cfg, "_module_to_env_connector", None) is not None:
            return "a custom module-to-env connector is configured"
        if not cfg.add_default_connectors_to_env_to_module_pipeline:
            return "add_default_connectors_to_env_to_module_pipeline is False"
        if not cfg.add_default_connectors_to_module_to_env_pipeline:
            return "add_default_connectors_to_module_to_env_pipeline is False"
        if self._callback_implemented("on_episode_step"):
            return "a callback implements on_episode_step (it needs per-step episodes)"
        if self.env is not None and not hasattr(self.env, "envs"):
            return f"the vector env {type(self.env).__name__} has no sub-envs to step"
        return None

    @override(MultiAgentEnvRunner)
    def make_env(self):
        super().make_env()
        self._sub_envs = list(getattr(self.env, "envs", []) or [])
        # A vector env that steps all its sub-envs in one call (VectorMPEEnv).
        self._step_envs = getattr(self.env, "step_envs", None)
        self._slots = [_Slot() for _ in range(self.num_envs)]
        self._layout_cache = {}
        self._same_space_cache = {}
        self._prev_forward = None
        if self._sub_envs:
            env0 = self._sub_envs[0].unwrapped
            self._obs_spaces = {a: env0.get_observation_space(a) for a in env0.possible_agents}
            self._act_spaces = {a: env0.get_action_space(a) for a in env0.possible_agents}
            self._act_structs = {a: get_base_struct_from_space(s) for a, s in self._act_spaces.items()}

    @override(MultiAgentEnvRunner)
    def make_module(self):
        super().make_module()
        self._module_info = {}
        self._extra_structs = {}

    def _info(self, module_id) -> Dict[str, Any]:
        """Cached per-module facts (invalidated when the module is rebuilt)."""
        info = self._module_info.get(module_id)
        if info is None:
            module = self.module[module_id]
            stateful = module.is_stateful()
            init = convert_to_numpy(module.get_initial_state()) if stateful else None
            # Runner modules only ever act: keep them in eval mode once, instead of
            # TorchRLModule.forward_exploration's eval()/train() toggling (a
            # recursive walk over all submodules, twice per call).
            module.eval()
            info = {
                "module": module,
                "stateful": stateful,
                "init_leaves": tree.flatten(init) if stateful else None,
                "state_struct": init,
                # A flat dict state (e.g. {"h": ...}) is rebuilt without dm-tree.
                "state_keys": (sorted(init) if isinstance(init, dict) and all(
                    isinstance(v, np.ndarray) for v in init.values()) else None),
                # Only Box actions are unsquashed or clipped for the env.
                "has_box": any(
                    isinstance(sp, gym.spaces.Box)
                    for struct in self._act_structs.values()
                    for sp in tree.flatten(struct)
                ),
                "explore_dist": module.get_exploration_action_dist_cls(),
                "inference_dist": module.get_inference_action_dist_cls(),
            }
            self._module_info[module_id] = info
        return info

    # ---------------------------------------------------------------- episodes
    def _new_shell(self, env_index: int) -> MultiAgentEpisode:
        """A fresh episode object, as the stock runner's ``_new_episode`` makes it."""
        episode = MultiAgentEpisode(
            observation_space=dict(self._obs_spaces),
            action_space=dict(self._act_spaces),
            agent_to_module_mapping_fn=self.config.policy_mapping_fn,
        )
        if self._callback_needed["on_episode_created"]:
            self._episode_callback("on_episode_created", env_index, episode)
        return episode

    def _episode_callback(self, which: str, env_index: int, episode: MultiAgentEpisode) -> None:
        kwargs = dict(
            episode=episode,
            env_runner=self,
            metrics_logger=self.metrics,
            env=self.env.unwrapped,
            rl_module=self.module,
            env_index=env_index,
        )
        if which == "on_episode_end":
            kwargs["prev_episode_chunks"] = self._ongoing_episodes_for_metrics[episode.id_]
        make_callback(
            which,
            callbacks_objects=self._callbacks,
            callbacks_functions=getattr(self.config, f"callbacks_{which}"),
            kwargs=kwargs,
        )

    def _start_episode(self, env_index: int, obs: Dict, infos: Dict) -> None:
        """Register the reset observations of env ``env_index`` in its slot."""
        slot = self._slots[env_index]
        slot.needs_reset = False
        slot.obs = obs
        slot.agents = _stock_agent_order(obs.keys())
        episode = slot.episode
        # Module per agent (may depend on the episode: one call per agent and episode,
        # as the stock MultiAgentEpisode does).
        groups: Dict[Any, List] = {}
        for aid in slot.agents:
            groups.setdefault(episode.module_for(aid), []).append(aid)
        slot.groups = tuple((mid, tuple(aids)) for mid, aids in groups.items())
        slot.group_index = {mid: gi for gi, (mid, _) in enumerate(slot.groups)}
        slot.steps = []
        slot.rewards = []
        slot.infos = [infos]
        slot.env_t_started = 0
        slot.lookback = None
        slot.start_time = time.perf_counter()
        slot.last_step_time = None
        slot.last_step = None
        slot.is_terminated = slot.is_truncated = False
        slot.agent_flags = {}
        if self._callback_needed["on_episode_start"]:
            # The stock runner hands over an episode holding the reset observations.
            episode.add_env_reset(observations=obs, infos=infos)
            self._episode_callback("on_episode_start", env_index, episode)

    def _build_chunk(self, slot: _Slot, final: bool) -> MultiAgentEpisode:
        """Turns the slot's collected steps into a numpy'ed ``MultiAgentEpisode``.

        The data of an env's agents that share a module sit in adjacent rows of each
        step's batch: one stack per leaf over the steps gathers all of them.

        Args:
            slot: The slot.
            final: True if the episode ended; False for a chunk of an ongoing
                episode cut at the end of ``sample()`` (the slot then continues
                with a successor chunk of the same episode).
        """
        episode = slot.episode
        steps = slot.steps
        S = len(steps)
        lb = slot.lookback
        L = lb["L"] if lb is not None else 0
        t0 = slot.env_t_started
        previous_agent_eps = episode.agent_episodes
        horizon = 0 if final else int(self.config.episode_lookback_horizon)
        L_next = min(horizon, L + S)
        snapshot: Dict[Any, Any] = {}
        agent_episodes: Dict[Any, SingleAgentEpisode] = {}
        final_obs = slot.obs
        seq_nos = np.full((S,), self._weights_seq_no, dtype=np.int64)

        for gi, (module_id, aids) in enumerate(slot.groups):
            n = len(aids)
            blocks = []
            for recs, positions in steps:
                mi, first = positions[gi]
                blocks.append((recs[mi], first, first + n))
            # Observations [S + 1, n, ...]: the step inputs, then the last obs.
            template = final_obs[aids[0]]
            obs_keys = _dict_keys(template)
            if obs_keys is not None:
                final_leaves = [[final_obs[a][k] for k in obs_keys] for a in aids]
            else:
                final_leaves = [tree.flatten(final_obs[a]) for a in aids]
            obs_arrays = []
            for k in range(len(final_leaves[0])):
                parts = [rec.obs[k][lo:hi] for rec, lo, hi in blocks]
                parts.append(_stack([fl[k] for fl in final_leaves]))
                obs_arrays.append(_stack(parts))
            if S:
                rec0 = blocks[0][0]
                act_arrays = [
                    _stack([rec.actions[k][lo:hi] for rec, lo, hi in blocks])
                    for k in range(len(rec0.actions))
                ]
                extra_arrays = {
                    col: [_stack([rec.out[col][k][lo:hi] for rec, lo, hi in blocks])
                          for k in range(len(leaves))]
                    for col, leaves in rec0.out.items()
                }
            else:
                act_arrays, extra_arrays = None, {}

            for j, aid in enumerate(aids):
                obs_leaves = [_column(x, j) for x in obs_arrays]
                if S:
                    act_leaves = [_column(x, j) for x in act_arrays]
                    rewards = np.asarray([rew[aid] for rew in slot.rewards], dtype=np.float64)
                    extras = {col: [_column(x, j) for x in v] for col, v in extra_arrays.items()}
                    if extras:  # as the stock runner: only with module outputs
                        extras[WEIGHTS_SEQ_NO] = [seq_nos]
                else:
                    act_leaves, rewards, extras = None, np.zeros((0,), np.float64), {}
                infos = [inf.get(aid, {}) for inf in slot.infos]
                if L:
                    prev = lb[aid]
                    obs_leaves = [np.concatenate([p, x]) for p, x in zip(prev["obs"], obs_leaves)]
                    act_leaves = (prev["actions"] if act_leaves is None else
                                  [np.concatenate([p, x]) for p, x in zip(prev["actions"], act_leaves)])
                    rewards = np.concatenate([prev["rewards"], rewards])
                    merged = dict(prev["extras"])
                    for col, leaves in extras.items():
                        merged[col] = ([np.concatenate([p, x]) for p, x in zip(merged[col], leaves)]
                                       if col in merged else leaves)
                    extras = merged
                    infos = prev["infos"] + infos
                if act_leaves is None:
                    act_leaves = [np.zeros((0,), dtype=np.int64)]

                act_struct = self._act_structs[aid]
                extra_bufs = {}
                for col, leaves in extras.items():
                    struct = self._extra_structs.get((module_id, col))
                    extra_bufs[col] = _buffer(
                        leaves[0] if struct is None else _unflatten(struct, _dict_keys(struct), leaves), L)
                term, trunc = slot.agent_flags.get(aid, (False, False))
                prev_sa = previous_agent_eps.get(aid)
                agent_episodes[aid] = _single_agent_episode(
                    id_=prev_sa.id_ if prev_sa is not None else None,
                    agent_id=aid,
                    module_id=module_id,
                    multi_agent_episode_id=episode.id_,
                    observations=_buffer(_unflatten(template, obs_keys, obs_leaves), L),
                    observation_space=self._obs_spaces.get(aid),
                    infos=_buffer(infos, min(L, len(infos))),
                    actions=_buffer(
                        act_leaves[0] if not isinstance(act_struct, (dict, tuple, list))
                        else tree.unflatten_as(act_struct, act_leaves), L),
                    action_space=self._act_spaces.get(aid),
                    rewards=_buffer(rewards, L, _REWARDS_SPACE),
                    extra_model_outputs=extra_bufs,
                    terminated=term,
                    truncated=trunc,
                    t_started=t0,
                    length=S,
                    start_time=slot.start_time,
                    last_step_time=slot.last_step_time,
                )
                if L_next:
                    snapshot[aid] = {
                        "obs": [x[-(L_next + 1):-1].copy() for x in obs_leaves],
                        "actions": [x[-L_next:].copy() for x in act_leaves],
                        "rewards": rewards[-L_next:].copy(),
                        "extras": {c: [x[-L_next:].copy() for x in v] for c, v in extras.items()},
                        "infos": infos[-(L_next + 1):-1],
                    }

        # The stock runner keeps the env's agent order in `agent_episodes`.
        ordered = {aid: agent_episodes[aid] for aid in final_obs if aid in agent_episodes}
        for aid, sa in agent_episodes.items():
            ordered.setdefault(aid, sa)
        env_t = t0 + S
        episode.agent_episodes = ordered
        episode.env_t_started = t0
        episode.env_t = env_t
        episode._len_lookback_buffers = L
        episode.agent_t_started = defaultdict(int, {aid: t0 for aid in ordered})
        mapping = defaultdict(InfiniteLookbackBuffer)
        for aid in ordered:
            mapping[aid] = InfiniteLookbackBuffer(data=list(range(t0 - L, env_t + 1)), lookback=L)
        episode.env_t_to_agent_t = mapping
        episode.is_terminated = slot.is_terminated
        episode.is_truncated = slot.is_truncated
        episode._start_time = slot.start_time
        episode._last_step_time = slot.last_step_time

        if not final:
            # The successor chunk of the same episode, as MultiAgentEpisode.cut().
            successor = MultiAgentEpisode(
                id_=episode.id_,
                observation_space=episode.observation_space,
                action_space=episode.action_space,
                env_t_started=env_t,
                agent_t_started={aid: env_t for aid in ordered},
                agent_module_ids={aid: sa.module_id for aid, sa in ordered.items()},
                agent_to_module_mapping_fn=episode.agent_to_module_mapping_fn,
            )
            successor._custom_data = copy.deepcopy(episode.custom_data)
            # Same SingleAgentEpisode ids across chunks, as cut() keeps them.
            successor.agent_episodes = {
                aid: SingleAgentEpisode(id_=sa.id_, agent_id=aid, module_id=sa.module_id,
                                        multi_agent_episode_id=episode.id_)
                for aid, sa in ordered.items()
            }
            slot.episode = successor
            slot.steps = []
            slot.rewards = []
            slot.infos = [slot.infos[-1]]
            slot.env_t_started = env_t
            slot.lookback = dict(snapshot, L=L_next) if L_next else None
            slot.start_time = None
            slot.last_step_time = None
        return episode

    # -------------------------------------------------------------- sampling
    @override(MultiAgentEnvRunner)
    def _sample(
        self,
        *,
        num_timesteps: Optional[int] = None,
        num_episodes: Optional[int] = None,
        explore: bool,
        random_actions: bool = False,
        force_reset: bool = False,
    ) -> List[MultiAgentEpisode]:
        if self._lean_reason is not None:
            return super()._sample(
                num_timesteps=num_timesteps,
                num_episodes=num_episodes,
                explore=explore,
                random_actions=random_actions,
                force_reset=force_reset,
            )
        if self.module is None and not random_actions:
            raise ValueError("LeanMultiAgentEnvRunner has no RLModule: sample with random_actions=True.")
        return self._lean_sample(
            num_timesteps=num_timesteps,
            num_episodes=num_episodes,
            explore=explore,
            random_actions=random_actions,
            force_reset=force_reset,
        )

    def _reset_all(self) -> None:
        """Reset every sub-env and start new episodes (discarding ongoing ones)."""
        self._ongoing_episodes_for_metrics.clear()
        self._prev_forward = None
        seeds = (self._sub_env_seeder.next_seeds(self.num_envs)
                 if self._needs_initial_reset else [None] * self.num_envs)
        for i in range(self.num_envs):
            self._slots[i] = _Slot()
            self._slots[i].episode = self._new_shell(i)
        t = time.perf_counter()
        results = []
        for i, env in enumerate(self._sub_envs):
            results.append(env.reset(seed=seeds[i]))
        self.metrics.log_value(ENV_RESET_TIMER, time.perf_counter() - t, reduce="ema")
        for i, (obs, infos) in enumerate(results):
            self._start_episode(i, obs, infos)
        self._needs_initial_reset = False

    def _layout(self, acting: List[int]):
        """Row layout of one step's forward passes for the acting envs.

        Returns ``(modules, positions)``: ``modules`` is a list of
        ``(module_id, [(env_index, agents, first_row), ...], num_rows)`` in the
        order modules first appear (env-major, agents in stock order) and
        ``positions[env_index]`` a tuple ``((module_index, first_row), ...)`` per
        group of the env's slot.
        """
        slots = self._slots
        key = tuple((i, slots[i].groups) for i in acting)
        cached = self._layout_cache.get(key)
        if cached is not None:
            return cached
        module_index: Dict[Any, int] = {}
        modules: List[List] = []
        positions: Dict[int, Tuple] = {}
        for i in acting:
            pos = []
            for mid, aids in slots[i].groups:
                mi = module_index.get(mid)
                if mi is None:
                    mi = module_index[mid] = len(modules)
                    modules.append([mid, [], 0])
                entry = modules[mi]
                pos.append((mi, entry[2]))
                entry[1].append((i, aids, entry[2]))
                entry[2] += len(aids)
            positions[i] = tuple(pos)
        result = ([tuple(m) for m in modules], positions)
        if len(self._layout_cache) > 256:
            self._layout_cache.clear()
        self._layout_cache[key] = result
        return result

    def _forward(self, modules, explore: bool, random_actions: bool, t: int):
        """Batched forward pass and action sampling for every module of one step.

        Returns (records, env_actions): one ``_StepRecord`` per module and, per
        module, the flat leaves of the actions for the env (unsquashed/clipped).
        """
        slots = self._slots
        records = []
        env_actions = []
        infer_time = 0.0
        normalize = self.config.normalize_actions
        clip = self.config.clip_actions
        for mi, (mid, entries, num_rows) in enumerate(modules):
            rows_obs = [slots[i].obs[a] for i, aids, _ in entries for a in aids]
            obs_struct, obs_leaves = _stack_structs(rows_obs)
            if random_actions:
                acts = [self._act_spaces[a].sample() for i, aids, _ in entries for a in aids]
                act_leaves = tree.flatten(batch_structs(acts))
                records.append(_StepRecord(obs_leaves, {}, act_leaves))
                env_actions.append(act_leaves)
                continue
            info = self._info(mid)
            module = info["module"]
            stateful = info["stateful"]
            # As the env-to-module pipeline: a time axis for stateful modules
            # (AddTimeDimToBatchAndZeroPad), STATE_IN from the agent's previous
            # STATE_OUT or the initial state (AddStatesFromEpisodesToBatch),
            # torch tensors (NumpyToTensor).
            batch = {Columns.OBS: _to_tensor(obs_struct, stateful, self._device)}
            if stateful:
                batch[Columns.STATE_IN] = self._state_in(mi, mid, entries, info)
            t_start = time.perf_counter()
            # inference_mode: no autograd bookkeeping at all (cheaper than the
            # no_grad the module uses itself); results are identical.
            with torch.inference_mode():
                if explore:
                    fwd = (module.forward_exploration(batch, t=t) if module.training
                           else module._forward_exploration(batch, t=t))
                    dist_cls = info["explore_dist"]
                else:
                    fwd = (module.forward_inference(batch) if module.training
                           else module._forward_inference(batch))
                    dist_cls = info["inference_dist"]
                # As GetActions.
                if Columns.ACTIONS not in fwd and Columns.ACTION_DIST_INPUTS in fwd:
                    sampler = _FAST_SAMPLERS.get(dist_cls) if explore else None
                    if sampler is not None:
                        actions, logp = sampler(fwd[Columns.ACTION_DIST_INPUTS])
                    else:
                        dist = dist_cls.from_logits(fwd[Columns.ACTION_DIST_INPUTS])
                        if not explore:
                            dist = dist.to_deterministic()
                        actions = dist.sample()
                        logp = None
                    fwd[Columns.ACTIONS] = actions
                    if Columns.ACTION_LOGP not in fwd:
                        fwd[Columns.ACTION_LOGP] = dist.logp(actions) if logp is None else logp
            infer_time += time.perf_counter() - t_start
            # As TensorToNumpy (with its 64 -> 32 bit reduction) and
            # RemoveSingleTsTimeRankFromBatch (time axis off, except STATE_OUT).
            out = {}
            act_leaves = None
            for col, value in fwd.items():
                if col == Columns.ACTIONS_FOR_ENV:
                    continue
                if isinstance(value, (torch.Tensor, np.ndarray)):
                    leaves = [_to_numpy(value)]
                    nested = False
                else:
                    leaves = [_to_numpy(x) for x in tree.flatten(value)]
                    nested = True
                if stateful and col != Columns.STATE_OUT:
                    leaves = [_squeeze_time(x) for x in leaves]
                if col == Columns.ACTIONS:
                    act_leaves = leaves
                    continue
                out[col] = leaves
                if (mid, col) not in self._extra_structs:
                    # Structure template of nested outputs (e.g. STATE_OUT {"h": ...}).
                    self._extra_structs[(mid, col)] = (
                        tree.unflatten_as(value, leaves) if nested else None)
            records.append(_StepRecord(obs_leaves, out, act_leaves))
            # As NormalizeAndClipActions (per agent space; batched when all agents of
            # the module share one space).
            if (normalize or clip) and info["has_box"]:
                env_actions.append(self._actions_for_env(mid, entries, act_leaves, normalize))
            else:
                env_actions.append(act_leaves)
        self._infer_time += infer_time
        self._prev_forward = None if random_actions else (modules, records)
        return records, env_actions

    def _state_in(self, mi: int, mid, entries, info) -> Any:
        """STATE_IN of one module's rows, as AddStatesFromEpisodesToBatch builds it:
        each agent's STATE_OUT of its previous step, or the initial state."""
        prev = self._prev_forward
        keys = info["state_keys"]
        if prev is not None and prev[0][mi][0] == mid and prev[0][mi][1] is entries:
            # Same envs and rows as in the previous step: the previous step's
            # STATE_OUT rows are this step's STATE_IN rows.
            leaves = prev[1][mi].out[Columns.STATE_OUT]
        else:
            init = info["init_leaves"]
            n_leaves = len(init)
            parts = [[] for _ in range(n_leaves)]
            slots = self._slots
            for i, aids, _ in entries:
                slot = slots[i]
                n = len(aids)
                src = None
                if slot.last_step is not None:
                    recs, positions = slot.last_step
                    gi = slot.group_index[mid]
                    pmi, first = positions[gi]
                    src = recs[pmi].out.get(Columns.STATE_OUT)
                for k in range(n_leaves):
                    if src is None:
                        parts[k].append(np.broadcast_to(init[k], (n,) + init[k].shape))
                    else:
                        parts[k].append(src[k][first:first + n])
            leaves = [np.concatenate(p) for p in parts]
        struct = (dict(zip(keys, leaves)) if keys is not None
                  else tree.unflatten_as(info["state_struct"], leaves))
        return _to_tensor(struct, False, self._device)

    def _actions_for_env(self, mid, entries, act_leaves, normalize: bool):
        aids = tuple(a for _, group, _ in entries for a in group)
        key = (mid, aids)
        fast = self._same_space_cache.get(key)
        if fast is None:
            # Space equality is slow (Box.__eq__ runs np.allclose): once per layout.
            first_space = self._act_spaces[aids[0]]
            same = all(self._act_spaces[a] == first_space for a in aids)
            fast = (same, _box_bounds(first_space) if same else None)
            if len(self._same_space_cache) > 256:
                self._same_space_cache.clear()
            self._same_space_cache[key] = fast
        same, bounds = fast
        fn = unsquash_action if normalize else clip_action
        if same:
            if bounds is not None and len(act_leaves) == 1:
                # unsquash_action / clip_action of one Box, on all rows at once
                # (the same element-wise operations).
                low, high, diff, bounded, is_float = bounds
                a = act_leaves[0]
                # np.clip(a, low, high) == minimum(maximum(a, low), high), without
                # np.clip's Python-level argument handling.
                if normalize:
                    if not bounded:
                        return act_leaves
                    if is_float:
                        a = low + (a + 1.0) * diff / 2.0
                        return [np.minimum(np.maximum(a, low), high)]
                    return [low + a]
                return [np.minimum(np.maximum(a, low), high)]
            struct0 = self._act_structs[aids[0]]
            acts = tree.unflatten_as(struct0, act_leaves) if len(act_leaves) > 1 else act_leaves[0]
            return tree.flatten(fn(acts, struct0))
        out = [np.array(x, copy=True) for x in act_leaves]
        for r, a in enumerate(aids):
            struct = self._act_structs[a]
            row = tree.unflatten_as(struct, [x[r] for x in act_leaves]) if len(act_leaves) > 1 else act_leaves[0][r]
            for x, v in zip(out, tree.flatten(fn(row, struct))):
                x[r] = v
        return out

    def _lean_sample(self, *, num_timesteps, num_episodes, explore, random_actions, force_reset):
        done_episodes: List[MultiAgentEpisode] = []
        env_ts = 0
        agent_ts = 0
        eps = 0
        self._infer_time = 0.0
        env_time = 0.0
        n_env_calls = 0
        agent_steps: Dict[Any, int] = defaultdict(int)
        module_steps: Dict[Any, int] = defaultdict(int)
        num_runners = self.config.num_env_runners or 1
        count_env_steps = self.config.count_steps_by == "env_steps"

        if force_reset or num_episodes is not None or self._needs_initial_reset:
            self._reset_all()
        if num_episodes is not None:
            self._needs_initial_reset = True
        # Modules may have been added, removed or rebuilt since the last call.
        for module_id, info in list(self._module_info.items()):
            if module_id not in self.module or info["module"] is not self.module[module_id]:
                self._module_info.clear()
                self._extra_structs.clear()
                break

        slots = self._slots
        envs = self._sub_envs
        n = self.num_envs
        while (
            (eps < num_episodes)
            if num_timesteps is None
            else (env_ts < num_timesteps if count_env_steps else agent_ts < num_timesteps)
        ):
            acting = [i for i in range(n) if not slots[i].needs_reset]
            if acting:
                modules, positions = self._layout(acting)
                t = (self.num_env_steps_sampled_lifetime // num_runners + env_ts) * num_runners
                records, env_actions = self._forward(modules, explore, random_actions, t)
            else:
                modules, positions, records, env_actions = (), {}, [], []
                self._prev_forward = None
            # Actions per acting env.
            actions_per_env: Dict[int, Dict] = {}
            for (mid, entries, _), leaves in zip(modules, env_actions):
                single = len(leaves) == 1
                leaf0 = leaves[0]
                for i, aids, first_row in entries:
                    acts = actions_per_env.setdefault(i, {})
                    if single:
                        for j, a in enumerate(aids):
                            acts[a] = leaf0[first_row + j]
                    else:
                        for j, a in enumerate(aids):
                            acts[a] = tree.unflatten_as(
                                self._act_structs[a], [x[first_row + j] for x in leaves])
            # Step (or auto-reset) every env, in env order.
            t_env = time.perf_counter()
            try:
                if self._step_envs is not None:
                    results = self._step_envs(
                        [None if slots[i].needs_reset else actions_per_env[i] for i in range(n)])
                else:
                    results = []
                    for i in range(n):
                        if slots[i].needs_reset:
                            results.append(envs[i].reset())
                        else:
                            results.append(envs[i].step(actions_per_env[i]))
            except Exception as e:  # as EnvRunner._try_env_step
                self.metrics.log_value(NUM_ENV_STEP_FAILURES_LIFETIME, 1, reduce="lifetime_sum")
                if not self.config.restart_failed_sub_environments:
                    logger.exception(
                        "LeanMultiAgentEnvRunner: environment step failed and "
                        "'config.restart_failed_sub_environments' is False: %s", e)
                    # The env's own message (e.g. EnvOutputError's agent, key and
                    # step) must reach the user, not only the chained traceback.
                    raise RuntimeError(f"Environment step failed: {e}") from e
                if not isinstance(e, StepFailedRecreateEnvError):
                    logger.exception(
                        "LeanMultiAgentEnvRunner: environment step failed; recreating and "
                        "resetting all envs of this runner. The original error is: %s", e)
                self.make_env()
                slots = self._slots
                envs = self._sub_envs
                env_ts = 0
                agent_ts = 0
                self._reset_all()
                continue
            now = time.perf_counter()
            env_time += now - t_env
            n_env_calls += 1

            finished = []
            for i in range(n):
                slot = slots[i]
                res = results[i]
                if slot.needs_reset:
                    obs, infos = res
                    self._start_episode(i, obs, infos)
                    continue
                obs, rewards, terms, truncs, infos = res
                step = (records, positions[i])
                slot.steps.append(step)
                slot.last_step = step
                slot.rewards.append(rewards)
                slot.infos.append(infos)
                slot.obs = obs
                slot.last_step_time = now
                if slot.start_time is None:
                    slot.start_time = now
                n_agents = len(slot.agents)
                if len(obs) != n_agents:
                    self._unsupported_env(f"env {i} returned observations for {sorted(obs)} "
                                          f"after agents {sorted(slot.agents)} acted")
                env_ts += 1
                agent_ts += n_agents
                all_term = bool(terms.get("__all__", False))
                all_trunc = bool(truncs.get("__all__", False))
                if not (all_term or all_trunc):
                    flagged = [a for a in slot.agents if terms.get(a) or truncs.get(a)]
                    if flagged:
                        if len(flagged) < n_agents:
                            self._unsupported_env(
                                f"agents {flagged} of env {i} finished before the others")
                        # All agents done without "__all__": as MultiAgentEpisode.
                        all_term = any(terms.get(a) for a in slot.agents)
                        all_trunc = not all_term
                if all_term or all_trunc:
                    slot.is_terminated = all_term
                    slot.is_truncated = all_trunc and not all_term
                    slot.agent_flags = {
                        a: (bool(terms.get(a, False)) or slot.is_terminated,
                            bool(truncs.get(a, False)) or slot.is_truncated)
                        for a in slot.agents
                    }
                    finished.append(i)
            # Finished episodes, in env order (as the stock runner's second loop).
            for i in finished:
                slot = slots[i]
                # The episode's last observation is never batched: copy it.
                slot.obs = tree.map_structure(np.array, slot.obs)
                eps += 1
                episode = self._build_chunk(slot, final=True)
                if self._callback_needed["on_episode_end"]:
                    self._episode_callback("on_episode_end", i, episode)
                self._prune_zero_len_sa_episodes(episode)
                done_episodes.append(episode)
                slot.needs_reset = True
                slot.episode = self._new_shell(i)
                if num_episodes is not None and eps >= num_episodes:
                    break

        # Counts for the metrics (per step in the stock runner, once here).
        for episode in done_episodes:
            self._count_steps(episode, agent_steps, module_steps)
        ongoing: List[MultiAgentEpisode] = []
        if num_timesteps is None:
            # Steps of episodes that the next call's reset discards still count.
            for slot in slots:
                if not slot.needs_reset and slot.steps:
                    for mid, aids in slot.groups:
                        for aid in aids:
                            agent_steps[aid] += len(slot.steps)
                            module_steps[mid] += len(slot.steps)
        else:
            for i, slot in enumerate(slots):
                if slot.needs_reset or not slot.steps:
                    continue
                slot.obs = tree.map_structure(np.array, slot.obs)
                chunk = self._build_chunk(slot, final=False)
                self._ongoing_episodes_for_metrics[chunk.id_].append(chunk)
                self._count_steps(chunk, agent_steps, module_steps)
                ongoing.append(chunk)
        self._done_episodes_for_metrics.extend(done_episodes)
        self._log_sample_metrics(env_ts, len(done_episodes), agent_steps, module_steps,
                                 env_time, n_env_calls)
        return done_episodes + ongoing

    def _count_steps(self, episode, agent_steps, module_steps) -> None:
        for aid, sa in episode.agent_episodes.items():
            k = len(sa)
            agent_steps[aid] += k
            module_steps[sa.module_id] += k

    def _log_sample_metrics(self, env_steps, num_episodes, agent_steps, module_steps,
                            env_time, n_env_calls) -> None:
        m = self.metrics
        if env_steps > 0:
            self._log_env_steps(metric=self._metrics_num_env_steps_sampled, num_steps=env_steps)
            m.log_value(NUM_ENV_STEPS_SAMPLED, env_steps, reduce="sum")
            m.log_value(NUM_ENV_STEPS_SAMPLED_LIFETIME, env_steps, reduce="lifetime_sum",
                        with_throughput=True)
        if n_env_calls > 0:
            self._log_env_steps(metric=self._metrics_num_try_env_step, num_steps=n_env_calls)
            m.log_value(ENV_STEP_TIMER, env_time / n_env_calls, reduce="ema")
            m.log_value(RLMODULE_INFERENCE_TIMER, self._infer_time / n_env_calls, reduce="ema")
        if num_episodes > 0:
            m.log_value(NUM_EPISODES, num_episodes, reduce="sum")
            m.log_value(NUM_EPISODES_LIFETIME, num_episodes, reduce="lifetime_sum")
        for aid, k in agent_steps.items():
            if k:
                m.log_value((NUM_AGENT_STEPS_SAMPLED, str(aid)), k, reduce="sum")
                m.log_value((NUM_AGENT_STEPS_SAMPLED_LIFETIME, str(aid)), k, reduce="lifetime_sum")
        for mid, k in module_steps.items():
            if k:
                m.log_value((NUM_MODULE_STEPS_SAMPLED, mid), k, reduce="sum")
                m.log_value((NUM_MODULE_STEPS_SAMPLED_LIFETIME, mid), k, reduce="lifetime_sum")

    def _unsupported_env(self, what: str) -> None:
        raise NotImplementedError(
            f"LeanMultiAgentEnvRunner needs simultaneous-move envs in which every agent "
            f"acts at every step until '__all__' ends the episode, but {what}. Use the "
            "stock runner: MAPPGConfig().training(use_lean_env_runner=False) (or "
            "config.env_runners(env_runner_cls=MultiAgentEnvRunner))."
        )
