"""Multi-agent MuJoCo adapter (``gymnasium_robotics.mamujoco_v1``).

Observations: gymnasium-robotics' partial ones by default (``agent_obsk=1``: each
agent sees its own joints plus the joints one hop away), or every agent the whole
robot (``observation_rule="full"``), or as the HAPPO paper's code and PKU-MARL/HARL
give them whatever their agent_obsk says, the MAPPG paper's setting
(``observation_rule="happo"``: the whole robot plus a one-hot agent id, each vector
normalised by its own mean and std). Episode limit 1000 steps with truncation, the
shared environment reward as the team reward.

Notes on mamujoco_v1 (gymnasium-robotics 1.4):
- It wraps the Gymnasium MuJoCo ``-v5`` tasks; HARL's own MaMuJoCo copy builds
  on the older gym MuJoCo tasks, whose observation layouts and some reward
  terms differ (e.g. Ant-v5's state has 105 entries including contact forces).
- Every agent already receives the same reward (the single-agent task's reward),
  so the team reward is that common reward, *not* a sum over agents.
- Observations and ``state()`` are float64; ``state()`` (the single-agent
  observation) has no declared space. The adapter casts both to float32 and
  sizes the state space from a reset.
- ``max_episode_steps`` is passed to ``gymnasium.make`` through mamujoco, whose
  TimeLimit truncates the episode.
- Local observations differ from the corresponding entries of ``state()`` in
  Walker2d and Hopper: their ``-v5`` task observation clips joint velocities
  to [-10, 10], mamujoco's per-agent observations do not. The adapter keeps
  mamujoco's values for both.
- The factorizations (agent_conf values) are hard-coded per task in
  ``gymnasium_robotics.envs.multiagent_mujoco.obsk.get_parts_and_edges``;
  :data:`MAMUJOCO_AGENT_CONFS` lists them (a test checks the table against it).
  Walker2d has only "2x3" (no "6x1", unlike HARL's own MaMuJoCo copy).

Stepping: the adapter steps mamujoco's single-agent task itself (mapping the
agents' actions with precomputed index arrays) and keeps the task observation it
returns as ``state()``, instead of calling mamujoco's ``step`` + ``state()``,
which compute that observation twice. Where a task's local observations are
exactly entries of its task observation (Ant, HalfCheetah, Humanoid,
HumanoidStandup, Swimmer), they are gathered from it with mamujoco's own
observation index map instead of being rebuilt joint by joint; other tasks use
mamujoco's observation builder. About 1.5x faster per step on this machine
(e.g. Ant 4x2 ~450 us vs ~720 us for RLlib's ParallelPettingZooEnv, which does
not even produce the state). The tests check every supported task against
mamujoco's own ``step`` over long rollouts.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from rllib_mappg.envs.base import COMMON_CONFIG_DEFAULTS, GlobalStateMultiAgentEnv, check_config_keys

__all__ = ["MaMuJoCoEnv", "MAMUJOCO_AGENT_CONFS", "MaMuJoCoParallel", "OBSERVATION_RULES",
           "znorm"]


def znorm(x: np.ndarray) -> np.ndarray:
    """``(x - mean(x)) / std(x)`` over one vector's own entries, as the HAPPO paper's
    code and HARL normalise every observation and state (std 0: centred only)."""
    x = np.asarray(x, dtype=np.float64)
    std = float(x.std())
    return (x - x.mean()) / (std if std > 0 else 1.0)

#: Multi-agent factorizations that mamujoco_v1 accepts, per scenario.
#: Left out: ManySegment* (they write generated XML files into the installed
#: package at construction, which races between parallel env runners),
#: CoupledHalfCheetah (fixed internal time limit, no gymnasium kwargs), and
#: Pusher "3p" (three of its joints share the label "r_wrist_roll_joint", so the
#: order of an agent's observation entries depends on object hashes and differs
#: between env instances, e.g. between env runners).
MAMUJOCO_AGENT_CONFS: dict[str, tuple[str, ...]] = {
    "Ant": ("2x4", "2x4d", "4x2"),
    "HalfCheetah": ("2x3", "6x1"),
    "Hopper": ("3x1",),
    "Humanoid": ("9|8",),
    "HumanoidStandup": ("9|8",),
    "Reacher": ("2x1",),
    "Swimmer": ("2x1",),
    "Walker2d": ("2x3",),
}

# Tasks whose agents' local observations equal task_obs[observation_factorization[agent]]
# (checked by the tests). Walker2d/Hopper clip qvel in the task observation only;
# Reacher has no observation index map.
_INDEXABLE_LOCAL_OBS = frozenset({"Ant", "HalfCheetah", "Humanoid", "HumanoidStandup", "Swimmer"})

#: What ``env_config["observation_rule"]`` may be (see ``MaMuJoCoEnv``).
OBSERVATION_RULES = ("mamujoco", "full", "happo")

_DEFAULTS: dict[str, Any] = {
    "scenario": "Walker2d",
    "agent_conf": "2x3",
    "agent_obsk": 1,
    "observation_rule": "mamujoco",
    "max_episode_steps": 1000,
    "render_mode": None,
    **COMMON_CONFIG_DEFAULTS,
}


class MaMuJoCoParallel:
    """PettingZoo-parallel-API view of a mamujoco_v1 env that steps its task directly.

    Same transitions, rewards and episode ends as ``MultiAgentMujocoEnv.step``;
    ``state()`` returns the task observation of the last reset/step.

    Args:
        par: A ``mamujoco_v1.parallel_env``.
        index_obs: Gather local observations from the task observation with
            mamujoco's ``observation_factorization`` (only valid for the tasks in
            ``_INDEXABLE_LOCAL_OBS``); otherwise use mamujoco's builder.
        full_obs: every agent observes the whole task observation.
        happo: every agent observes ``znorm([task observation, one-hot agent
            id])`` and the state is ``znorm(task observation)`` (the HAPPO paper's
            code and HARL's ``get_obs`` / ``get_state``).
    """

    def __init__(self, par: Any, index_obs: bool, full_obs: bool = False, happo: bool = False) -> None:
        self.par = par
        self.task = par.single_agent_env
        self.possible_agents: list[str] = list(par.possible_agents)
        self.agents: list[str] = []
        self.metadata = par.metadata
        self._n_act = int(self.task.action_space.shape[0])
        self._act_idx = {
            a: np.array([node.act_ids for node in part], dtype=np.intp)
            for a, part in zip(self.possible_agents, par.agent_action_partitions)
        }
        covered = np.sort(np.concatenate(list(self._act_idx.values())))
        if not np.array_equal(covered, np.arange(self._n_act)):
            raise ValueError("mamujoco factorization does not assign every action exactly once.")
        fac = par.observation_factorization if index_obs and not (full_obs or happo) else None
        self._obs_idx = None if fac is None else {a: np.asarray(fac[a], dtype=np.intp) for a in self.possible_agents}
        self._full, self._happo = bool(full_obs or happo), bool(happo)
        n = len(self.possible_agents)
        self._ids = {a: np.eye(n)[i] for i, a in enumerate(self.possible_agents)}
        self._task_dim = int(self.task.observation_space.shape[0])
        self._state: np.ndarray | None = None

    def observation_space(self, agent: str) -> Any:
        if self._full:
            import gymnasium as gym

            dim = self._task_dim + (len(self.possible_agents) if self._happo else 0)
            return gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        return self.par.observation_space(agent)

    def action_space(self, agent: str) -> Any:
        return self.par.action_space(agent)

    def _local_obs(self, task_obs: np.ndarray) -> dict[str, np.ndarray]:
        if self._happo:
            return {a: znorm(np.concatenate([task_obs, one_hot])) for a, one_hot in self._ids.items()}
        if self._full:
            return {a: np.array(task_obs) for a in self.possible_agents}
        if self._obs_idx is None:
            return self.par._get_obs()
        return {a: task_obs[idx] for a, idx in self._obs_idx.items()}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        task_obs, _ = self.task.reset(seed=seed, options=options)
        self._state = task_obs
        self.agents = list(self.possible_agents)
        return self._local_obs(task_obs), {a: {} for a in self.possible_agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("MaMuJoCo episode is over; call reset() first.")
        global_action = np.empty(self._n_act, dtype=np.float64)
        for a, idx in self._act_idx.items():
            try:
                global_action[idx] = actions[a]
            except KeyError:
                raise ValueError(
                    f"Missing action for agent {a!r}; all agents act every step (got {sorted(actions)})."
                ) from None
        task_obs, reward, term, trunc, _ = self.task.step(global_action)
        self._state = task_obs
        reward, term, trunc = float(reward), bool(term), bool(trunc)
        agents = self.possible_agents
        if term or trunc:
            self.agents = []
        return (
            self._local_obs(task_obs),
            {a: reward for a in agents},
            {a: term for a in agents},
            {a: trunc for a in agents},
            {a: {} for a in agents},
        )

    def state(self) -> np.ndarray:
        return znorm(self._state) if self._happo else self._state

    def render(self) -> Any:
        return self.par.render()

    def close(self) -> None:
        self.par.close()


class MaMuJoCoEnv(GlobalStateMultiAgentEnv):
    """Multi-agent MuJoCo (mamujoco_v1) for RLlib with a global state per agent.

    Observations are ``{"obs", "state"}`` dicts (see
    :class:`GlobalStateMultiAgentEnv`); ``"state"`` is the full single-agent
    MuJoCo observation. Actions: one ``Box`` per agent (its joints' torques).

    env_config keys (unknown keys raise ValueError):
        scenario (str, default "Walker2d"): MuJoCo task, one of
            :data:`MAMUJOCO_AGENT_CONFS` (Ant, HalfCheetah, Hopper, Humanoid,
            HumanoidStandup, Reacher, Swimmer, Walker2d).
        agent_conf (str, default "2x3"): factorization into agents, e.g. "2x3"
            (2 agents x 3 joints), "6x1", "2x4", "4x2", "3x1", "9|8"; valid values
            per scenario in :data:`MAMUJOCO_AGENT_CONFS`.
        agent_obsk (int >= 0, default 1): graph distance (in joints) an agent
            observes beyond its own joints (observation_rule "mamujoco" only). None
            is refused: gymnasium-robotics then makes one agent of the whole robot.
        observation_rule (str, default "mamujoco"): "mamujoco" observes as
            gymnasium-robotics builds it from ``agent_obsk``; "full": every agent
            observes the whole task observation (the fully observable setting, the
            state as is); "happo": as the HAPPO
            paper's code and PKU-MARL/HARL do, whatever their agent_obsk says (the
            setting the MAPPG paper follows): every agent observes the whole task
            observation followed by its one-hot agent id, the vector normalised by
            its own mean and std, and the state is the task observation normalised
            the same way (``znorm``). With "full" and "happo" agent_obsk stays
            unset, with "happo" agent_id_in_obs too.
        max_episode_steps (int, default 1000): episode limit in env steps; the
            episode is truncated after it (terminated earlier if the robot
            falls, for tasks with a health check).
        time_in_state (bool, default False): see :class:`GlobalStateMultiAgentEnv`.
        render_mode (str, default None): "rgb_array" makes ``render()`` return the
            current frame (uint8 [480, 480, 3], MuJoCo's offscreen renderer; headless
            machines need ``MUJOCO_GL=egl`` or ``osmesa`` in the environment).
        pad_observations (bool, default False), agent_id_in_obs (bool, default
            False): see :class:`GlobalStateMultiAgentEnv`; agents of e.g.
            HalfCheetah 6x1, Hopper 3x1 and Humanoid 9|8 have unequal obs sizes.

    Attributes:
        team_return_convention (str): per-step team reward = the task's reward,
            which every agent receives (no sum over agents).
        episode_limit (int): ``max_episode_steps``.
        scenario (str), agent_conf (str).
    """

    team_return_convention = (
        "MaMuJoCo: per-step team reward = the single-agent task's reward, which mamujoco "
        "already gives every agent (not summed over agents). Episode return = team return. "
        "RLlib's episode_return_mean sums over agents (= n_agents x team return); read "
        "env_runners/team_episode_return_mean instead."
    )

    def __init__(self, env_config: Mapping[str, Any] | None = None) -> None:
        cfg = check_config_keys(env_config or {}, _DEFAULTS, "mamujoco")
        scenario, agent_conf = cfg["scenario"], cfg["agent_conf"]
        if scenario not in MAMUJOCO_AGENT_CONFS:
            raise ValueError(
                f"Unknown MaMuJoCo scenario {scenario!r}. Valid scenarios: {sorted(MAMUJOCO_AGENT_CONFS)}."
            )
        valid_confs = MAMUJOCO_AGENT_CONFS[scenario]
        if agent_conf not in valid_confs:
            raise ValueError(
                f"Unknown agent_conf {agent_conf!r} for MaMuJoCo scenario {scenario!r}. "
                f"Valid agent_confs for {scenario}: {list(valid_confs)}."
            )
        obsk = cfg["agent_obsk"]
        if obsk is None:
            raise ValueError(
                "env_config['agent_obsk'] None makes gymnasium-robotics' mamujoco one single agent "
                "that moves every joint. For every agent observing the whole robot, set "
                "observation_rule: 'full' (or 'happo': the HAPPO paper's and HARL's normalised "
                "observation with agent ids) and leave agent_obsk unset.")
        if isinstance(obsk, bool) or not isinstance(obsk, (int, np.integer)) or obsk < 0:
            raise ValueError(f"env_config['agent_obsk'] must be an int >= 0, got {obsk!r}.")
        rule = cfg["observation_rule"]
        if rule not in OBSERVATION_RULES:
            raise ValueError(f"env_config['observation_rule'] must be one of {list(OBSERVATION_RULES)}, "
                             f"got {rule!r}.")
        if rule != "mamujoco" and "agent_obsk" in (env_config or {}):
            raise ValueError(
                f"env_config['agent_obsk'] does not apply with observation_rule {rule!r} (every "
                "agent observes the whole robot); leave agent_obsk unset.")
        if rule == "happo" and cfg["agent_id_in_obs"]:
            raise ValueError("observation_rule 'happo' already ends each observation with the "
                             "agent's one-hot id; leave agent_id_in_obs unset.")
        limit = cfg["max_episode_steps"]
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(f"env_config['max_episode_steps'] must be a positive int, got {limit!r}.")

        if cfg["render_mode"] not in (None, "rgb_array"):
            raise ValueError(
                f"env_config['render_mode'] must be None or 'rgb_array', got {cfg['render_mode']!r} "
                "('rgb_array': env.render() returns the frame, rendered offscreen; on a "
                "machine without a display set MUJOCO_GL=egl, or osmesa)."
            )

        from gymnasium_robotics import mamujoco_v1

        try:
            par_env = mamujoco_v1.parallel_env(
                scenario, agent_conf, agent_obsk=int(obsk) if rule == "mamujoco" else 0,
                max_episode_steps=int(limit),
                render_mode=cfg["render_mode"],
            )
        except Exception as err:  # mamujoco raises bare Exception for bad configs
            raise ValueError(
                f"mamujoco_v1 could not build scenario={scenario!r}, agent_conf={agent_conf!r}: {err}. "
                f"Valid agent_confs for {scenario}: {list(valid_confs)}."
            ) from err

        self.scenario = scenario
        self.agent_conf = agent_conf
        super().__init__(
            MaMuJoCoParallel(par_env, index_obs=scenario in _INDEXABLE_LOCAL_OBS,
                             full_obs=rule != "mamujoco", happo=rule == "happo"),
            pad_observations=cfg["pad_observations"],
            agent_id_in_obs=cfg["agent_id_in_obs"],
            time_in_state=cfg["time_in_state"],
            episode_limit=int(limit),
        )

    def _team_reward(self, rewards: Mapping[str, float]) -> float:
        # All agents carry the same number: take one, do not sum.
        for r in rewards.values():
            return float(r)
        return 0.0
