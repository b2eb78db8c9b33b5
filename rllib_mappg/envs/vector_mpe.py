"""A vectorised MPE in numpy: B copies of an MPE scenario stepped with array operations.

Why: mpe2 steps every entity and every agent pair in Python (``World.step`` loops
over entity pairs for collisions, ``observation`` loops over entities per agent),
so its cost grows with N^2 and, on Spread-8, the env alone caps training at a few
hundred env steps/s on 2 cores. This module holds the state of B independent
worlds in arrays of shape [B, entities, 2] and steps all of them at once.

What it reproduces, operation for operation in float64 (so that observations,
states and rewards equal mpe2's; tests/envs/test_vector_mpe.py checks them step by
step against the package's ``mpe`` env):

- the discrete action mapping of ``SimpleEnv._set_action`` (index 1/2: -x/+x,
  3/4: -y/+y, sensitivity 5; a movable agent that also speaks decodes
  ``move = a % 5``, ``say = a // 5``; a speaker that cannot move says ``a``);
- ``World.apply_environment_force``: soft contacts between colliding entities
  (contact margin 1e-3, force 100), summed per entity in entity order, which is
  the order mpe2's pair loop adds them in;
- integration: ``variant="original"`` damps, adds force * dt, then moves (the
  original MPE's order, as ``rllib_mappg.envs.mpe`` restores it); ``"mpe2"`` moves
  with the old velocity first; damping 0.25, dt 0.1, mass 1; none of the three
  scenarios sets a max speed or action/communication noise;
- communication: a speaking agent's state ``c`` is the one-hot of its message,
  a silent agent's is zeros;
- resets: the same random draws, in the same order, from the same generator as
  mpe2's ``reset_world`` (``gymnasium.utils.seeding.np_random(seed)``), so a
  sub-env reset with seed s starts from the layout mpe2 starts from with seed s;
  the original Spread and Reference landmark spawn range (x 0.8);
- per-agent rewards as mpe2 returns them (``local_ratio`` mix for Spread and
  Reference); the team reward is made from them by the env adapter, as for mpe2.

Scenarios: ``simple_spread_v3`` (any N >= 2), ``simple_speaker_listener_v4``,
``simple_reference_v3``. Truncation at ``max_cycles``; these scenarios never
terminate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

__all__ = ["VectorMPEWorld", "VectorMPEParallel", "VECTOR_MPE_SCENARIOS", "mpe_action_indices",
           "factored_action_spaces"]

VECTOR_MPE_SCENARIOS = ("simple_spread_v3", "simple_speaker_listener_v4", "simple_reference_v3")

_DT = 0.1
_DAMPING = 0.25
_CONTACT_FORCE = 1e2
_CONTACT_MARGIN = 1e-3
_SENSITIVITY = 5.0
_N_MOVES = 5  # no-op, -x, +x, -y, +y

# Landmark colours of mpe2's scenarios (what goal colours in observations are).
_SL_LANDMARK_COLORS = np.array([[0.65, 0.15, 0.15], [0.15, 0.65, 0.15], [0.15, 0.15, 0.65]])
_REF_LANDMARK_COLORS = np.array([[0.75, 0.25, 0.25], [0.25, 0.75, 0.25], [0.25, 0.25, 0.75]])


class VectorMPEWorld:
    """State and dynamics of ``num_envs`` independent copies of one MPE scenario.

    Arrays (float64 unless said otherwise; agents come first among entities, then
    landmarks, as in mpe2's ``world.entities``):
        pos [B, E, 2], vel [B, E, 2]: entity positions and velocities.
        comm [B, n_agents, dim_c]: every agent's communication state ``c``.
        goal [B, n_goals] (int64): goal landmark index per goal-holding agent
            (Speaker-Listener: the speaker's; Reference: each agent's ``goal_b``).
        t [B] (int64): env steps since the sub-env's last reset.

    Args:
        scenario: one of :data:`VECTOR_MPE_SCENARIOS`.
        num_envs: B, the number of independent sub-envs (>= 1).
        N: agents (= landmarks) of Spread; ignored elsewhere (2 agents).
        max_cycles: episode length in env steps (truncation).
        variant: "original" (the on-policy MPE's physics order and landmark spawn
            range) or "mpe2" (mpe2 as it is).
        local_ratio: Spread/Reference per-agent reward mix, as mpe2's
            ``local_ratio`` (None: no mix, each agent's own reward).
    """

    def __init__(self, scenario: str, num_envs: int, *, N: int = 3, max_cycles: int = 25,
                 variant: str = "original", local_ratio: float | None = None) -> None:
        if scenario not in VECTOR_MPE_SCENARIOS:
            raise ValueError(f"Unknown MPE scenario {scenario!r}. Valid scenarios: {list(VECTOR_MPE_SCENARIOS)}.")
        if variant not in ("original", "mpe2"):
            raise ValueError(f"Unknown MPE variant {variant!r}. Valid variants: ['original', 'mpe2'].")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}.")
        self.scenario = scenario
        self.num_envs = B = int(num_envs)
        self.max_cycles = int(max_cycles)
        self.variant = variant
        self.local_ratio = local_ratio
        self._original = variant == "original"
        if scenario == "simple_spread_v3":
            n = int(N)
            self.agents = [f"agent_{i}" for i in range(n)]
            self.n_landmarks = n
            self.dim_c = 2
            self.movable = np.ones(n, bool)
            self.silent = np.ones(n, bool)
            self.collide = np.ones(n, bool)  # landmarks never collide in Spread
            self.size = np.full(n, 0.15)
            self.landmark_scale = 0.8 if self._original else None
            self.n_goals = 0
        elif scenario == "simple_speaker_listener_v4":
            self.agents = ["speaker_0", "listener_0"]
            self.n_landmarks = 3
            self.dim_c = 3
            self.movable = np.array([False, True])
            self.silent = np.array([False, True])
            self.collide = np.zeros(2, bool)
            self.size = np.full(2, 0.075)
            self.landmark_scale = None
            self.n_goals = 1
        else:
            self.agents = ["agent_0", "agent_1"]
            self.n_landmarks = 3
            self.dim_c = 10
            self.movable = np.ones(2, bool)
            self.silent = np.zeros(2, bool)
            self.collide = np.zeros(2, bool)
            self.size = np.full(2, 0.05)
            self.landmark_scale = 0.8 if self._original else None
            self.n_goals = 2
        self.n_agents = na = len(self.agents)
        self.n_entities = na + self.n_landmarks
        # Pairs of colliding agents (i < j), and each agent's contact partners in
        # entity order: the order mpe2's pair loop adds contact forces to an entity.
        colliders = np.flatnonzero(self.collide)
        self._colliders = colliders
        self._dist_min = self.size[:, None] + self.size[None, :]
        self.action_spaces = {a: gym.spaces.Discrete(self._n_actions(i)) for i, a in enumerate(self.agents)}
        self._n_actions_row = np.array([self._n_actions(i) for i in range(na)])
        self.obs_dims = [self._obs_dim(i) for i in range(na)]
        self.observation_spaces = {
            a: gym.spaces.Box(-np.float32(np.inf), np.float32(np.inf), (d,), np.float32)
            for a, d in zip(self.agents, self.obs_dims)
        }
        self.state_dim = int(sum(self.obs_dims))
        self.state_space = gym.spaces.Box(-np.float32(np.inf), np.float32(np.inf), (self.state_dim,), np.float32)

        E = self.n_entities
        self.pos = np.zeros((B, E, 2))
        self.vel = np.zeros((B, E, 2))
        self.comm = np.zeros((B, na, self.dim_c))
        self.goal = np.zeros((B, self.n_goals), np.int64)
        self.t = np.zeros(B, np.int64)
        # One generator per sub-env, seeded like mpe2's (fresh entropy until a seed).
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(B)]
        # Discrete move index -> force direction (times the sensitivity).
        self._move_table = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]) * _SENSITIVITY
        self._eye_c = np.eye(self.dim_c)
        # Every agent's other agents, in index order (Spread's observation layout).
        self._others = np.array([[j for j in range(na) if j != i] for i in range(na)], np.int64).reshape(na, na - 1)

    # ---------------------------------------------------------------- layout
    def _n_actions(self, i: int) -> int:
        n = _N_MOVES if self.movable[i] else 1
        if not self.silent[i]:
            n *= self.dim_c
        return n

    def _obs_dim(self, i: int) -> int:
        L, na = self.n_landmarks, self.n_agents
        if self.scenario == "simple_spread_v3":
            return 4 + 2 * L + 2 * (na - 1) + self.dim_c * (na - 1)
        if self.scenario == "simple_speaker_listener_v4":
            return 3 if i == 0 else 2 + 2 * L + self.dim_c
        return 2 + 2 * L + 3 + self.dim_c

    # ----------------------------------------------------------------- reset
    def seed(self, index: int, seed: int | None) -> None:
        """Give sub-env ``index`` a new generator, as mpe2's ``reset(seed=...)`` does."""
        self.rngs[index] = seeding.np_random(seed)[0]

    def reset(self, indices: Sequence[int] | np.ndarray, seeds: Sequence[int | None] | None = None) -> None:
        """Reset the sub-envs ``indices``; ``seeds[k]`` (if not None) reseeds ``indices[k]`` first.

        Each sub-env draws its layout from its own generator, with the calls of the
        scenario's mpe2 ``reset_world`` in their order.
        """
        na, L = self.n_agents, self.n_landmarks
        for k, b in enumerate(indices):
            if seeds is not None and seeds[k] is not None:
                self.seed(b, seeds[k])
            rng = self.rngs[b]
            if self.n_goals:
                for g in range(self.n_goals):
                    self.goal[b, g] = int(rng.integers(L))
            # mpe2 draws uniform(-1, 1, 2) per agent, then per landmark: one call
            # of the joint size consumes the same doubles in the same order.
            self.pos[b, :na] = rng.uniform(-1, +1, (na, 2))
            lm = rng.uniform(-1, +1, (L, 2))
            self.pos[b, na:] = lm * self.landmark_scale if self.landmark_scale is not None else lm
        idx = np.asarray(indices, dtype=np.int64)
        self.vel[idx] = 0.0
        self.comm[idx] = 0.0
        self.t[idx] = 0

    # ------------------------------------------------------------------ step
    def step(self, indices: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Advance the sub-envs ``indices`` (distinct) by one step with ``actions``
        [len(indices), n_agents] (action indices, as mpe2's Discrete spaces).

        Returns the per-agent rewards as mpe2 gives them, [len(indices), n_agents].
        """
        idx = np.asarray(indices, dtype=np.int64)
        acts = np.asarray(actions, dtype=np.int64).reshape(len(idx), self.n_agents)
        if len(acts) and ((acts < 0).any() or (acts >= self._n_actions_row).any()):
            raise ValueError(f"Actions outside the agents' Discrete spaces {self._n_actions_row.tolist()}: "
                             f"{acts.tolist()}.")
        na = self.n_agents
        pos = self.pos[idx]
        vel = self.vel[idx]

        # mpe2's decoding: a movable agent moves by a % 5 and says a // 5 (when it
        # speaks); an agent that cannot move says a.
        moves = np.where(self.movable, acts % _N_MOVES, 0)
        says = np.where(self.movable, acts // _N_MOVES, acts)
        # Force of each agent's action (mpe2: u = action force + noise 0.0).
        force = self._move_table[moves]  # move 0 (no-op) for agents that cannot move
        # Soft contacts, added per agent in the order of the other entity.
        cols = self._colliders
        if len(cols) > 1:
            p = pos[:, cols]
            movable_j = self.movable[cols]
            for k_pos, k in enumerate(cols):
                delta = p - p[:, k_pos:k_pos + 1]  # p_j - p_k for every j
                dist = np.sqrt(delta[..., 0] * delta[..., 0] + delta[..., 1] * delta[..., 1])
                dist_min = self._dist_min[cols, k]
                with np.errstate(divide="ignore", invalid="ignore"):
                    pen = np.logaddexp(0, -(dist - dist_min) / _CONTACT_MARGIN) * _CONTACT_MARGIN
                    f = _CONTACT_FORCE * delta / dist[..., None] * pen[..., None]
                f[:, k_pos] = 0.0  # no contact with itself
                force[:, cols[movable_j]] = force[:, cols[movable_j]] + f[:, movable_j]
        # Integration of the movable agents (landmarks never move).
        mv = self.movable
        v = vel[:, :na][:, mv]
        x = pos[:, :na][:, mv]
        if self._original:
            v = v * (1 - _DAMPING)
            v = v + (force[:, mv] / 1.0) * _DT
            x = x + v * _DT
        else:
            x = x + v * _DT
            v = v * (1 - _DAMPING)
            v = v + (force[:, mv] / 1.0) * _DT
        agent_cols = np.flatnonzero(mv)
        pos[:, agent_cols] = x
        vel[:, agent_cols] = v
        self.pos[idx] = pos
        self.vel[idx] = vel
        # Communication state after the step.
        comm = self._eye_c[says]
        comm[:, self.silent] = 0.0
        self.comm[idx] = comm
        self.t[idx] += 1
        return self._rewards(pos, self.goal[idx])

    def _rewards(self, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        na = self.n_agents
        B = len(pos)
        if self.scenario == "simple_spread_v3":
            agents = pos[:, :na]
            # dists[b, l, i] = |agent i - landmark l|
            d = agents[:, None, :, :] - pos[:, na:, None, :]
            dists = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
            closest = dists.min(axis=2)
            glob = np.zeros(B)
            for l in range(self.n_landmarks):  # mpe2: rew -= min(dists), landmark by landmark
                glob = glob - closest[:, l]
            dd = agents[:, :, None, :] - agents[:, None, :, :]
            ad = np.sqrt(dd[..., 0] * dd[..., 0] + dd[..., 1] * dd[..., 1])
            hit = ad < self._dist_min[None]
            hit[:, np.arange(na), np.arange(na)] = False
            own = -hit.sum(axis=1).astype(np.float64)
            return self._mix(glob, own)
        if self.scenario == "simple_speaker_listener_v4":
            g = pos[np.arange(B), na + goal[:, 0]]
            d = pos[:, 1] - g
            r = -(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
            return np.repeat(r[:, None], 2, axis=1)
        # Reference: agent i's reward is minus the distance of the other agent to
        # agent i's goal landmark.
        rows = np.arange(B)
        own = np.empty((B, 2))
        for i in range(2):
            d = pos[:, 1 - i] - pos[rows, na + goal[:, i]]
            own[:, i] = -np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
        glob = ((0 + own[:, 0]) + own[:, 1]) / 2
        return self._mix(glob, own)

    def _mix(self, glob: np.ndarray, own: np.ndarray) -> np.ndarray:
        if self.local_ratio is None:
            return own
        return glob[:, None] * (1 - self.local_ratio) + own * self.local_ratio

    # ---------------------------------------------------------- observations
    def observations(self, indices: np.ndarray | None = None) -> list[np.ndarray]:
        """Every agent's observation, float32, one [len(indices), obs_dim_i] array per agent."""
        pos = self.pos if indices is None else self.pos[indices]
        vel = self.vel if indices is None else self.vel[indices]
        comm = self.comm if indices is None else self.comm[indices]
        goal = self.goal if indices is None else self.goal[indices]
        na = self.n_agents
        B = len(pos)
        if self.scenario == "simple_spread_v3":
            agents = pos[:, :na]
            rel_lm = pos[:, None, na:, :] - agents[:, :, None, :]  # [B, i, l, 2]
            rel_ag = agents[:, None, :, :] - agents[:, :, None, :]  # [B, i, j, 2]
            others = self._others
            rel_other = np.take_along_axis(rel_ag, others[None, :, :, None], axis=2)
            comm_other = comm[:, others]  # [B, i, na-1, dim_c]
            full = np.concatenate(
                [vel[:, :na], agents, rel_lm.reshape(B, na, -1), rel_other.reshape(B, na, -1),
                 comm_other.reshape(B, na, -1)], axis=2).astype(np.float32)
            return [full[:, i] for i in range(na)]
        if self.scenario == "simple_speaker_listener_v4":
            speaker = _SL_LANDMARK_COLORS[goal[:, 0]].astype(np.float32)
            rel = pos[:, na:] - pos[:, 1:2]
            listener = np.concatenate([vel[:, 1], rel.reshape(B, -1), comm[:, 0]], axis=1).astype(np.float32)
            return [speaker, listener]
        out = []
        for i in range(2):
            rel = pos[:, na:] - pos[:, i:i + 1]
            out.append(np.concatenate(
                [vel[:, i], rel.reshape(B, -1), _REF_LANDMARK_COLORS[goal[:, i]], comm[:, 1 - i]],
                axis=1).astype(np.float32))
        return out

    # ------------------------------------------------------------ test hooks
    def load_mpe2_state(self, index: int, raw_env) -> None:
        """Copy the world state of an mpe2 raw env (``SimpleEnv``) into sub-env ``index``.

        For equivalence checks: positions, velocities, communication states, goals
        and the step count.
        """
        world = raw_env.world
        for e, entity in enumerate(world.entities):
            self.pos[index, e] = entity.state.p_pos
            self.vel[index, e] = entity.state.p_vel
        for i, agent in enumerate(world.agents):
            self.comm[index, i] = agent.state.c
        landmarks = list(world.landmarks)
        if self.scenario == "simple_speaker_listener_v4":
            self.goal[index, 0] = landmarks.index(world.agents[0].goal_b)
        elif self.scenario == "simple_reference_v3":
            for i in range(2):
                self.goal[index, i] = landmarks.index(world.agents[i].goal_b)
        self.t[index] = int(raw_env.steps)


def factored_action_spaces(n_actions: Mapping[str, int], movable: Sequence[bool],
                           silent: Sequence[bool]) -> dict[str, gym.spaces.MultiDiscrete]:
    """``MultiDiscrete([5 moves, n // 5 words])`` for each agent that both moves and speaks.

    The official MAPPO's MPE (marlbenchmark/on-policy) gives such an agent (Reference's)
    two independent categoricals, where mpe2 gives one Discrete over every (move, word)
    pair; agents that only move or only speak keep their Discrete space.
    """
    return {a: gym.spaces.MultiDiscrete([_N_MOVES, n // _N_MOVES])
            for (a, n), mov, sil in zip(n_actions.items(), movable, silent) if mov and not sil}


def mpe_action_indices(actions: Mapping[str, Any], agents: Sequence[str],
                       n_actions: Mapping[str, int],
                       factored: Mapping[str, gym.spaces.MultiDiscrete] | None = None) -> list[int]:
    """Every agent's discrete action as an int, in ``agents`` order.

    Agents in ``factored`` act with a (move, word) pair in their ``MultiDiscrete([moves,
    words])`` (:func:`factored_action_spaces`), turned into mpe2's index ``move + moves *
    word`` (the decoding of mpe2's ``SimpleEnv._execute_world_step``).

    Raises:
        ValueError: an agent has no action, or its action is outside its action space.
    """
    out = []
    factored = factored or {}
    for agent in agents:
        try:
            act = actions[agent]
        except KeyError:
            raise ValueError(
                f"Missing action for agent {agent!r}; all agents act every step "
                f"(got actions for {sorted(actions)})."
            ) from None
        if agent in factored:
            pair = np.asarray(act).reshape(-1)
            moves, words = (int(n) for n in factored[agent].nvec)
            if pair.size != 2 or not (0 <= pair[0] < moves and 0 <= pair[1] < words):
                raise ValueError(
                    f"Action {act!r} of agent {agent!r} is outside its MultiDiscrete([{moves}, "
                    f"{words}]) (a move and a word: factored_actions is on)."
                )
            act = int(pair[0]) + moves * int(pair[1])
        else:
            act = int(act)
            if not 0 <= act < n_actions[agent]:
                raise ValueError(f"Action {act} of agent {agent!r} is outside Discrete({n_actions[agent]}).")
        out.append(act)
    return out


class VectorMPEParallel:
    """PettingZoo-parallel-API view of sub-env ``index`` of a :class:`VectorMPEWorld`.

    The same interface and transitions as ``rllib_mappg.envs.mpe.MPEParallel`` (its
    mpe2 counterpart): ``reset``/``step`` return per-agent dicts, all agents are
    truncated together at ``max_cycles``, ``state()`` is the concatenation of the
    step's observations. ``step`` either steps this one sub-env, or returns the
    result that a batched step of the whole world staged for it (:meth:`stage`),
    which is how ``VectorMPEEnv`` steps all sub-envs in one call while every
    per-env check of the env adapter still runs.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, world: VectorMPEWorld, index: int, render_mode: str | None = None,
                 factored_actions: bool = False) -> None:
        if not 0 <= int(index) < world.num_envs:
            raise ValueError(f"index {index!r} is outside the world's {world.num_envs} sub-envs.")
        self.world = world
        self.index = int(index)
        self.render_mode = render_mode
        self.possible_agents: list[str] = list(world.agents)
        self.agents: list[str] = []
        self.state_space = world.state_space
        self.n_actions = {a: int(sp.n) for a, sp in world.action_spaces.items()}
        self._factored = (factored_action_spaces(self.n_actions, world.movable, world.silent)
                          if factored_actions else {})
        self._state: np.ndarray | None = None
        self._staged: tuple | None = None

    def observation_space(self, agent: str) -> gym.Space:
        return self.world.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.Space:
        return self._factored.get(agent, self.world.action_spaces[agent])

    def _obs_dict(self, rows: Sequence[np.ndarray], state: np.ndarray) -> dict[str, np.ndarray]:
        self._state = state
        return dict(zip(self.possible_agents, rows))

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._staged = None
        self.world.reset([self.index], [seed])
        rows = [o[0] for o in self.world.observations(np.array([self.index]))]
        self.agents = list(self.possible_agents)
        return self._obs_dict(rows, np.concatenate(rows)), {a: {} for a in self.possible_agents}

    def step_actions(self, actions: Mapping[str, Any]) -> list[int]:
        """The checked action indices of one step, in agent order (see :func:`mpe_action_indices`)."""
        return mpe_action_indices(actions, self.possible_agents, self.n_actions, self._factored)

    def stage(self, rows: Sequence[np.ndarray], state: np.ndarray, rewards: np.ndarray) -> None:
        """Hand this view the outcome of a batched world step (the next ``step`` returns it)."""
        self._staged = (rows, state, rewards)

    def clear_staged(self) -> None:
        """Drop a staged result that no ``step`` consumed."""
        self._staged = None

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("MPE episode is over; call reset() first.")
        staged, self._staged = self._staged, None
        if staged is None:
            acts = self.step_actions(actions)
            idx = np.array([self.index])
            rew = self.world.step(idx, np.array([acts]))[0]
            rows = [o[0] for o in self.world.observations(idx)]
            staged = (rows, np.concatenate(rows), rew)
        rows, state, rew = staged
        agents = self.possible_agents
        over = bool(self.world.t[self.index] >= self.world.max_cycles)
        if over:
            self.agents = []
        return (
            self._obs_dict(rows, state),
            {a: float(r) for a, r in zip(agents, rew)},
            {a: False for a in agents},
            {a: over for a in agents},
            {a: {} for a in agents},
        )

    def state(self) -> np.ndarray:
        return self._state

    def render(self) -> np.ndarray | None:
        """This sub-env's frame as mpe2 draws it (``rllib_mappg.envs.mpe_render``),
        uint8 [700, 700, 3], with ``render_mode="rgb_array"``; None without a mode."""
        if self.render_mode is None:
            return None
        from rllib_mappg.envs.mpe_render import draw_frame, entity_colours, entity_sizes

        w, i = self.world, self.index
        colours = entity_colours(w.scenario, w.n_agents, w.n_landmarks, w.goal[i])
        return draw_frame(w.pos[i], colours, entity_sizes(w.scenario, w.n_agents, w.n_landmarks))

    def close(self) -> None:
        pass

    @property
    def unwrapped(self) -> "VectorMPEParallel":
        return self
