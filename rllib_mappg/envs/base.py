"""Base adapter: PettingZoo parallel env with ``state()`` -> RLlib ``MultiAgentEnv``.

Every agent observes ``{"obs": local observation, "state": global state}`` so the
global state reaches the centralised critic through RLlib's ordinary episode and
batch machinery (no custom connector), and every agent receives the same
cooperative team reward.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

__all__ = [
    "GlobalStateMultiAgentEnv",
    "COMMON_CONFIG_DEFAULTS",
    "EnvOutputError",
    "check_action_space",
    "check_config_keys",
]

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


class EnvOutputError(ValueError):
    """An env handed the adapter data that MAPPG cannot train on.

    Raised by :class:`GlobalStateMultiAgentEnv` at the reset or step that produced
    the data (a nan or inf, an observation of the wrong shape or of a non-numeric
    dtype), rather than letting it surface later as a nan loss or a shape error
    deep inside RLlib or torch. The message names the agent, the key and the
    episode step, and says what to change.

    Attributes:
        agent: The agent whose data is bad; None for the global state, which all
            agents share, or for a team reward that no single agent's reward explains.
        key: "obs" (local observation), "state" (global state) or "reward".
        step: Episode step index: 0 for the reset, t after the env's t-th step.
    """

    def __init__(self, message: str, agent: str | None = None, key: str | None = None,
                 step: int | None = None) -> None:
        super().__init__(message)
        self.agent = agent
        self.key = key
        self.step = step

    def __reduce__(self) -> tuple:
        # Exceptions are rebuilt from self.args when they are unpickled (Ray sends
        # them from env runners to the driver); keep the attributes too.
        return type(self), (self.args[0], self.agent, self.key, self.step)


def check_action_space(space: gym.Space, agent: str, env_name: str = "the env") -> None:
    """Raise ValueError unless MAPPG's actor can act in ``space``.

    The actor has a categorical policy for ``Discrete`` spaces starting at 0, one
    independent categorical per entry for one-dimensional ``MultiDiscrete`` spaces
    starting at 0, and a diagonal Gaussian policy for ``Box`` spaces; nothing else.
    """
    if isinstance(space, gym.spaces.Box):
        return
    if isinstance(space, gym.spaces.MultiDiscrete):
        if space.nvec.ndim == 1 and not np.any(space.start):
            return
        raise ValueError(
            f"Agent {agent!r} of {env_name} has action space {space}: MAPPG's actor serves "
            f"a MultiDiscrete of one dimension starting at 0 (one categorical per entry). "
            f"Flatten it to MultiDiscrete({space.nvec.reshape(-1).tolist()}) and shift "
            f"the actions inside the env."
        )
    if isinstance(space, gym.spaces.Discrete):
        if int(space.start) == 0:
            return
        raise ValueError(
            f"Agent {agent!r} of {env_name} has action space {space}: MAPPG's categorical "
            f"policy samples actions 0..n-1, so a Discrete space must start at 0. Declare "
            f"Discrete({int(space.n)}) and add {int(space.start)} to the action inside the env."
        )
    raise ValueError(
        f"Agent {agent!r} of {env_name} has action space {space}, which MAPPG's actor "
        "cannot serve: it supports only Discrete and MultiDiscrete (categorical "
        "policies) and Box (Gaussian policy) action spaces. Give every agent one of "
        "them, e.g. a MultiDiscrete([2] * n) for a MultiBinary(n) action, or a Box "
        "whose entries the env rounds or thresholds."
    )


# dtype kinds that cast to float32 meaningfully: bool, signed/unsigned int, float.
_REAL_KINDS = "biuf"
# How many offending entries an error message lists.
_MAX_LISTED = 8
_FIX_NON_FINITE = (
    ". MAPPG cannot learn from nan or inf (they make every loss and gradient nan): "
    "make the env return finite values (look for a division by zero, a log of 0 "
    "or a diverging simulation), or clip or replace them, e.g. with np.nan_to_num"
)


class _BadObservation(Exception):
    """Internal signal from the per-agent fast path; the message is built elsewhere."""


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
    reads ``n_agents`` x the team return; the package logs the team return as
    ``env_runners/team_episode_return_mean``.

    Episode end: ``terminateds["__all__"]`` is True when every agent terminated;
    otherwise ``truncateds["__all__"]`` is True when the episode is over for another
    reason (time limit, or the PettingZoo env emptied its ``agents`` list).
    Termination takes precedence: an agent that is both terminated and truncated
    at the same step is reported as terminated only, so that value bootstrapping
    treats it as a true end.

    Input checks: construction raises ValueError for an action space the actor
    cannot serve (see :func:`check_action_space`). Every reset and step raises
    :class:`EnvOutputError`, naming the agent, the key and the episode step, when
    a local observation does not have the shape of the wrapped env's
    ``observation_space(agent)`` or has a non-numeric dtype, when ``state()`` does
    not have ``state_dim`` values, or when an observation, the state or the reward
    is nan or inf. Observation values outside the declared Box bounds are not
    checked: the adapter's own spaces are unbounded and the actor normalises its
    inputs, so such values are harmless, and many envs declare loose bounds.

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
        "team return); read env_runners/team_episode_return_mean instead."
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
        n_agents = len(self.possible_agents)
        # Before anything else touches the env: an unsupported action space would
        # otherwise only fail when RLlib builds the actor, possibly inside a remote
        # env runner whose error the driver never shows.
        env_name = type(par_env).__name__
        for a in self.possible_agents:
            check_action_space(par_env.action_space(a), a, env_name)

        #: Shape of each agent's observation as the wrapped env declares it.
        self._raw_obs_shapes: dict[str, tuple[int, ...]] = {}
        for a in self.possible_agents:
            space = par_env.observation_space(a)
            if getattr(space, "shape", None) is None:
                raise ValueError(
                    f"Agent {a!r} of {env_name} has observation space {space}, which has no "
                    "fixed shape: the adapter makes each local observation one float32 "
                    "vector, so it needs a Box (or another space with a shape). Flatten "
                    "Dict or Tuple observations inside the env, e.g. with "
                    "gymnasium.spaces.flatten and gymnasium.spaces.flatten_space."
                )
            self._raw_obs_shapes[a] = tuple(space.shape)
        #: Size of each agent's unpadded local observation.
        self.local_obs_dims: dict[str, int] = {
            a: int(np.prod(shape)) for a, shape in self._raw_obs_shapes.items()
        }
        raw_state_dim = int(state_dim) if state_dim is not None else self._infer_state_dim()
        self._raw_state_shape = (raw_state_dim,)
        #: Size of the global state this env emits (the time feature included).
        self.state_dim: int = raw_state_dim + int(self.time_in_state)

        max_dim = max(self.local_obs_dims.values())
        # Constant tail appended to each agent's obs ([zeros | one-hot]). Precomputed
        # so the per-step work is a single np.concatenate (which also does the
        # float32 cast), i.e. one allocation per agent per step.
        self._tails: dict[str, np.ndarray | None] = {}
        obs_dims: dict[str, int] = {}
        for i, a in enumerate(self.possible_agents):
            pad = (max_dim - self.local_obs_dims[a]) if self.pad_observations else 0
            tail_len = pad + (n_agents if self.agent_id_in_obs else 0)
            if tail_len or len(self._raw_obs_shapes[a]) != 1:
                # An empty tail still sends a non-1-D observation through the
                # concatenate path, which flattens it to the declared 1-D space.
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

    @property
    def episode_over(self) -> bool:
        """True before the first reset, after the last step of an episode, and after
        rejected env data (step() then raises until the next reset)."""
        return self._episode_over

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
        # Only attribute reads and compares here: this runs for every agent and step.
        # A non-array, an unknown agent or an uncastable dtype raises something in
        # here anyway; _wrap_obs then asks _obs_problem what was wrong.
        if obs.shape != self._raw_obs_shapes[agent]:
            raise _BadObservation
        tail = self._tails[agent]
        if tail is None:
            if obs.dtype == np.float32:
                return obs
            if obs.dtype.kind not in _REAL_KINDS:
                raise _BadObservation
            return obs.astype(np.float32)
        return np.concatenate((obs.ravel(), tail), dtype=np.float32)

    def _wrap_obs(self, raw_obs: Mapping[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        try:
            state = self._global_state()
        except (TypeError, ValueError) as err:
            raise self._fail(
                None, "state",
                f"cannot be read as a float32 array ({err}): make state() return a real-valued "
                "numpy array",
            ) from err
        if state.shape != self._raw_state_shape:
            state = self._flat_state(state)
        if self.time_in_state:
            state = np.append(state, np.float32(self._t / self.episode_limit))
        state.flags.writeable = False
        try:
            local = {a: self._local_obs(a, o) for a, o in raw_obs.items()}
        except Exception as err:
            # Only the explanation is useful to the user, not the internal signal.
            cause = None if isinstance(err, _BadObservation) else err
            for a, o in raw_obs.items():
                problem = self._obs_problem(a, o)
                if problem is not None:
                    raise self._fail(a, "obs", problem) from cause
            raise
        # One vectorised test of everything this step hands RLlib: a nan or inf
        # anywhere makes the dot product non-finite (a BLAS call, cheaper than
        # isfinite().all() or a sum). Finite values beyond ~1e19 overflow it too
        # (numpy warns): a false alarm, which the search clears.
        values = np.concatenate((state, *local.values()))
        if not math.isfinite(values.dot(values)):
            self._check_finite_obs(raw_obs, local, state)
        return {a: {"obs": o, "state": state} for a, o in local.items()}

    # Failure paths only: these may loop over agents and entries.
    def _where(self, agent: str | None, key: str) -> str:
        what = {
            "obs": "the local observation ('obs')",
            "state": "the global state ('state', from state(), shared by all agents)",
            "reward": "the reward ('reward')",
        }[key]
        who = f" of agent {agent!r}" if agent is not None else ""
        return (
            f"{type(self).__name__} (wrapping {type(self.par_env).__name__}): {what}{who} "
            f"at episode step {self._t} (0 = the reset)"
        )

    def _fail(self, agent: str | None, key: str, problem: str) -> EnvOutputError:
        # The episode cannot go on from data that was rejected.
        self._episode_over = True
        return EnvOutputError(f"{self._where(agent, key)} {problem}.", agent, key, self._t)

    def _obs_problem(self, agent: str, obs: Any) -> str | None:
        """What is wrong with one raw observation, or None."""
        shape = self._raw_obs_shapes.get(agent)
        if shape is None:
            return (
                f"belongs to no agent of possible_agents {self.possible_agents}: return "
                "observations for the env's agents only"
            )
        declared = f"observation_space({agent!r}) of {type(self.par_env).__name__}"
        if not isinstance(obs, (np.ndarray, np.generic)):
            return (
                f"is a {type(obs).__name__}, not a numpy array: return a numpy array of "
                f"shape {shape}, as {declared} declares"
            )
        if obs.shape != shape:
            return (
                f"has shape {obs.shape}, but {declared} declares {shape}: return "
                "arrays of the declared shape, or declare the shape the env returns"
            )
        if obs.dtype.kind not in _REAL_KINDS:
            return (
                f"has dtype {obs.dtype}, which does not convert to float32: return a "
                "real-valued (float, int or bool) array"
            )
        return None

    @staticmethod
    def _non_finite(values: np.ndarray) -> str:
        bad = np.flatnonzero(~np.isfinite(values))
        listed = ", ".join(f"[{i}]={values.flat[i]}" for i in bad[:_MAX_LISTED])
        more = f" and {len(bad) - _MAX_LISTED} more" if len(bad) > _MAX_LISTED else ""
        return f"contains non-finite values at {listed}{more} ({len(bad)} of {values.size} entries)"

    def _check_finite_obs(
        self, raw_obs: Mapping[str, np.ndarray], local: Mapping[str, np.ndarray], state: np.ndarray
    ) -> None:
        bad = [a for a, o in local.items() if not np.isfinite(o).all()]
        if bad:
            a = bad[0]
            problem = self._non_finite(local[a])
            if np.isfinite(raw_obs[a]).all():
                problem += (
                    f" after the cast to float32: the env's values exceed float32's range "
                    f"(|x| > {np.finfo(np.float32).max:.3g}); rescale them"
                )
            else:
                problem += _FIX_NON_FINITE
            if len(bad) > 1:
                problem += f". Agents with non-finite observations at this step: {bad}"
            raise self._fail(a, "obs", problem)
        if not np.isfinite(state).all():
            raise self._fail(None, "state", self._non_finite(state) + _FIX_NON_FINITE)

    def _flat_state(self, state: np.ndarray) -> np.ndarray:
        # A state of the right size but another shape (a 2-D state_space) is
        # flattened to the declared 1-D space, as local observations are.
        if state.size == self._raw_state_shape[0]:
            return state.reshape(-1)
        raise self._fail(
            None, "state",
            f"has shape {state.shape} ({state.size} values), but the env's state_dim is "
            f"{self._raw_state_shape[0]} (from its state_space, the state_dim argument or "
            "the first reset): state() must return the same number of values at every step",
        )

    def _raise_bad_reward(self, raw_rew: Mapping[str, Any], err: Exception | None) -> None:
        # Raises, except for an error ``err`` of _team_reward that no agent's reward
        # explains: the caller re-raises that one as it is.
        culprits: list[tuple[str, str]] = []
        for a, r in raw_rew.items():
            try:
                value = float(r)
            except (TypeError, ValueError):
                culprits.append((a, f"is {r!r} (a {type(r).__name__}), not a number: return a float"))
                continue
            if not math.isfinite(value):
                culprits.append((a, f"is {value}" + _FIX_NON_FINITE))
        if culprits:
            a, problem = culprits[0]
            if len(culprits) > 1:
                problem += f". Agents with bad rewards at this step: {[c[0] for c in culprits]}"
            raise self._fail(a, "reward", problem) from err
        if err is None:
            raise self._fail(
                None, "reward",
                f"(the team reward that {type(self).__name__}._team_reward makes of the finite "
                f"per-agent rewards {dict(raw_rew)}) is not finite: keep the rewards' scale within "
                "float range",
            )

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

        try:
            team = self._team_reward(raw_rew)
        except (TypeError, ValueError) as err:
            self._raise_bad_reward(raw_rew, err)
            raise
        if not math.isfinite(team):
            self._raise_bad_reward(raw_rew, None)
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
