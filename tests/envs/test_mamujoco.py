"""Tests for the MaMuJoCo adapter (rllib_mappg.envs.mamujoco)."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_mappg.envs import GlobalStateMultiAgentEnv, MaMuJoCoEnv, make_env, register_envs
from rllib_mappg.envs.mamujoco import MAMUJOCO_AGENT_CONFS

# (scenario, agent_conf, local obs dims, action dims, state dim) for agent_obsk=1.
SHAPE_CASES = [
    ("Walker2d", "2x3", [12, 12], [3, 3], 17),
    ("HalfCheetah", "2x3", [12, 12], [3, 3], 17),
    ("HalfCheetah", "6x1", [9, 9, 8, 9, 9, 8], [1] * 6, 17),
    ("Ant", "2x4", [63, 63], [4, 4], 105),
    ("Ant", "4x2", [42, 42, 42, 42], [2] * 4, 105),
    ("Hopper", "3x1", [8, 9, 8], [1, 1, 1], 11),
    ("Humanoid", "9|8", [242, 170], [9, 8], 348),
]


def _raw(scenario, agent_conf, **kwargs):
    from gymnasium_robotics import mamujoco_v1

    return mamujoco_v1.parallel_env(scenario, agent_conf, agent_obsk=1, **kwargs)


@pytest.mark.parametrize("scenario,conf,obs_dims,act_dims,state_dim", SHAPE_CASES, ids=lambda x: str(x))
def test_shapes_dtypes_state_and_reward(scenario, conf, obs_dims, act_dims, state_dim):
    env = MaMuJoCoEnv({"scenario": scenario, "agent_conf": conf})
    ref = _raw(scenario, conf)
    assert isinstance(env, GlobalStateMultiAgentEnv)
    agents = [f"agent_{i}" for i in range(len(obs_dims))]
    assert env.possible_agents == agents
    assert env.state_dim == state_dim
    assert [env.action_spaces[a].shape[0] for a in agents] == act_dims

    obs, infos = env.reset(seed=3)
    ref_obs, _ = ref.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(2):
        state0 = obs["agent_0"]["state"]
        np.testing.assert_array_equal(state0, ref.state().astype(np.float32))
        for a, d in zip(agents, obs_dims):
            o = obs[a]
            assert o["obs"].dtype == np.float32 and o["state"].dtype == np.float32
            assert o["obs"].shape == (d,) and o["state"].shape == (state_dim,)
            assert env.observation_spaces[a].contains(o)
            assert o["state"] is state0 and not state0.flags.writeable
            np.testing.assert_array_equal(o["obs"], ref_obs[a].astype(np.float32))
        actions = {a: rng.uniform(-0.4, 0.4, env.action_spaces[a].shape).astype(np.float32) for a in agents}
        obs, rew, terms, truncs, infos = env.step(actions)
        ref_obs, ref_rew, *_ = ref.step(actions)
        # mamujoco gives every agent the task reward; the team reward is that, not a sum.
        assert len(set(ref_rew.values())) == 1
        assert all(rew[a] == pytest.approx(float(ref_rew["agent_0"]), abs=1e-12) for a in agents)
        assert all(infos[a] == {} for a in agents)
        assert terms["__all__"] is False and truncs["__all__"] is False


ALL_CONFS = [(sc, conf) for sc, confs in MAMUJOCO_AGENT_CONFS.items() for conf in confs]


@pytest.mark.parametrize("scenario,conf", ALL_CONFS, ids=lambda x: str(x))
def test_matches_mamujoco_step_over_long_rollouts(scenario, conf):
    """The adapter's direct task stepping == mamujoco's own step(), incl. episode ends."""
    env = MaMuJoCoEnv({"scenario": scenario, "agent_conf": conf, "max_episode_steps": 60})
    ref = _raw(scenario, conf, max_episode_steps=60)
    rng = np.random.default_rng(7)
    seed = 0
    obs, _ = env.reset(seed=seed)
    ref_obs, _ = ref.reset(seed=seed)
    episodes = 0
    for _ in range(150):
        for a in env.possible_agents:
            np.testing.assert_array_equal(obs[a]["obs"], ref_obs[a].astype(np.float32))
            np.testing.assert_array_equal(obs[a]["state"], ref.state().astype(np.float32))
        high = {a: env.action_spaces[a].high for a in env.possible_agents}
        actions = {a: (rng.uniform(-1.0, 1.0, h.shape) * h).astype(np.float32) for a, h in high.items()}
        obs, rew, terms, truncs, _ = env.step(actions)
        ref_obs, ref_rew, ref_terms, ref_truncs, _ = ref.step(actions)
        for a in env.possible_agents:
            assert rew[a] == float(ref_rew[a])
            assert terms[a] == bool(ref_terms[a])
            assert truncs[a] == (bool(ref_truncs[a]) and not bool(ref_terms[a]))
        if terms["__all__"] or truncs["__all__"]:
            assert ref.agents == [] and env.agents == []
            episodes += 1
            seed += 1
            obs, _ = env.reset(seed=seed)
            ref_obs, _ = ref.reset(seed=seed)
    assert episodes >= 2


def test_padding_and_agent_id_make_spaces_equal():
    env = MaMuJoCoEnv({"scenario": "HalfCheetah", "agent_conf": "6x1", "pad_observations": True, "agent_id_in_obs": True})
    plain = MaMuJoCoEnv({"scenario": "HalfCheetah", "agent_conf": "6x1"})
    spaces = [env.observation_spaces[a] for a in env.possible_agents]
    assert all(s == spaces[0] for s in spaces) and spaces[0]["obs"].shape == (9 + 6,)
    obs, _ = env.reset(seed=1)
    ref, _ = plain.reset(seed=1)
    for i, a in enumerate(env.possible_agents):
        o = obs[a]["obs"]
        n = plain.local_obs_dims[a]
        assert o.dtype == np.float32
        np.testing.assert_array_equal(o[:n], ref[a]["obs"])
        np.testing.assert_array_equal(o[n:9], 0.0)
        np.testing.assert_array_equal(o[9:], np.eye(6, dtype=np.float32)[i])
        assert env.observation_spaces[a].contains(obs[a])


def test_truncation_at_max_episode_steps():
    env = MaMuJoCoEnv({"scenario": "HalfCheetah", "agent_conf": "2x3", "max_episode_steps": 5})
    assert env.episode_limit == 5
    zero = {a: np.zeros(3, np.float32) for a in env.possible_agents}
    for _ in range(2):
        env.reset(seed=0)
        for t in range(5):
            obs, rew, terms, truncs, _ = env.step(zero)
            done = t == 4
            assert truncs["__all__"] is done and terms["__all__"] is False
            assert all(truncs[a] is done for a in env.possible_agents)
            assert set(obs) == set(env.possible_agents)
        assert env.agents == []
        with pytest.raises(RuntimeError):
            env.step(zero)


def test_termination_when_robot_falls():
    env = MaMuJoCoEnv({"scenario": "Hopper", "agent_conf": "3x1"})
    env.reset(seed=0)
    push = {a: np.ones(1, np.float32) for a in env.possible_agents}
    for _ in range(1000):
        obs, rew, terms, truncs, _ = env.step(push)
        if terms["__all__"] or truncs["__all__"]:
            break
    assert terms["__all__"] is True and truncs["__all__"] is False
    assert all(terms[a] and not truncs[a] for a in env.possible_agents)


def test_agent_conf_table_matches_mamujoco():
    from gymnasium_robotics.envs.multiagent_mujoco.obsk import get_parts_and_edges

    for scenario, confs in MAMUJOCO_AGENT_CONFS.items():
        for conf in confs:
            parts, edges, _ = get_parts_and_edges(scenario, conf)
            assert len(parts) >= 2, (scenario, conf)
            # Unique joint labels: mamujoco orders observation entries by label, so
            # a tie would make the order differ between env instances (as Pusher's does).
            nodes = {n for p in parts for n in p} | {n for e in edges for n in e.nodes}
            assert len({n.label for n in nodes}) == len(nodes), (scenario, conf)
        with pytest.raises(Exception):
            get_parts_and_edges(scenario, "7x7")


@pytest.mark.parametrize("scenario", ["HumanoidStandup", "Reacher", "Swimmer", "Ant"])
def test_other_table_entries_build(scenario):
    conf = MAMUJOCO_AGENT_CONFS[scenario][-1]
    env = MaMuJoCoEnv({"scenario": scenario, "agent_conf": conf, "max_episode_steps": 3})
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step({a: env.action_spaces[a].sample() for a in env.possible_agents})
    assert all(env.observation_spaces[a].contains(obs[a]) for a in env.possible_agents)


@pytest.mark.parametrize(
    "cfg,needles",
    [
        ({"scenario": "Cartpole"}, ["Walker2d", "HalfCheetah", "Ant", "Hopper", "Humanoid"]),
        ({"scenario": "Pusher", "agent_conf": "3p"}, ["Valid scenarios"]),
        ({"scenario": "Walker2d", "agent_conf": "6x1"}, ["6x1", "['2x3']"]),
        ({"scenario": "Ant", "agent_conf": "3x3"}, ["'2x4'", "'2x4d'", "'4x2'"]),
        ({"scenario": "HalfCheetah", "agent_conf": "2x3", "episode_limit": 10}, ["episode_limit", "max_episode_steps"]),
        ({"agent_obsk": -1}, ["agent_obsk"]),
        ({"max_episode_steps": 0}, ["max_episode_steps"]),
    ],
)
def test_bad_config_raises_value_error(cfg, needles):
    with pytest.raises(ValueError) as info:
        MaMuJoCoEnv(cfg)
    for needle in needles:
        assert needle in str(info.value)


def test_defaults_and_registry():
    from ray.tune.registry import ENV_CREATOR, _global_registry

    env = make_env("mamujoco", None)
    assert (env.scenario, env.agent_conf, env.episode_limit) == ("Walker2d", "2x3", 1000)
    assert "not summed" in env.team_return_convention
    register_envs()
    env = _global_registry.get(ENV_CREATOR, "mamujoco")({"scenario": "Hopper", "agent_conf": "3x1"})
    assert isinstance(env, MaMuJoCoEnv) and len(env.possible_agents) == 3


def test_rllib_env_checker():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    check_multiagent_environments(MaMuJoCoEnv({"scenario": "HalfCheetah", "agent_conf": "6x1"}))


def test_full_and_happo_observation_rules_over_a_rollout():
    """'full': every agent sees the task observation; 'happo': it followed by the
    agent's one-hot id, normalised by its own mean and std (the HAPPO paper's code
    and HARL's get_obs), the state normalised the same way (their get_state)."""
    from rllib_mappg.envs.mamujoco import znorm

    def z(x):
        return (x - x.mean()) / x.std()

    full = MaMuJoCoEnv({"scenario": "Walker2d", "observation_rule": "full"})
    happo = MaMuJoCoEnv({"scenario": "Walker2d", "observation_rule": "happo"})
    assert full.observation_space["agent_0"]["obs"].shape == (17,)
    assert happo.observation_space["agent_1"]["obs"].shape == (19,)
    rng = np.random.default_rng(0)
    obs_f, _ = full.reset(seed=3)
    obs_h, _ = happo.reset(seed=3)
    for t in range(40):
        task = full.par_env.task.unwrapped._get_obs()
        for i, agent in enumerate(full.agents):
            np.testing.assert_allclose(obs_f[agent]["obs"], task, rtol=1e-6, atol=1e-6)
            one_hot = np.eye(2)[i]
            np.testing.assert_allclose(obs_h[agent]["obs"], z(np.concatenate([task, one_hot])),
                                       rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(obs_h[agent]["state"], z(task), rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(obs_f[agent]["state"], task, rtol=1e-6, atol=1e-6)
        actions = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in full.agents}
        obs_f, rew_f, term_f, trunc_f, _ = full.step(actions)
        obs_h, rew_h, term_h, trunc_h, _ = happo.step(actions)
        assert rew_f == rew_h and term_f == term_h
        if term_f["__all__"]:
            break
    assert np.all(znorm(np.zeros(3)) == 0)  # a constant vector is centred, not divided by 0


@pytest.mark.parametrize("cfg, needle", [
    ({"agent_obsk": None}, "one single agent that moves every joint"),
    ({"observation_rule": "happo", "agent_obsk": 1}, "does not apply with observation_rule 'happo'"),
    ({"observation_rule": "full", "agent_obsk": 0}, "does not apply with observation_rule 'full'"),
    ({"observation_rule": "happo", "agent_id_in_obs": True}, "already ends each observation"),
    ({"observation_rule": "harl"}, "must be one of ['mamujoco', 'full', 'happo']"),
    ({"render_mode": "human"}, "must be None or 'rgb_array'"),
])
def test_observation_options_say_what_to_change(cfg, needle):
    with pytest.raises(ValueError) as e:
        MaMuJoCoEnv({"scenario": "Walker2d", **cfg})
    assert needle in str(e.value)
