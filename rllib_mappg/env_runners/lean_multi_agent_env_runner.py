"""A lean ``MultiAgentEnvRunner``: lockstep sampling, one batched forward pass per module.

Why: in ray 2.61 the stock ``MultiAgentEnvRunner._sample`` spends more time per env step on
bookkeeping than MPE or MaMuJoCo spend on physics (two connector pipelines per step,
``add_env_step`` per sub-env, about ten ``MetricsLogger`` calls per agent, a deepcopy of
all observations). This runner resets or steps all sub-envs in lockstep (with one
``step_envs(requests)`` call where the vector env has one, e.g. ``VectorMPEEnv``: None
resets, an action dict steps; an env that finished resets in the next step and sits out
its forward pass, as with the vector env's auto-reset), runs one forward pass per RLModule
over the acting agents of all envs and writes the data into one numpy table per module,
in which each env owns fixed columns. Each episode chunk is built once, on public APIs:
every agent's ``SingleAgentEpisode`` by its constructor from copies of its columns
(numpy already), in an empty ``MultiAgentEpisode``; continuations as ``cut()`` makes them.
Same seeds, weights and torch RNG give the episodes and metrics of
``SeededMultiAgentEnvRunner`` (tests/env_runners).

The stock loop takes over (logged once) for custom or disabled default connectors,
``episodes_to_numpy=False``, ``on_episode_step`` callbacks, frameworks other than torch
and vector envs without sub-envs. Envs must be simultaneous-move (every agent acts at
every step until ``__all__``). ``episode_duration_sec_mean`` reads 0.0: an episode's
timers can only be set privately.
"""

from __future__ import annotations

import copy
import logging
import time
from collections import Counter
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import tree

from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.callbacks.utils import make_callback
from ray.rllib.connectors.module_to_env.get_actions import GetActions
from ray.rllib.core.columns import Columns
from ray.rllib.env.env_errors import StepFailedRecreateEnvError
from ray.rllib.env.env_runner import NUM_ENV_STEP_FAILURES_LIFETIME
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.env.utils.infinite_lookback_buffer import InfiniteLookbackBuffer
from ray.rllib.utils.annotations import override
from ray.rllib.utils.framework import try_import_torch
from ray.rllib.utils.metrics import (
    ENV_STEP_TIMER, NUM_AGENT_STEPS_SAMPLED, NUM_AGENT_STEPS_SAMPLED_LIFETIME, NUM_ENV_STEPS_SAMPLED,
    NUM_ENV_STEPS_SAMPLED_LIFETIME, NUM_EPISODES, NUM_EPISODES_LIFETIME, NUM_MODULE_STEPS_SAMPLED,
    NUM_MODULE_STEPS_SAMPLED_LIFETIME, RLMODULE_INFERENCE_TIMER, WEIGHTS_SEQ_NO)
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.spaces.space_utils import batch, clip_action, get_base_struct_from_space, unsquash_action
from ray.rllib.utils.torch_utils import convert_to_torch_tensor

from rllib_mappg.connectors.agent_order import agent_order
from rllib_mappg.env_runners.seeded_multi_agent_env_runner import SeededMultiAgentEnvRunner
from rllib_mappg.envs.vector_mpe_env import IDLE, step_sub_envs
from rllib_mappg.rllib_internals import env_runner as rllib_env_runner

torch, _ = try_import_torch()
logger = logging.getLogger(__name__)

__all__ = ["LeanMultiAgentEnvRunner"]


def _is_flat_dict(x: Any) -> bool:
    return isinstance(x, dict) and not any(isinstance(v, (dict, list, tuple)) for v in x.values())


def _leaves(struct: Any) -> List[Any]:
    """dm-tree's flat leaves (dict keys sorted); an array is its own leaf."""
    return [struct] if isinstance(struct, np.ndarray) else tree.flatten(struct)


def _stack(rows: List[Any]) -> List[np.ndarray]:
    """Flat leaves [len(rows), ...] of equally structured rows (``np.array`` stacks a
    list of arrays in C, several times faster than ``np.stack``)."""
    first = rows[0]
    if isinstance(first, np.ndarray):
        return [np.array(rows)]
    if _is_flat_dict(first):
        return [np.array([r[k] for r in rows]) for k in sorted(first)]
    return [np.array(col) for col in zip(*map(tree.flatten, rows))]


def _per_row(template: Any, columns: Sequence[Sequence]) -> List[Any]:
    """One struct per row from per-leaf sequences of rows (the inverse of `_stack`)."""
    if not isinstance(template, (dict, list, tuple)):
        return list(columns[0])
    if _is_flat_dict(template):
        keys = sorted(template)
        return [dict(zip(keys, vals)) for vals in zip(*columns)]
    return [tree.unflatten_as(template, list(vals)) for vals in zip(*columns)]


def _unflatten(template: Any, leaves: Sequence[np.ndarray]) -> Any:
    return _per_row(template, [[x] for x in leaves])[0]


class _Table:
    """One module's data, column -> (row template, flat leaves [step, width, ...]): axis 1
    holds one agent of one sub-env (width = sub-envs x agents), so a sub-env's buffers
    are its fixed columns and one assignment per leaf writes a step of all sub-envs."""

    def __init__(self, width: int) -> None:
        self.width = width
        self.cols: Dict[str, Tuple[Any, List[np.ndarray]]] = {}

    def put(self, col: str, row: int, idx: Any, template: Any, leaves: List[np.ndarray]) -> None:
        entry = self.cols.get(col)
        if entry is None or len(entry[1][0]) <= row:
            grown = [np.zeros((max(64, 2 * row), self.width) + x.shape[1:], x.dtype) for x in leaves]
            for new, old in zip(grown, entry[1] if entry else ()):
                new[:len(old)] = old
            entry = self.cols[col] = (template, grown)
        for buf, x in zip(entry[1], leaves):
            buf[row, idx] = x

    def column(self, col: str, rows: slice, column: int, lookback: int) -> InfiniteLookbackBuffer:
        """One sub-env agent's rows as a finalized buffer (a copy: the rows are reused)."""
        template, bufs = self.cols[col]
        buffer = InfiniteLookbackBuffer(data=_unflatten(template, [buf[rows, column].copy() for buf in bufs]))
        # The constructor clamps `lookback` to len(data), which for a dict of arrays
        # is its number of keys, not of steps.
        buffer.lookback = lookback
        return buffer

    def shift(self, offset: int, end: int) -> None:
        """Moves rows [offset, end) to the front."""
        for _, bufs in self.cols.values():
            for buf in bufs:
                n = max(min(end, len(buf)) - offset, 0)
                buf[:n] = buf[offset:offset + n]


class _Slot:
    """The episode chunk of one sub-env: its steps are rows ``row0 .. row0 + t`` of its
    columns (``t`` counts the lookback steps too)."""

    def __init__(self, shell: MultiAgentEpisode) -> None:
        self.shell = shell  # id, module mapping and the callbacks' episode
        self.custom_data = shell.custom_data
        self.needs_reset, self.sa_ids, self.flags, self.groups = True, None, None, ()
        self.steps = self.t = self.lookback = self.env_t_started = self.row0 = 0
        # idle: the sub-env sits out (neither reset nor stepped) because a
        # sample(num_episodes=n) call has started its n episodes; rank: the order in
        # which this slot's episode started within such a call.
        self.idle, self.rank = False, 0


class LeanMultiAgentEnvRunner(SeededMultiAgentEnvRunner):
    """``MultiAgentEnvRunner`` with a lockstep, batched sampling loop (see module doc);
    ``MAPPGConfig`` uses it by default (``use_lean_env_runner=True``)."""

    @override(MultiAgentEnvRunner)
    def __init__(self, config, **kwargs) -> None:
        super().__init__(config=config, **kwargs)
        # A runner owns at most one core and its forward passes are dispatch-bound:
        # one torch thread wherever it samples (remote, or local without remotes).
        if torch is not None and (self.worker_index or self.env is not None):
            torch.set_num_threads(1)
        self._slots: List[_Slot] = []
        self._tables: Dict[Any, _Table] = {}
        self._module_facts: Dict[Any, Tuple] = {}
        self._get_actions = GetActions()
        self._callback_needed = {name: self._callback_implemented(name) for name in (
            "on_episode_created", "on_episode_start", "on_episode_end")}
        self._lean_reason = self._lean_unsupported_reason()
        if self._lean_reason is not None:
            logger.warning("LeanMultiAgentEnvRunner: using the stock MultiAgentEnvRunner "
                           "sampling loop because %s.", self._lean_reason)

    def _callback_implemented(self, name: str) -> bool:
        base = getattr(RLlibCallback, name)
        return bool(getattr(self.config, f"callbacks_{name}", None)) or any(
            getattr(type(cb), name, base) is not base for cb in rllib_env_runner.callbacks(self))

    def _lean_unsupported_reason(self) -> Optional[str]:
        cfg = self.config
        if cfg.framework_str != "torch" or torch is None:
            return f"the framework is {cfg.framework_str!r}, not torch"
        for side in ("env_to_module", "module_to_env"):
            if rllib_env_runner.user_connector_builder(cfg, side) is not None:
                return f"a custom {side.replace('_', '-')} connector is configured"
            if not getattr(cfg, f"add_default_connectors_to_{side}_pipeline"):
                return f"add_default_connectors_to_{side}_pipeline is False"
        if not cfg.episodes_to_numpy:
            return "episodes_to_numpy is False (this runner returns numpy'ed episodes only)"
        if self._callback_implemented("on_episode_step"):
            return "a callback implements on_episode_step (it needs per-step episodes)"
        if self.env is not None and not hasattr(self.env, "envs"):
            return f"the vector env {type(self.env).__name__} has no sub-envs to step"
        return None

    @override(MultiAgentEnvRunner)
    def _sample(self, *, num_timesteps: Optional[int] = None, num_episodes: Optional[int] = None,
                explore: bool, random_actions: bool = False,
                force_reset: bool = False) -> List[MultiAgentEpisode]:
        if self._lean_reason is not None:
            return super()._sample(num_timesteps=num_timesteps, num_episodes=num_episodes,
                                   explore=explore, random_actions=random_actions,
                                   force_reset=force_reset)
        if self.module is None and not random_actions:
            raise ValueError("LeanMultiAgentEnvRunner has no RLModule: sample with random_actions=True.")
        self._counts: Tuple[Counter, Counter] = (Counter(), Counter())  # agent, module steps
        self._env_time, self._infer_time, self._env_calls = 0.0, 0.0, 0
        if num_episodes is not None and num_episodes < 1:
            raise ValueError(f"sample(num_episodes=...) needs at least 1 episode, got {num_episodes}.")
        if force_reset or num_episodes is not None or rllib_env_runner.needs_initial_reset(self):
            self._reset_all(num_episodes)
        if num_episodes is not None:
            rllib_env_runner.set_needs_initial_reset(self, True)
        done: List[Tuple[int, MultiAgentEpisode]] = []  # (start rank, episode)
        env_ts = agent_ts = 0
        by_agent_steps = self.config.count_steps_by != "env_steps"
        runners = self.config.num_env_runners or 1
        while (len(done) < num_episodes if num_timesteps is None
               else (agent_ts if by_agent_steps else env_ts) < num_timesteps):
            slots = self._slots
            acting = [i for i, slot in enumerate(slots) if not slot.needs_reset]
            t = (self.num_env_steps_sampled_lifetime // runners + env_ts) * runners
            actions = self._act(acting, explore, random_actions, t) if acting else {}
            results = self._step([IDLE if slot.idle else actions.get(i) for i, slot in enumerate(slots)])
            if results is None:  # a sub-env failed and the envs were recreated
                env_ts = agent_ts = 0
                self._reset_all(None if num_episodes is None else num_episodes - len(done), first_rank=len(done))
                continue
            finished = []
            for i, (slot, result) in enumerate(zip(slots, results)):
                if slot.idle:
                    continue
                if slot.needs_reset:
                    self._start_episode(i, *result, row0=self._row + 1)
                    continue
                slot.obs, rewards, terms, truncs, infos = result
                slot.rewards.append(rewards)
                slot.infos.append(infos)
                slot.t += 1
                slot.steps += 1
                env_ts += 1
                agent_ts += len(slot.order)
                if self._is_done(i, slot, terms, truncs):
                    finished.append(i)
            for i in finished:  # in env order, as the stock runner
                done.append((self._slots[i].rank, self._build_chunk(i, final=True)))
                self._flush_counts(self._slots[i])
                self._slots[i] = self._next_slot(i, num_episodes)
            self._row += 1
            if self._row >= self._compact_at:
                self._compact()
        # Episodes asked for by number in the order they started (the order in which
        # sequential evaluation would have run them); by steps, in the order they ended.
        done = [episode for _, episode in (sorted(done, key=lambda d: d[0]) if num_episodes else done)]
        ongoing = []
        if num_timesteps is not None:
            for i, slot in enumerate(self._slots):
                if not slot.needs_reset and slot.t > slot.lookback:
                    ongoing.append(self._build_chunk(i, final=False))
                    rllib_env_runner.ongoing_episodes_for_metrics(self)[ongoing[-1].id_].append(
                        ongoing[-1])
            self._compact()
        for slot in self._slots:
            self._flush_counts(slot)
        rllib_env_runner.done_episodes_for_metrics(self).extend(done)
        self._log_metrics(env_ts, len(done))
        return done + ongoing

    def _next_slot(self, i: int, num_episodes: Optional[int]) -> _Slot:
        """A fresh slot for sub-env ``i`` after its episode ended: it resets in the next
        step, unless ``num_episodes`` episodes have started in this call (then it idles).

        Asked for n episodes, the runner starts exactly n and returns when all of them
        have ended. Starting more and stopping at the n-th to end (the stock runner's
        rule) keeps the episodes that end early: where short episodes are the bad ones
        (a walker that falls), the mean return is biased low."""
        slot = _Slot(self._new_shell(i))
        if num_episodes is not None:
            if self._started < num_episodes:
                slot.rank, self._started = self._started, self._started + 1
            else:
                slot.idle = True
        return slot

    def _reset_all(self, num_episodes: Optional[int] = None, first_rank: int = 0) -> None:
        """Resets all sub-envs (seeded at the initial reset by
        ``SeededMultiAgentEnvRunner._try_env_reset``) and starts new episodes: in every
        sub-env, or in the first ``num_episodes`` of them (the others idle), ranked
        from ``first_rank`` on."""
        for slot in self._slots:
            self._flush_counts(slot)
        rllib_env_runner.ongoing_episodes_for_metrics(self).clear()
        self._spaces = [({a: e.get_observation_space(a) for a in e.possible_agents},
                         {a: e.get_action_space(a) for a in e.possible_agents})
                        for e in (env.unwrapped for env in self.env.envs)]
        act_spaces = self._spaces[0][1]
        self._agent_index = {a: k for k, a in enumerate(act_spaces)}
        self._act_structs = {a: get_base_struct_from_space(s) for a, s in act_spaces.items()}
        # Agent -> the first agent with an equal action space (Box == is slow: once here).
        self._space_class = {a: next(b for b in act_spaces if act_spaces[b] == s)
                             for a, s in act_spaces.items()}
        self._tables, self._row, self._compact_at = {}, 0, 256
        self._slots = [_Slot(self._new_shell(i)) for i in range(self.num_envs)]
        obs, infos = self._try_env_reset()
        starting = self.num_envs if num_episodes is None else min(num_episodes, self.num_envs)
        self._started = first_rank + starting
        for i, slot in enumerate(self._slots):
            if i < starting:
                slot.rank = first_rank + i
                self._start_episode(i, obs[i], infos[i], row0=0)
            else:
                slot.idle = True
        rllib_env_runner.set_needs_initial_reset(self, False)

    def _compact(self) -> None:
        """Drops the table rows before the first one an ongoing chunk still holds."""
        active = [s for s in self._slots if not s.needs_reset]
        # A continuation without lookback still needs the row of its last STATE_OUT.
        offset = min([s.row0 - (s.t == 0 < s.env_t_started) for s in active] + [self._row])
        for table in self._tables.values() if offset else ():
            table.shift(offset, self._row + 1)
        for slot in active:
            slot.row0 -= offset
        self._row -= offset
        self._compact_at = max(256, 2 * self._row)

    def _new_shell(self, i: int) -> MultiAgentEpisode:
        obs_spaces, act_spaces = self._spaces[i]
        episode = MultiAgentEpisode(observation_space=obs_spaces, action_space=act_spaces,
                                    agent_to_module_mapping_fn=self.config.policy_mapping_fn)
        self._episode_callback("on_episode_created", i, episode)
        return episode

    def _start_episode(self, i: int, obs: Dict, infos: Dict, row0: int) -> None:
        slot, width = self._slots[i], len(self._agent_index)
        by_module: Dict[Any, List] = {}
        for aid in agent_order(obs):  # the row order of the package's env-to-module pipeline
            by_module.setdefault(slot.shell.module_for(aid), []).append(aid)
        slot.groups = tuple((mid, tuple(aids), [i * width + self._agent_index[a] for a in aids])
                            for mid, aids in by_module.items())
        for mid in by_module:
            if mid not in self._tables:
                self._tables[mid] = _Table(self.num_envs * width)
        slot.needs_reset, slot.row0, slot.obs, slot.order = False, row0, obs, tuple(obs)
        slot.rewards, slot.infos, slot.seq_nos = [], [infos], []
        if self._callback_needed["on_episode_start"]:
            slot.shell.add_env_reset(observations=obs, infos=infos)
            self._episode_callback("on_episode_start", i, slot.shell)

    def _step(self, requests: List[Optional[Dict]]) -> Optional[List[tuple]]:
        """Resets (request None), steps (an action dict) or leaves alone (``IDLE``: its
        result is None) each sub-env; None if one failed and the envs were recreated."""
        t0 = time.perf_counter()
        try:
            results = step_sub_envs(self.env, requests)
        except Exception as e:
            self.metrics.log_value(NUM_ENV_STEP_FAILURES_LIFETIME, 1, reduce="lifetime_sum")
            restart = self.config.restart_failed_sub_environments
            if not (restart and isinstance(e, StepFailedRecreateEnvError)):
                logger.exception("LeanMultiAgentEnvRunner: environment step failed (%s): %s",
                                 "recreating all envs" if restart else "not restarting", e)
            if not restart:
                # The env's own message (e.g. EnvOutputError's agent, key and step) must
                # reach the user, not only the chained traceback.
                raise RuntimeError(f"Environment step failed: {e}") from e
            self.make_env()
            return None
        self._env_time += time.perf_counter() - t0
        self._env_calls += 1
        return results

    def _is_done(self, i: int, slot: _Slot, terms: Dict, truncs: Dict) -> bool:
        agents = slot.order
        # Most steps end nothing: one C-level pass over the flags each.
        if not (any(terms.values()) or any(truncs.values())) and len(slot.obs) == len(agents):
            return False
        term, trunc = bool(terms.get("__all__")), bool(truncs.get("__all__"))
        flagged = [] if term or trunc else [a for a in agents if terms.get(a) or truncs.get(a)]
        if len(slot.obs) != len(agents) or 0 < len(flagged) < len(agents):
            self._unsupported_env(f"env {i} returned observations for {sorted(slot.obs)} and "
                                  f"ended agents {flagged} of {sorted(agents)} before '__all__'")
        if not (term or trunc or flagged):
            return False
        if flagged:  # all agents done without "__all__"
            term = any(terms.get(a) for a in agents)
            trunc = not term
        trunc = trunc and not term
        slot.flags = tuple({**{a: bool(d.get(a)) or flag for a in agents}, "__all__": flag}
                           for d, flag in ((terms, term), (truncs, trunc)))
        return True

    def _facts(self, module_id: Any) -> Tuple:
        """(module, stateful, initial state (numpy), its leaves, device), cached."""
        module = self.module[module_id]
        facts = self._module_facts.get(module_id)
        if facts is None or facts[0] is not module:
            stateful = module.is_stateful()
            init = convert_to_numpy(module.get_initial_state()) if stateful else None
            # The runner's modules only act: in eval mode, TorchRLModule's forward passes
            # skip their train() walk over all submodules after each call.
            module.eval()
            param = next(module.parameters(), None)
            facts = self._module_facts[module_id] = (
                module, stateful, init, _leaves(init) if stateful else [],
                param.device if param is not None else torch.device("cpu"))
        return facts

    def _act(self, acting: List[int], explore: bool, random_actions: bool, t: int) -> Dict[int, Dict]:
        """Stores the acting envs' observations, computes their actions (one forward pass
        per module), stores them with the module outputs; returns the env actions."""
        slots, row = self._slots, self._row
        seq_no = rllib_env_runner.weights_seq_no(self)
        layout: Dict[Any, Tuple[List, List]] = {}  # module -> rows' (env, agent), columns
        for i in acting:
            slots[i].seq_nos.append(seq_no)
            for mid, aids, cols in slots[i].groups:
                keys, idx = layout.setdefault(mid, ([], []))
                keys.extend((i, a) for a in aids)
                idx.extend(cols)
        layout = {mid: (keys, np.array(idx)) for mid, (keys, idx) in layout.items()}
        env_actions: Dict[int, Dict] = {i: {} for i in acting}
        batches = {}
        for mid, (keys, idx) in layout.items():
            obs = [slots[i].obs[a] for i, a in keys]
            obs_leaves = _stack(obs)
            self._tables[mid].put(Columns.OBS, row, idx, obs[0], obs_leaves)
            if random_actions:  # as the stock runner: the env's spaces, no module outputs
                acts = [self.env.envs[i].unwrapped.get_action_space(a).sample() for i, a in keys]
                self._tables[mid].put(Columns.ACTIONS, row, idx, acts[0], _stack(acts))
                for (i, a), act in zip(keys, acts):
                    env_actions[i][a] = act
            else:
                batches[mid] = self._module_input(mid, keys, idx, obs[0], obs_leaves)
        if random_actions:
            return env_actions
        t0 = time.perf_counter()
        with torch.inference_mode():
            outs = (self.module.forward_exploration(batches, t=t) if explore
                    else self.module.forward_inference(batches))
            self._infer_time += time.perf_counter() - t0
            self._get_actions(rl_module=self.module, batch=outs, explore=explore,
                              episodes=[slots[i].shell for i in acting])
        outs = convert_to_numpy(outs)  # as TensorToNumpy (GPU-safe, 64 -> 32 bit)
        for mid, (keys, idx) in layout.items():
            stateful = self._facts(mid)[1]
            for col, value in outs[mid].items():
                if col == Columns.ACTIONS_FOR_ENV:
                    continue
                leaves = _leaves(value)
                if stateful and col != Columns.STATE_OUT:  # as RemoveSingleTsTimeRankFromBatch
                    leaves = [x[:, 0] for x in leaves]
                self._tables[mid].put(col, row, idx, value, leaves)
                if col == Columns.ACTIONS:
                    self._to_envs(keys, value, leaves, env_actions)
        return env_actions

    def _module_input(self, mid: Any, keys: List, idx: np.ndarray, template: Any,
                      obs: List[np.ndarray]) -> Dict:
        """The batch the default env-to-module pipeline builds for these rows."""
        _, stateful, init, init_leaves, device = self._facts(mid)
        if not stateful:
            return convert_to_torch_tensor({Columns.OBS: _unflatten(template, obs)}, device=device)
        # A time axis (AddTimeDimToBatchAndZeroPad) and each agent's last STATE_OUT, or the
        # initial state in a new episode (AddStatesFromEpisodesToBatch; across calls the
        # stock runner's env-to-module batch, cached before the cut, carries the state).
        fresh = np.array([self._slots[i].t == 0 == self._slots[i].env_t_started for i, _ in keys])
        last = self._tables[mid].cols.get(Columns.STATE_OUT)
        if last is None or fresh.all():
            state = [np.repeat(x0[None], len(keys), axis=0) for x0 in init_leaves]
        else:
            state = [buf[self._row - 1, idx] for buf in last[1]]
            for x, x0 in zip(state, init_leaves):
                x[fresh] = x0
        batch = {Columns.OBS: _unflatten(template, [x[:, None] for x in obs]),
                 Columns.STATE_IN: _unflatten(init, state)}
        return convert_to_torch_tensor(batch, device=device)

    def _to_envs(self, keys: List, template: Any, leaves: List[np.ndarray],
                 env_actions: Dict[int, Dict]) -> None:
        """Per-env action dicts, unsquashed or clipped as NormalizeAndClipActions does
        (on the whole batch where all its agents share one action space)."""
        cfg = self.config
        fn = unsquash_action if cfg.normalize_actions else clip_action
        classes = {self._space_class[a] for _, a in keys}
        per_row = (cfg.normalize_actions or cfg.clip_actions) and len(classes) > 1
        if (cfg.normalize_actions or cfg.clip_actions) and not per_row:
            leaves = _leaves(fn(_unflatten(template, leaves), self._act_structs[classes.pop()]))
        for (i, a), act in zip(keys, _per_row(template, leaves)):
            env_actions[i][a] = fn(act, self._act_structs[a]) if per_row else act

    def _build_chunk(self, i: int, final: bool) -> MultiAgentEpisode:
        """The slot's chunk as a numpy'ed ``MultiAgentEpisode``; after an ongoing one
        (``final=False``) the slot continues the episode.

        Each agent's ``SingleAgentEpisode`` is built by its constructor from finalized
        buffers of the table's columns and put into an empty ``MultiAgentEpisode``:
        the same episode as ``MultiAgentEpisode(...)`` from per-step dicts followed by
        ``to_numpy()``, without that path's cost (it regroups every step's dicts per agent
        in Python and stacks them again: 10-14% of this runner's sampling rate)."""
        slot = self._slots[i]
        t, lookback, row0, start = slot.t, slot.lookback, slot.row0, slot.env_t_started
        steps, obs_rows = slice(row0, row0 + t), slice(row0, row0 + t + 1)
        terms, truncs = slot.flags if final else ({}, {})
        modules = {a: mid for mid, aids, _ in slot.groups for a in aids}
        episode = MultiAgentEpisode(
            id_=slot.shell.id_, observation_space=slot.shell.observation_space,
            action_space=slot.shell.action_space, terminateds=terms.get("__all__", False),
            truncateds=truncs.get("__all__", False), len_lookback_buffer=lookback,
            env_t_started=start, agent_t_started={a: start for a in slot.order},
            agent_module_ids=modules, agent_to_module_mapping_fn=self.config.policy_mapping_fn)
        # The constructor counts env steps from its rewards (none here).
        episode.env_t = start + t - lookback
        sa_ids = slot.sa_ids or {}
        seq_nos = batch(slot.seq_nos)  # the same for all agents: stacked once
        for mid, aids, cols in slot.groups:
            table = self._tables[mid]
            # The pending observation was never batched: copy it in.
            table.put(Columns.OBS, row0 + t, cols, slot.obs[aids[0]], _stack([slot.obs[a] for a in aids]))
            names = [c for c in table.cols if c not in (Columns.OBS, Columns.ACTIONS)]
            for a, c in zip(aids, cols):
                extras = {x: table.column(x, steps, c, lookback) for x in names}
                if names:  # as the stock runner: the weights version with the module outputs
                    extras[WEIGHTS_SEQ_NO] = InfiniteLookbackBuffer(seq_nos.copy(), lookback)
                episode.agent_episodes[a] = SingleAgentEpisode(
                    id_=sa_ids.get(a), agent_id=a, module_id=mid, multi_agent_episode_id=episode.id_,
                    observations=table.column(Columns.OBS, obs_rows, c, lookback),
                    observation_space=episode.observation_space.get(a),
                    infos=InfiniteLookbackBuffer([inf.get(a, {}) for inf in slot.infos], lookback),
                    actions=table.column(Columns.ACTIONS, steps, c, lookback),
                    action_space=episode.action_space.get(a),
                    # An array, not a buffer: the constructor adds the rewards' space.
                    rewards=batch([r[a] for r in slot.rewards]),
                    extra_model_outputs=extras or None, terminated=bool(terms.get(a)),
                    truncated=bool(truncs.get(a)), t_started=start, len_lookback_buffer=lookback)
                episode.env_t_to_agent_t[a] = InfiniteLookbackBuffer(
                    list(range(start - lookback, start - lookback + t + 1)), lookback)
        # In the env's agent order, as the stock runner's episodes.
        episode.agent_episodes = {a: episode.agent_episodes[a] for a in slot.order}
        episode.custom_data.update(slot.custom_data)
        if final:
            self._episode_callback("on_episode_end", i, episode)
        if not final:  # continue as the stock runner's episode.cut(episode_lookback_horizon)
            keep = min(int(self.config.episode_lookback_horizon), t)
            slot.rewards, slot.infos = slot.rewards[t - keep:], slot.infos[t - keep:]
            slot.seq_nos = slot.seq_nos[t - keep:]
            slot.env_t_started += t - lookback
            slot.row0 += t - keep
            slot.t = slot.lookback = keep
            slot.sa_ids = episode.agent_episode_ids
            slot.custom_data = copy.deepcopy(slot.custom_data)
        return episode

    def _episode_callback(self, which: str, env_index: int, episode: MultiAgentEpisode) -> None:
        if not self._callback_needed[which]:
            return
        kwargs = dict(episode=episode, env_runner=self, metrics_logger=self.metrics,
                      env=self.env.unwrapped, rl_module=self.module, env_index=env_index)
        if which == "on_episode_end":
            kwargs["prev_episode_chunks"] = rllib_env_runner.ongoing_episodes_for_metrics(self)[episode.id_]
        make_callback(which, callbacks_objects=rllib_env_runner.callbacks(self),
                      callbacks_functions=getattr(self.config, f"callbacks_{which}"), kwargs=kwargs)

    def _flush_counts(self, slot: _Slot) -> None:
        agents, modules = self._counts
        for mid, aids, _ in slot.groups if slot.steps else ():
            modules[mid] += slot.steps * len(aids)
            agents.update({a: slot.steps for a in aids})
        slot.steps = 0

    def _log_metrics(self, env_steps: int, num_episodes: int) -> None:
        """The stock runner's sampling metrics, logged once per call."""
        rllib_env_runner.log_sampled_env_steps(self, env_steps, self._env_calls)
        m = self.metrics
        if env_steps:
            m.log_value(NUM_ENV_STEPS_SAMPLED, env_steps, reduce="sum")
            m.log_value(NUM_ENV_STEPS_SAMPLED_LIFETIME, env_steps, reduce="lifetime_sum",
                        with_throughput=True)
        if self._env_calls:
            m.log_value(ENV_STEP_TIMER, self._env_time / self._env_calls, reduce="ema")
            m.log_value(RLMODULE_INFERENCE_TIMER, self._infer_time / self._env_calls, reduce="ema")
        if num_episodes:
            m.log_value(NUM_EPISODES, num_episodes, reduce="sum")
            m.log_value(NUM_EPISODES_LIFETIME, num_episodes, reduce="lifetime_sum")
        agents, modules = self._counts
        for (key, lifetime_key), counts in (
                ((NUM_AGENT_STEPS_SAMPLED, NUM_AGENT_STEPS_SAMPLED_LIFETIME), {str(a): k for a, k in agents.items()}),
                ((NUM_MODULE_STEPS_SAMPLED, NUM_MODULE_STEPS_SAMPLED_LIFETIME), modules)):
            for name, k in counts.items():
                m.log_value((key, name), k, reduce="sum")
                m.log_value((lifetime_key, name), k, reduce="lifetime_sum")

    def _unsupported_env(self, what: str) -> None:
        raise NotImplementedError(
            "LeanMultiAgentEnvRunner needs simultaneous-move envs in which every agent acts "
            f"at every step until '__all__' ends the episode, but {what}. Use the stock "
            "runner: MAPPGConfig().training(use_lean_env_runner=False) (or "
            "config.env_runners(env_runner_cls=MultiAgentEnvRunner)).")
