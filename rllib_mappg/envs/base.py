"""Base adapter: PettingZoo parallel env with ``state()`` -> RLlib ``MultiAgentEnv``.

Every agent observes ``{"obs": local observation, "state": global state}`` so the
global state reaches the centralised critic through RLlib's ordinary episode and
batch machinery (no custom connector), and every agent receives the same
cooperative team reward.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

__all__ = ["GlobalStateMultiAgentEnv", "COMMON_CONFIG_DEFAULTS", "check_config_keys"]

# env_config keys understood by every adapter, with their defaults.
COMMON_CONFIG_DEFAULTS: dict[str, Any] = {
    "pad_observations": False,
    "agent_id_in_obs": False,
    "time_in_state": False,
}


def check_config_keys(env_config: Mapping[str, Any], valid: Mapping[str, Any], env_name: str) -> dict:
    """Return ``valid`` (the defaults) updated with ``env_config``.

    Raises:
        ValueError: ``env_config`` holds a key that is not in ``valid``; the message
            lists the valid keys, because a misspelt key silently falling back to its
            default is the most expensive kind of config bug in RL experiments.
    """
    # RLlib hands over an EnvContext (a dict subclass with extra attributes);
    # only its items matter here.
    cfg = dict(env_config or {})
    unknown = sorted(set(cfg) - set(valid))
    if unknown:
        raise ValueError(
            f"Unknown env_config key(s) for {env_name!r}: {unknown}. "
            f"Valid keys: {sorted(valid)}."
        )
    out = dict(valid)
    out.update(cfg)
    return out


def _as_bool(value: Any, key: str) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"env_config[{key!r}] must be a bool, got {value!r}.")


class GlobalStateMultiAgentEnv(MultiAgentEnv):
    """Cooperative RLlib ``MultiAgentEnv`` around a PettingZoo parallel env with ``state()``.

    Observations: every agent's observation space is
    ``Dict({"obs": Box(float32, (d_i,)), "state": Box(float32, (d_s,))})``.
    ``"obs"`` is the agent's local observation (cast to float32, optionally padded
    and tagged, see below); ``"state"`` is the wrapped env's ``state()`` at the same
    step: one array per step, shared by all agents and made read-only, so that no
    consumer can change what another agent saw.

    Rewards: every agent receives the same team reward, computed from the wrapped
    env's per-agent rewards by :meth:`_team_reward` (subclasses define the
    combination; the default is the sum over agents). A single agent's episode
    return therefore *is* the team return; see :attr:`team_return_convention`.
    RLlib's ``episode_return_mean`` metric sums the returns of all agents, so it
    reads ``n_agents`` x the team return; the team return is
    ``agent_episode_returns_mean/<any agent>``.

    Episode end: ``terminateds["__all__"]`` is True when every agent terminated;
    otherwise ``truncateds["__all__"]`` is True when the episode is over for another
    reason (time limit, or the PettingZoo env emptied its ``agents`` list).
    Termination takes precedence: an agent that is both terminated and truncated
    at the same step is reported as terminated only, so that value bootstrapping
    treats it as a true end.

    Common env_config keys (both subclasses):
        pad_observations (bool, default False): zero-pad every agent's local
            observation to the largest local observation size.
        agent_id_in_obs (bool, default False): append a one-hot agent index
            (position in ``possible_agents``) to the local observation.
        With both set, all agents have identical observation spaces and can share
        one policy network. Layout: ``[own obs | zeros | one-hot id]``, so the id
        sits at the same position for every agent.
        time_in_state (bool, default False): append the elapsed fraction of the
            episode limit, t / episode_limit (0 at reset, 1 at the limit), to the
            global state. The centralised critic (and the actors' aux value head)
            can then tell how much of a fixed-length episode is left, which a
            critic on the state alone cannot; needed when the time limit is treated
            as terminal (``MAPPGConfig.bootstrap_time_limit=False``). Actors never
            see it.

    Args:
        par_env: A PettingZoo ``ParallelEnv`` that has ``state()``.
        pad_observations: See above.
        agent_id_in_obs: See above.
        state_dim: Size of ``state()``; derived from ``par_env.state_space`` if it
            has one, otherwise from ``state()`` after a reset.
        episode_limit: Maximum episode length in env steps; required for
            ``time_in_state``.
        time_in_state: See above.
    """

    #: How the team return (what each agent's episode return equals) is defined.
    #: Subclasses and instances override this with the specific convention.
    team_return_convention: str = (
        "Per-step team reward = sum over agents of the wrapped env's per-agent "
        "rewards; every agent receives it, so any agent's episode return is the "
        "team return. RLlib's episode_return_mean sums over agents (= n_agents x "
        "team return); read agent_episode_returns_mean/<agent> instead."
    )

    def __init__(
        self,
        par_env: Any,
        *,
        pad_observations: bool = False,
        agent_id_in_obs: bool = False,
        state_dim: int | None = None,
        episode_limit: int | None = None,
        time_in_state: bool = False,
    ) -> None:
        super().__init__()
        self.par_env = par_env
        self.time_in_state = _as_bool(time_in_state, "time_in_state")
        if self.time_in_state and not episode_limit:
            raise ValueError("env_config['time_in_state'] needs an env with an episode limit.")
        self._t = 0
        self.pad_observations = _as_bool(pad_observations, "pad_observations")
        self.agent_id_in_obs = _as_bool(agent_id_in_obs, "agent_id_in_obs")
        self.episode_limit = episode_limit

        self.possible_agents = list(par_env.possible_agents)
        self.agents = list(self.possible_agents)
        self._agent_ids = set(self.possible_agents)
        n_agents = len(self.possible_agents)

        #: Size of each agent's unpadded local observation.
        self.local_obs_dims: dict[str, int] = {
            a: int(np.prod(par_env.observation_space(a).shape)) for a in self.possible_agents
        }
        #: Size of the global state.
        #: Size of the global state this env emits (the time feature included).
        self.state_dim: int = (
            int(state_dim) if state_dim is not None else self._infer_state_dim()
        ) + int(self.time_in_state)

        max_dim = max(self.local_obs_dims.values())
        # Constant tail appended to each agent's obs ([zeros | one-hot]). Precomputed
        # so the per-step work is a single np.concatenate (which also does the
        # float32 cast), i.e. one allocation per agent per step.
        self._tails: dict[str, np.ndarray | None] = {}
        obs_dims: dict[str, int] = {}
        for i, a in enumerate(self.possible_agents):
            pad = (max_dim - self.local_obs_dims[a]) if self.pad_observations else 0
            tail_len = pad + (n_agents if self.agent_id_in_obs else 0)
            if tail_len:
                tail = np.zeros(tail_len, dtype=np.float32)
                if self.agent_id_in_obs:
                    tail[pad + i] = 1.0
                self._tails[a] = tail
            else:
                self._tails[a] = None
            obs_dims[a] = self.local_obs_dims[a] + tail_len

        state_space = gym.spaces.Box(-np.inf, np.inf, (self.state_dim,), np.float32)
        self.observation_spaces = {
            a: gym.spaces.Dict(
                {
                    "obs": gym.spaces.Box(-np.inf, np.inf, (obs_dims[a],), np.float32),
                    "state": state_space,
                }
            )
            for a in self.possible_agents
        }
        self.action_spaces = {a: par_env.action_space(a) for a in self.possible_agents}
        # Old-API-style aggregate spaces, for code that still reads them.
        self.observation_space = gym.spaces.Dict(self.observation_spaces)
        self.action_space = gym.spaces.Dict(self.action_spaces)

        self._episode_over = True  # step() before reset() is an error

    # ------------------------------------------------------------------ hooks
    def _team_reward(self, rewards: Mapping[str, float]) -> float:
        """Combine the wrapped env's per-agent rewards of one step into the team reward."""
        return float(sum(rewards.values()))

    def _global_state(self) -> np.ndarray:
        """The wrapped env's global state as a fresh float32 array."""
        # np.array (not asarray): the result is made read-only below, which must
        # never touch an array the wrapped env still owns.
        return np.array(self.par_env.state(), dtype=np.float32)

    def _infer_state_dim(self) -> int:
        space = getattr(self.par_env, "state_space", None)
        if space is not None and getattr(space, "shape", None):
            return int(np.prod(space.shape))
        # No declared space (MaMuJoCo): measure it. This reset is unseeded;
        # RLlib seeds the env with its own first reset anyway.
        self.par_env.reset()
        return int(np.asarray(self.par_env.state()).size)

    # ------------------------------------------------------------- internals
    def _local_obs(self, agent: str, obs: np.ndarray) -> np.ndarray:
        tail = self._tails[agent]
        if tail is None:
            if obs.dtype == np.float32:
                return obs
            return obs.astype(np.float32)
        return np.concatenate((obs.ravel(), tail), dtype=np.float32)

    def _wrap_obs(self, raw_obs: Mapping[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        state = self._global_state()
        if self.time_in_state:
            state = np.append(state, np.float32(self._t / self.episode_limit))
        state.flags.writeable = False
        return {a: {"obs": self._local_obs(a, o), "state": state} for a, o in raw_obs.items()}

    # ------------------------------------------------------------ public API
    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict]]:
        raw_obs, _ = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        self._episode_over = False
        self._t = 0
        return self._wrap_obs(raw_obs), {a: {} for a in raw_obs}

    def step(self, action_dict: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._episode_over:
            raise RuntimeError("step() called on a finished (or never reset) episode; call reset() first.")
        raw_obs, raw_rew, raw_term, raw_trunc, _ = self.par_env.step(action_dict)
        self._t += 1

        team = self._team_reward(raw_rew)
        rewards = {a: team for a in raw_rew}

        terminateds: dict[str, bool] = {}
        truncateds: dict[str, bool] = {}
        all_term = True
        all_done = True
        for a in raw_obs:
            term = bool(raw_term.get(a, False))
            trunc = bool(raw_trunc.get(a, False)) and not term
            terminateds[a] = term
            truncateds[a] = trunc
            all_term = all_term and term
            all_done = all_done and (term or trunc)
        # PettingZoo empties `agents` once the episode is over.
        self.agents = list(self.par_env.agents)
        over = all_done or not self.agents
        terminateds["__all__"] = over and all_term
        truncateds["__all__"] = over and not all_term
        self._episode_over = over

        infos = {a: {} for a in raw_obs}
        return self._wrap_obs(raw_obs), rewards, terminateds, truncateds, infos

    def render(self) -> Any:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()

    def get_sub_environments(self) -> Any:
        """The wrapped PettingZoo env (as RLlib's own PettingZoo wrapper exposes it)."""
        return self.par_env
