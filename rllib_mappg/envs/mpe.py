"""MPE (mpe2) adapter that reproduces the MPE of the MAPPO paper's code.

The MAPPO paper's numbers come from marlbenchmark/on-policy, whose MPE is a copy of
the original OpenAI multiagent-particle-envs. mpe2 (the maintained PettingZoo MPE)
differs from it in ways that change returns and dynamics, so by default
(``variant="original"``) this adapter undoes those differences:

1. Physics integration order. The original ``World.integrate_state`` damps the
   velocity, adds force * dt, *then* moves (p += v * dt). mpe2 moves with the old
   velocity first. With 8 agents the difference alone shifts the random-policy
   return by ~10% (collisions resolve differently). The original order is
   restored per world instance.
2. Landmark spawn range. The original Spread and Reference spawn landmarks in
   ``0.8 * U(-1, 1)^2``; mpe2 uses ``U(-1, 1)^2``. Restored by scaling mpe2's
   draws by 0.8 right after its reset (same random numbers, same seeding).
   Speaker-Listener used ``U(-1, 1)^2`` in both.
3. Rewards (the original gives every agent the team sum, ``world.collaborative``):
   - Spread: original per-agent reward is ``G + c_i``, with G = -(sum over
     landmarks of the distance to the closest agent) and c_i = -(number of agents
     agent i overlaps, *itself included*: the original ``is_collision(a, agent)``
     loop does not skip ``a is agent``, a constant -1 per agent per step). mpe2
     excludes the self-collision and mixes ``r_i = (1 - lr) G + lr c'_i``. The
     raw env is built with ``local_ratio=0.5``, so ``G + c'_i = 2 r_i`` exactly,
     and the team reward is ``sum_i (G + c_i) = 2 * sum_i r_i - N``.
   - Reference: original per-agent reward is ``-||goal_a - goal_b||^2``
     (squared); mpe2 uses the unsquared distance. The raw env is built with
     ``local_ratio=1.0`` (so ``r_i = -d_i``) and the team reward is
     ``-sum_i r_i^2``.
   - Speaker-Listener: identical in both; team reward = ``sum_i r_i`` (both agents
     get ``-dist^2``, so the team reward is twice that).
4. ``dynamic_rescaling=False``: in mpe2 this flag only changes rendered entity
   sizes; False draws them at fixed size like the original. No effect on learning.
5. Discrete actions (``continuous_actions=False``), ``max_cycles=25`` (MAPPO's
   ``episode_length``), truncation (not termination) at the limit, and the
   original observations (mpe2's observation functions and ``state()``, the
   concatenation of all agents' observations, match on-policy's MPE obs and
   share_obs). On-policy's one-hot action encoding maps index 1 to +x where
   mpe2 maps it to -x: a relabelling that does not matter to a learner.

Team return: every agent receives the team reward each step, so any agent's
episode return is the team return, which is the quantity MAPPO logs as
``average_episode_rewards`` (mean per-step reward x episode length). Note that
RLlib's ``env_runners/episode_return_mean`` sums the returns of all agents, i.e.
it is ``n_agents`` x the team return: compare the anchors with
``env_runners/team_episode_return_mean``, which the package logs.

Random policy (uniform discrete actions), 25 steps, mean over 1000 seeded
episodes (standard error in brackets), measured with this adapter, against the
anchors measured with the on-policy code:

    ====================  ================  =============  =========
    scenario              variant=original  variant=mpe2   on-policy
    ====================  ================  =============  =========
    Spread N=3            -216.2 (1.4)      -78.7 (0.7)    -218
    Spread N=6            -558.4 (2.7)      -234.9 (1.5)   -572
    Spread N=8            -832.8 (3.4)      -374.3 (2.1)   -842
    Speaker-Listener      -82.9 (2.2)       -81.7 (2.1)    -87
    Reference             -69.3 (1.3)       -57.0 (0.6)    -62
    ====================  ================  =============  =========

The ``variant="mpe2"`` column is a different return scale (mpe2 halves the
Spread reward with ``local_ratio=0.5`` and drops the self-collision term), not
a worse implementation. With mpe2's integration order (other fixes kept),
Spread-8 gives about -930; with mpe2's physics and spawn range, Spread-3 gives
about -240 (300 episodes each).
Reference stays ~10% below its anchor; an independent vectorised simulation of
the on-policy Reference rules (200k episodes) gives -68.8, so the anchor was
probably measured with a slightly different policy or setup.

``variant="mpe2"`` keeps mpe2 exactly as it is: its physics and spawn ranges,
``local_ratio`` (Spread and Reference, default 0.5, mpe2's default) and team
reward ``sum_i r_i``.

Speaker-Listener: speaker and listener have different action spaces
(Discrete(3) vs Discrete(5)), so they cannot share one RLlib module even with
``pad_observations`` and ``agent_id_in_obs``; map them to two modules.

Backends: ``backend="mpe2"`` steps mpe2's world as described here;
``backend="numpy"`` (the default) steps the package's vectorised copy of the same rules
(``rllib_mappg.envs.vector_mpe``: all of an env runner's sub-envs in one set of
arrays, the same observations, states, rewards and seeded layouts). Everything below
about variants, rewards and spaces holds for both.

Stepping: the adapter drives mpe2's raw AEC env directly (one ``step`` per agent,
then one ``observe`` per agent) instead of going through PettingZoo's
``aec_to_parallel`` wrapper, which observes every agent twice per step and adds
several wrapper layers (checked transition for transition against
``mpe2.<scenario>.parallel_env`` in the tests). ``state()`` is the
concatenation of the observations already computed for the step, which equals
mpe2's ``state()`` without computing every observation again. Measured on this
2-core machine: 1.3-1.7x faster per step than RLlib's ``ParallelPettingZooEnv``
around ``parallel_env`` (which does not even produce the state).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from rllib_mappg.envs.base import COMMON_CONFIG_DEFAULTS, GlobalStateMultiAgentEnv, check_config_keys
from rllib_mappg.envs.vector_mpe import (
    VectorMPEParallel,
    VectorMPEWorld,
    factored_action_spaces,
    mpe_action_indices,
)

__all__ = ["MPEEnv", "MPE_SCENARIOS", "MPE_VARIANTS", "MPE_BACKENDS", "make_raw_mpe", "MPEParallel",
           "parse_mpe_config", "make_vector_mpe_world"]

#: Supported scenarios -> fixed number of agents (None: set by ``N``).
MPE_SCENARIOS: dict[str, int | None] = {
    "simple_spread_v3": None,
    "simple_speaker_listener_v4": 2,
    "simple_reference_v3": 2,
}
MPE_VARIANTS = ("original", "mpe2")
MPE_BACKENDS = ("mpe2", "numpy")
#: What env_config["render_mode"] may be (frames for videos; no windows).
MPE_RENDER_MODES = (None, "rgb_array")

_SL = "simple_speaker_listener_v4"
_RLLIB_METRIC_NOTE = (
    " RLlib's episode_return_mean sums over agents (= n_agents x team return); read "
    "env_runners/team_episode_return_mean instead."
)

# Landmark spawn scale of the original (on-policy) scenarios.
_ORIGINAL_LANDMARK_SCALE = {"simple_spread_v3": 0.8, "simple_reference_v3": 0.8}

_DEFAULTS: dict[str, Any] = {
    "scenario": "simple_spread_v3",
    "N": None,
    "max_cycles": 25,
    "local_ratio": None,
    "dynamic_rescaling": False,
    "variant": "original",
    "backend": "numpy",
    "render_mode": None,
    "factored_actions": False,
    **COMMON_CONFIG_DEFAULTS,
}


class _OriginalIntegrator:
    """The original MPE ``World.integrate_state``: damp, add force, then move.

    A callable object rather than a bound function so the patched world stays
    picklable.
    """

    def __init__(self, world: Any) -> None:
        self.world = world

    def __call__(self, p_force: list) -> None:
        world = self.world
        keep = 1.0 - world.damping
        dt = world.dt
        for i, entity in enumerate(world.entities):
            if not entity.movable:
                continue
            state = entity.state
            vel = state.p_vel * keep
            force = p_force[i]
            if force is not None:
                vel = vel + (force / entity.mass) * dt
            if entity.max_speed is not None:
                speed = np.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
                if speed > entity.max_speed:
                    vel = vel / speed * entity.max_speed
            state.p_vel = vel
            state.p_pos = state.p_pos + vel * dt


class _ScaledLandmarkReset:
    """Scenario ``reset_world`` followed by the original landmark spawn scaling."""

    def __init__(self, scenario: Any, scale: float) -> None:
        self.scenario = scenario
        self.scale = scale

    def __call__(self, world: Any, np_random: np.random.Generator) -> None:
        # Class attribute, not the instance one (which is this object).
        type(self.scenario).reset_world(self.scenario, world, np_random)
        for lm in world.landmarks:
            lm.state.p_pos = lm.state.p_pos * self.scale


def _import_scenario(scenario: str) -> Any:
    if scenario == "simple_spread_v3":
        from mpe2 import simple_spread_v3 as mod
    elif scenario == "simple_speaker_listener_v4":
        from mpe2 import simple_speaker_listener_v4 as mod
    elif scenario == "simple_reference_v3":
        from mpe2 import simple_reference_v3 as mod
    else:
        raise ValueError(f"Unknown MPE scenario {scenario!r}. Valid scenarios: {sorted(MPE_SCENARIOS)}.")
    return mod


def raw_local_ratio(scenario: str, variant: str, local_ratio: float | None) -> float | None:
    """The ``local_ratio`` the raw env is built with (None: the scenario has no mix).

    With ``variant="original"`` it is fixed by the team-reward transform (0.5 for
    Spread, 1.0 for Reference, see the module docstring); with ``"mpe2"`` it is the
    user's value or mpe2's default 0.5.
    """
    if scenario not in ("simple_spread_v3", "simple_reference_v3"):
        return None
    if variant == "original":
        return 0.5 if scenario == "simple_spread_v3" else 1.0
    return 0.5 if local_ratio is None else local_ratio


def make_raw_mpe(
    scenario: str,
    *,
    N: int = 3,
    max_cycles: int = 25,
    local_ratio: float | None = None,
    dynamic_rescaling: bool = False,
    variant: str = "original",
    render_mode: str | None = None,
) -> Any:
    """Build the unwrapped mpe2 AEC env (``SimpleEnv``) exactly as :class:`MPEEnv` uses it.

    With ``variant="original"`` the ``local_ratio`` is fixed by the reward
    transform (0.5 for Spread, 1.0 for Reference, see the module docstring) and the
    original physics and landmark spawn range are installed on the instance.
    Exposed so tests and diagnostics can build an identical reference env.
    """
    mod = _import_scenario(scenario)
    kwargs: dict[str, Any] = {
        "max_cycles": max_cycles,
        "continuous_actions": False,
        "dynamic_rescaling": dynamic_rescaling,
        "render_mode": render_mode,
    }
    if scenario == "simple_spread_v3":
        kwargs["N"] = N
    if scenario in ("simple_spread_v3", "simple_reference_v3"):
        kwargs["local_ratio"] = raw_local_ratio(scenario, variant, local_ratio)
    raw = mod.raw_env(**kwargs)
    if variant == "original":
        raw.world.integrate_state = _OriginalIntegrator(raw.world)
        scale = _ORIGINAL_LANDMARK_SCALE.get(scenario)
        if scale is not None:
            raw.scenario.reset_world = _ScaledLandmarkReset(raw.scenario, scale)
    return raw


class MPEParallel:
    """Minimal PettingZoo-parallel-API view of an mpe2 raw AEC env, stepped directly.

    Same transitions as ``aec_to_parallel`` (PettingZoo's parallel wrapper) for
    mpe2, which steps every agent once per cycle: the world advances and rewards
    are set on the cycle's last agent, and earlier agents' rewards are cleared.
    """

    def __init__(self, raw: Any, factored_actions: bool = False) -> None:
        self.raw = raw
        self.possible_agents: list[str] = list(raw.possible_agents)
        self.agents: list[str] = []
        self.metadata = raw.metadata
        self.state_space = raw.state_space
        self._n_actions = {a: int(raw.action_space(a).n) for a in self.possible_agents}
        agents = raw.world.agents
        self._factored = (factored_action_spaces(self._n_actions, [a.movable for a in agents],
                                                 [a.silent for a in agents])
                          if factored_actions else {})
        self._last_obs: list[np.ndarray] = []

    def observation_space(self, agent: str) -> Any:
        return self.raw.observation_space(agent)

    def action_space(self, agent: str) -> Any:
        return self._factored.get(agent, self.raw.action_space(agent))

    def _observe_all(self) -> dict[str, np.ndarray]:
        observe = self.raw.observe
        obs = {a: observe(a) for a in self.possible_agents}
        self._last_obs = list(obs.values())
        return obs

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.raw.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._observe_all(), {a: {} for a in self.possible_agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        raw = self.raw
        if not self.agents:
            raise RuntimeError("MPE episode is over; call reset() first.")
        # Validate every action before stepping any agent: a failure half-way
        # through the AEC cycle would leave the world in a partial step.
        acts = mpe_action_indices(actions, self.possible_agents, self._n_actions, self._factored)
        for act in acts:
            raw.step(act)
        obs = self._observe_all()
        rewards = {a: float(raw.rewards[a]) for a in self.possible_agents}
        terminations = {a: bool(raw.terminations[a]) for a in self.possible_agents}
        truncations = {a: bool(raw.truncations[a]) for a in self.possible_agents}
        if any(terminations.values()) or any(truncations.values()):
            # mpe2 ends all agents together; mirror PettingZoo's empty `agents`.
            self.agents = []
        return obs, rewards, terminations, truncations, {a: {} for a in self.possible_agents}

    def state(self) -> np.ndarray:
        # mpe2's state() is the float32 concatenation of every agent's observation,
        # which were just computed for this step.
        return np.concatenate(self._last_obs)

    def render(self) -> Any:
        return self.raw.render()

    def close(self) -> None:
        self.raw.close()

    @property
    def unwrapped(self) -> Any:
        return self.raw


def parse_mpe_config(env_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """Check an "mpe" env_config and return it with defaults filled in and N resolved.

    Raises ValueError, naming the key and what to change, for unknown keys,
    scenarios, variants or backends and for values out of range.
    """
    cfg = check_config_keys(env_config or {}, _DEFAULTS, "mpe")
    scenario = cfg["scenario"]
    if scenario not in MPE_SCENARIOS:
        raise ValueError(f"Unknown MPE scenario {scenario!r}. Valid scenarios: {sorted(MPE_SCENARIOS)}.")
    variant = cfg["variant"]
    if variant not in MPE_VARIANTS:
        raise ValueError(f"Unknown MPE variant {variant!r}. Valid variants: {list(MPE_VARIANTS)}.")
    if cfg["backend"] not in MPE_BACKENDS:
        raise ValueError(
            f"Unknown MPE backend {cfg['backend']!r}. Valid backends: {list(MPE_BACKENDS)} "
            "('numpy': the package's vectorised MPE, 'mpe2': mpe2 itself)."
        )

    if cfg["render_mode"] not in MPE_RENDER_MODES:
        raise ValueError(
            f"env_config['render_mode'] must be one of {list(MPE_RENDER_MODES)}, got "
            f"{cfg['render_mode']!r} ('rgb_array': env.render() returns the frame as a "
            "uint8 array; None: no frames)."
        )
    fixed_n = MPE_SCENARIOS[scenario]
    n = cfg["N"]
    if fixed_n is None:
        n = 3 if n is None else n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ValueError(f"env_config['N'] must be an int >= 2 for {scenario}, got {n!r}.")
        n = int(n)
    else:
        if n is not None and n != fixed_n:
            raise ValueError(
                f"{scenario} has exactly {fixed_n} agents; env_config['N'] ({n!r}) only applies to "
                f"simple_spread_v3 (leave it unset here)."
            )
        n = fixed_n
    cfg["N"] = n
    for key in ("dynamic_rescaling", "factored_actions"):
        if not isinstance(cfg[key], (bool, np.bool_)):
            raise ValueError(f"env_config['{key}'] must be a bool, got {cfg[key]!r}.")

    max_cycles = cfg["max_cycles"]
    if isinstance(max_cycles, bool) or not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1:
        raise ValueError(f"env_config['max_cycles'] must be a positive int, got {max_cycles!r}.")
    cfg["max_cycles"] = int(max_cycles)

    local_ratio = cfg["local_ratio"]
    if local_ratio is not None:
        if scenario not in ("simple_spread_v3", "simple_reference_v3"):
            raise ValueError(
                f"env_config['local_ratio'] only applies to simple_spread_v3 and simple_reference_v3, not {scenario}."
            )
        if variant == "original":
            raise ValueError(
                "env_config['local_ratio'] only applies with variant='mpe2': the original MPE reward "
                "has no local/global mix (see rllib_mappg.envs.mpe). Leave it unset, or set variant='mpe2'."
            )
        if isinstance(local_ratio, bool) or not isinstance(local_ratio, (int, float, np.number)) \
                or not 0.0 <= float(local_ratio) <= 1.0:
            raise ValueError(f"env_config['local_ratio'] must be a number in [0, 1], got {local_ratio!r}.")
        cfg["local_ratio"] = float(local_ratio)
    return cfg


def make_vector_mpe_world(cfg: Mapping[str, Any], num_envs: int) -> VectorMPEWorld:
    """The vectorised world of ``num_envs`` sub-envs for a parsed env_config (see
    :func:`parse_mpe_config`)."""
    scenario, variant = cfg["scenario"], cfg["variant"]
    return VectorMPEWorld(
        scenario, num_envs, N=cfg["N"], max_cycles=cfg["max_cycles"], variant=variant,
        local_ratio=raw_local_ratio(scenario, variant, cfg["local_ratio"]),
    )


class MPEEnv(GlobalStateMultiAgentEnv):
    """Cooperative MPE (mpe2) scenarios for RLlib, matching the MAPPO paper's MPE.

    See the module docstring for every choice and the measured random-policy
    returns. Observations are ``{"obs", "state"}`` dicts (see
    :class:`GlobalStateMultiAgentEnv`); actions are ``Discrete`` (``MultiDiscrete``
    for Reference's agents with ``factored_actions``).

    env_config keys (unknown keys raise ValueError):
        scenario (str, default "simple_spread_v3"): one of "simple_spread_v3",
            "simple_speaker_listener_v4", "simple_reference_v3".
        N (int, default 3 for Spread): number of agents (= landmarks) in Spread; any
            N >= 2 works (3, 6, 8 in the paper). The other scenarios have exactly 2
            agents: N must be unset, None, or 2 there, anything else raises.
        max_cycles (int, default 25): episode length in env steps; the episode is
            truncated (not terminated) after it.
        local_ratio (float in [0, 1], default None -> 0.5, mpe2's default): Spread
            and Reference only, and only with ``variant="mpe2"``: weight of the
            local (collision / own-goal) reward vs the global reward. With
            ``variant="original"`` the original reward has no such mix, so setting
            it raises ValueError rather than being silently ignored.
        dynamic_rescaling (bool, default False): mpe2 rendering option (entity
            sizes in rendered frames only).
        variant (str, default "original"): "original" reproduces on-policy's MPE
            (physics order, landmark spawn range, rewards); "mpe2" uses mpe2 as is
            with team reward = sum of mpe2's per-agent rewards.
        pad_observations (bool, default False), agent_id_in_obs (bool, default
            False), time_in_state (bool, default False): see
            :class:`GlobalStateMultiAgentEnv`. Speaker-Listener is the
            only scenario with unequal obs sizes (speaker 3, listener 11).
        backend (str, default "numpy"): "mpe2" steps mpe2's own world; "numpy" steps
            the package's vectorised MPE (``rllib_mappg.envs.vector_mpe``), which
            gives the same observations, states, rewards and, for the same seed, the
            same initial layouts (tested step by step), and which env runners step
            for all their sub-envs at once (``VectorMPEEnv``). It renders with
            numpy (``rllib_mappg.envs.mpe_render``: mpe2's geometry and colours,
            without mpe2's message text); ``dynamic_rescaling`` has no effect there.
        render_mode (str, default None): "rgb_array" makes ``render()`` return the
            current frame, uint8 [700, 700, 3] (``rllib evaluate --video``); None:
            no frames. Both backends.
        factored_actions (bool, default False): an agent that both moves and speaks
            (Reference's two) acts with ``MultiDiscrete([5, 10])``, a move and a word
            from two independent categoricals, as the official MAPPO's MPE gives it;
            False: mpe2's one ``Discrete(50)`` over every (move, word) pair. Both
            backends; the other scenarios' agents only move or only speak, so it
            changes nothing there. MAPPG and MAPPO serve it, MADDPG does not.

    Args:
        env_config: the keys above.
        vector_world: with ``backend="numpy"``, the world this env is one sub-env
            of (``VectorMPEEnv`` passes it; default: a world of its own).
        index: this env's sub-env index in ``vector_world``.

    Attributes:
        team_return_convention (str): the team-return definition of this instance.
        episode_limit (int): ``max_cycles``.
        scenario (str), n_agents (int), variant (str), backend (str).
    """

    def __init__(self, env_config: Mapping[str, Any] | None = None, *,
                 vector_world: VectorMPEWorld | None = None, index: int = 0) -> None:
        cfg = parse_mpe_config(env_config)
        scenario, variant, n = cfg["scenario"], cfg["variant"], cfg["N"]
        max_cycles, local_ratio = cfg["max_cycles"], cfg["local_ratio"]
        self.scenario = scenario
        self.variant = variant
        self.n_agents = n
        self.backend = cfg["backend"]
        if self.backend == "numpy":
            world = vector_world if vector_world is not None else make_vector_mpe_world(cfg, 1)
            held = (world.scenario, world.n_agents, world.variant, world.max_cycles, world.local_ratio)
            asked = (scenario, n, variant, max_cycles, raw_local_ratio(scenario, variant, local_ratio))
            if held != asked:
                raise ValueError(
                    f"vector_world holds (scenario, N, variant, max_cycles, local_ratio) = {held}; "
                    f"env_config asks for {asked}: build the world from the same env_config "
                    "(rllib_mappg.envs.mpe.make_vector_mpe_world)."
                )
            par_env: Any = VectorMPEParallel(world, index, render_mode=cfg["render_mode"],
                                             factored_actions=cfg["factored_actions"])
        else:
            if vector_world is not None:
                raise ValueError("vector_world needs env_config['backend'] = 'numpy'.")
            par_env = MPEParallel(make_raw_mpe(
                scenario,
                N=n,
                max_cycles=max_cycles,
                local_ratio=local_ratio,
                dynamic_rescaling=bool(cfg["dynamic_rescaling"]),
                variant=variant,
                render_mode=cfg["render_mode"],
            ), factored_actions=cfg["factored_actions"])
        super().__init__(
            par_env,
            pad_observations=cfg["pad_observations"],
            agent_id_in_obs=cfg["agent_id_in_obs"],
            time_in_state=cfg["time_in_state"],
            episode_limit=int(max_cycles),
        )

        # Team reward from mpe2's per-agent rewards r_i, fixed once here:
        # -sum r_i^2 (original Reference), else _scale * sum r_i + _offset.
        self._square = variant == "original" and scenario == "simple_reference_v3"
        if variant == "original" and scenario == "simple_spread_v3":
            self._scale, self._offset = 2.0, -float(n)
            self.team_return_convention = (
                "original MPE (on-policy): per-step team reward = sum_i (G + c_i), G = -(sum over "
                "landmarks of the closest agent's distance), c_i = -(overlaps of agent i incl. itself); "
                "computed as 2 * sum_i r_i - N from mpe2 rewards with local_ratio=0.5. Every agent "
                "receives it; episode return = MAPPO's logged average_episode_rewards."
            )
        elif self._square:
            self._scale, self._offset = 1.0, 0.0
            self.team_return_convention = (
                "original MPE (on-policy): per-step team reward = -sum_i ||goal_a_i - goal_b_i||^2, "
                "computed as -sum_i r_i^2 from mpe2 rewards with local_ratio=1. Every agent receives it; "
                "episode return = MAPPO's logged average_episode_rewards."
            )
        else:
            self._scale, self._offset = 1.0, 0.0
            if scenario == _SL:
                mix = " (both agents get -||listener - goal||^2, as in the original)"
            else:
                mix = f" (local_ratio={0.5 if local_ratio is None else local_ratio})"
            self.team_return_convention = (
                f"{variant}: per-step team reward = sum_i r_i of mpe2's per-agent rewards{mix}. "
                "Every agent receives it; episode return = team return."
            )
        self.team_return_convention += _RLLIB_METRIC_NOTE

    def _team_reward(self, rewards: Mapping[str, float]) -> float:
        if self._square:
            return -float(sum(r * r for r in rewards.values()))
        return self._scale * float(sum(rewards.values())) + self._offset
