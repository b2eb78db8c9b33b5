"""A replay buffer of joint multi-agent transitions for MADDPG.

Why not RLlib's ``MultiAgentEpisodeReplayBuffer``: MADDPG's centralised critic
Q_i(s, a_1..a_n) needs every agent's action *at the same env step* in one sample,
and RLlib 2.61's multi-agent episode buffer samples each module's agent steps
independently (its ``replay_mode="independent"``; nothing else is implemented), so
a sampled row of one agent has no aligned rows of the others. This buffer stores
one row per env step with all agents' data side by side.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Sequence

import gymnasium as gym
import numpy as np


def episodes_to_joint_transitions(
    episodes: Sequence[Any], agent_ids: Sequence[str]
) -> Dict[str, Any]:
    """One row per env step of each (chunk of an) episode, all agents side by side.

    Every agent must act at every step (MPE, MaMuJoCo); the global state is
    ``obs["state"]`` of the first agent (the adapters give every agent the same).
    ``terminated`` is 1 only at a real terminal step; a time-limit truncation, or
    the end of a chunk whose episode goes on in the next sample, bootstraps from
    the next observation (each chunk holds it: observations are one longer than
    actions).

    Returns ``{"obs": [per agent [N, o_i]], "next_obs": [...], "actions": [per agent
    [N] int64 or [N, a_i] float32], "state": [N, s], "next_state": [N, s],
    "reward": [N] (the team reward: the mean over agents), "terminated": [N]}``.
    """
    rows: Dict[str, List[Any]] = {"state": [], "next_state": [], "reward": [], "terminated": []}
    obs: List[List[np.ndarray]] = [[] for _ in agent_ids]
    next_obs: List[List[np.ndarray]] = [[] for _ in agent_ids]
    actions: List[List[np.ndarray]] = [[] for _ in agent_ids]
    for episode in episodes:
        agent_eps = [episode.agent_episodes.get(aid) for aid in agent_ids]
        if any(ep is None for ep in agent_eps):
            missing = [aid for aid, ep in zip(agent_ids, agent_eps) if ep is None]
            raise ValueError(
                f"MADDPG needs every agent in every episode; agents {missing} are missing "
                f"from an episode of agents {sorted(episode.agent_episodes)}."
            )
        lengths = {len(ep) for ep in agent_eps}
        if len(lengths) != 1:
            raise ValueError(
                "MADDPG needs every agent to act at every env step (the critic takes the "
                f"joint action); an episode has agent step counts {sorted(lengths)}."
            )
        (n,) = lengths
        if n == 0:
            continue
        rewards = np.zeros(n, np.float64)
        for i, ep in enumerate(agent_eps):
            o = ep.get_observations(slice(0, n + 1))
            local = np.asarray(o["obs"], np.float32)
            obs[i].append(local[:-1])
            next_obs[i].append(local[1:])
            actions[i].append(np.asarray(ep.get_actions(slice(0, n))))
            rewards += np.asarray(ep.get_rewards(slice(0, n)), np.float64)
            if i == 0:
                state = np.asarray(o["state"], np.float32)
                rows["state"].append(state[:-1])
                rows["next_state"].append(state[1:])
        rows["reward"].append((rewards / len(agent_eps)).astype(np.float32))
        term = np.zeros(n, np.float32)
        if agent_eps[0].is_terminated:
            term[-1] = 1.0
        rows["terminated"].append(term)
    out: Dict[str, Any] = {k: np.concatenate(v) if v else np.zeros((0,), np.float32)
                           for k, v in rows.items()}
    out["obs"] = [np.concatenate(x) for x in obs] if rows["reward"] else []
    out["next_obs"] = [np.concatenate(x) for x in next_obs] if rows["reward"] else []
    out["actions"] = [np.concatenate(x) for x in actions] if rows["reward"] else []
    return out


class JointTransitionBuffer:
    """FIFO ring buffer of joint transitions with uniform sampling.

    Args:
        capacity: Most joint transitions (env steps) kept; the oldest go first.
        seed: Seed of the sampling RNG (None: fresh entropy).

    Storage is allocated at the first :meth:`add` from the rows' shapes and
    dtypes. :meth:`get_state` / :meth:`set_state` round-trip the contents, the
    insertion point and the sampling RNG.
    """

    def __init__(self, capacity: int, seed: Optional[int] = None):
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be an int >= 1, got {capacity!r}.")
        self.capacity = int(capacity)
        self._rng = np.random.default_rng(seed)
        self._store: Optional[Dict[str, Any]] = None
        self._next = 0
        self._size = 0
        self.num_added = 0

    def __len__(self) -> int:
        return self._size

    @staticmethod
    def _flat(rows: Mapping[str, Any]) -> Dict[str, np.ndarray]:
        flat = {}
        for key, value in rows.items():
            if isinstance(value, list):
                for i, arr in enumerate(value):
                    flat[f"{key}/{i}"] = np.asarray(arr)
            else:
                flat[key] = np.asarray(value)
        return flat

    @staticmethod
    def _nest(flat: Mapping[str, np.ndarray]) -> Dict[str, Any]:
        out: Dict[str, Any] = {}
        lists: Dict[str, Dict[int, np.ndarray]] = {}
        for key, value in flat.items():
            if "/" in key:
                name, i = key.split("/")
                lists.setdefault(name, {})[int(i)] = value
            else:
                out[key] = value
        for name, items in lists.items():
            out[name] = [items[i] for i in sorted(items)]
        return out

    def add(self, rows: Mapping[str, Any]) -> None:
        """Appends rows from :func:`episodes_to_joint_transitions`."""
        flat = self._flat(rows)
        n = len(flat["reward"])
        if n == 0:
            return
        if self._store is None:
            self._store = {k: np.zeros((self.capacity,) + v.shape[1:], v.dtype)
                           for k, v in flat.items()}
        if set(flat) != set(self._store):
            raise ValueError(f"Rows with columns {sorted(flat)} do not match the buffer's "
                             f"{sorted(self._store)}.")
        if n > self.capacity:  # only the newest rows fit
            flat = {k: v[-self.capacity:] for k, v in flat.items()}
            n = self.capacity
        idx = (self._next + np.arange(n)) % self.capacity
        for key, value in flat.items():
            self._store[key][idx] = value
        self._next = int((self._next + n) % self.capacity)
        self._size = min(self.capacity, self._size + n)
        self.num_added += n

    def sample(self, batch_size: int) -> Dict[str, Any]:
        """``batch_size`` rows drawn uniformly with replacement, nested as added."""
        if self._size == 0:
            raise ValueError("Cannot sample from an empty replay buffer.")
        idx = self._rng.integers(0, self._size, size=int(batch_size))
        return self._nest({k: v[idx] for k, v in self._store.items()})

    def get_state(self) -> Dict[str, Any]:
        """Contents (the filled part only), insertion point and RNG state."""
        data = None if self._store is None else {k: v[:self._size].copy()
                                                 for k, v in self._store.items()}
        return {"capacity": self.capacity, "data": data, "next": self._next,
                "size": self._size, "num_added": self.num_added,
                "rng": self._rng.bit_generator.state}

    def set_state(self, state: Mapping[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"The checkpoint's replay buffer holds up to {state['capacity']} transitions "
                f"but this config's replay_buffer_capacity is {self.capacity}; restore with "
                "the same capacity."
            )
        self._store = None
        self._next, self._size = int(state["next"]), int(state["size"])
        self.num_added = int(state["num_added"])
        if state["data"] is not None:
            self._store = {k: np.zeros((self.capacity,) + v.shape[1:], v.dtype)
                           for k, v in state["data"].items()}
            for k, v in state["data"].items():
                self._store[k][:self._size] = v
        self._rng.bit_generator.state = state["rng"]


def action_dim(space: gym.Space) -> int:
    """Width of an agent's action in the critic's joint action (one-hot for Discrete)."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.n)
    return int(np.prod(space.shape))
