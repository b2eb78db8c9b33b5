"""Tests for the MPE adapter (rllib_mappg.envs.mpe) and the env registry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.utils.conversions import aec_to_parallel

from rllib_mappg.envs import ENV_CREATORS, GlobalStateMultiAgentEnv, MPEEnv, make_env, register_envs
from rllib_mappg.envs.mpe import make_raw_mpe

SPREAD = "simple_spread_v3"
SL = "simple_speaker_listener_v4"
REF = "simple_reference_v3"

# (env_config, expected local obs dims per agent, expected state dim)
SHAPE_CASES = [
    ({"scenario": SPREAD, "N": 3}, {f"agent_{i}": 18 for i in range(3)}, 54),
    ({"scenario": SPREAD, "N": 6}, {f"agent_{i}": 36 for i in range(6)}, 216),
    ({"scenario": SPREAD, "N": 8}, {f"agent_{i}": 48 for i in range(8)}, 384),
    ({"scenario": SL}, {"speaker_0": 3, "listener_0": 11}, 14),
    ({"scenario": REF}, {"agent_0": 21, "agent_1": 21}, 42),
]



def _assert_same_obs(env, obs, ref_obs, ref):
    """Every agent's local obs and the global state equal the reference env's."""
    for a in env.possible_agents:
        np.testing.assert_array_equal(obs[a]["obs"], ref_obs[a])
        np.testing.assert_array_equal(obs[a]["state"], ref.state())

def _random_actions(env, rng):
    return {a: int(rng.integers(env.action_spaces[a].n)) for a in env.possible_agents}


def _mpe2_parallel(scenario, **kwargs):
    """The official mpe2 parallel env (PettingZoo's aec_to_parallel + wrappers)."""
    import importlib

    mod = importlib.import_module(f"mpe2.{scenario}")
    return mod.parallel_env(continuous_actions=False, dynamic_rescaling=False, **kwargs)


@pytest.mark.parametrize("backend", ["mpe2", "numpy"])
@pytest.mark.parametrize("cfg,obs_dims,state_dim", SHAPE_CASES, ids=lambda x: str(x))
def test_shapes_dtypes_and_state(cfg, obs_dims, state_dim, backend):
    env = MPEEnv({**cfg, "backend": backend})
    assert isinstance(env, GlobalStateMultiAgentEnv)
    assert env.possible_agents == list(obs_dims)
    assert env.state_dim == state_dim
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=1)
    for step in range(2):
        assert set(obs) == set(env.possible_agents)
        state0 = obs[env.possible_agents[0]]["state"]
        # state() of the env itself (mpe2 recomputes every observation there).
        raw = env.par_env.raw if backend == "mpe2" else env.par_env
        np.testing.assert_array_equal(state0, raw.state())
        for a, o in obs.items():
            assert o["obs"].dtype == np.float32 and o["state"].dtype == np.float32
            assert o["obs"].shape == (obs_dims[a],)
            assert o["state"].shape == (state_dim,)
            assert env.observation_spaces[a].contains(o), a
            assert env.get_observation_space(a).contains(o)
            # One shared, read-only state array per step.
            assert o["state"] is state0
            assert not o["state"].flags.writeable
        assert all(isinstance(i, dict) for i in infos.values())
        obs, rewards, terms, truncs, infos = env.step(_random_actions(env, rng))
        assert len(set(rewards.values())) == 1
        assert terms["__all__"] is False and truncs["__all__"] is False
        assert obs[env.possible_agents[0]]["state"] is not state0


def test_state_equals_concatenated_local_obs():
    env = MPEEnv({"scenario": SPREAD, "N": 3})
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(
        obs["agent_0"]["state"], np.concatenate([obs[a]["obs"] for a in env.possible_agents])
    )


def test_padding_and_agent_id():
    env = MPEEnv({"scenario": SL, "pad_observations": True, "agent_id_in_obs": True})
    spaces = [env.observation_spaces[a]["obs"] for a in env.possible_agents]
    assert spaces[0] == spaces[1] and spaces[0].shape == (13,)  # max(3, 11) + 2 agents
    plain = MPEEnv({"scenario": SL})
    obs, _ = env.reset(seed=5)
    ref, _ = plain.reset(seed=5)
    spk, lis = obs["speaker_0"]["obs"], obs["listener_0"]["obs"]
    np.testing.assert_array_equal(spk[:3], ref["speaker_0"]["obs"])
    np.testing.assert_array_equal(spk[3:11], np.zeros(8, np.float32))
    np.testing.assert_array_equal(spk[11:], [1.0, 0.0])
    np.testing.assert_array_equal(lis[:11], ref["listener_0"]["obs"])
    np.testing.assert_array_equal(lis[11:], [0.0, 1.0])
    for a in env.possible_agents:
        assert obs[a]["obs"].dtype == np.float32
        assert env.observation_spaces[a].contains(obs[a])

    # Agent id alone keeps sizes; padding alone equalises them.
    only_id = MPEEnv({"scenario": SPREAD, "agent_id_in_obs": True})
    assert only_id.observation_spaces["agent_2"]["obs"].shape == (18 + 3,)
    only_pad = MPEEnv({"scenario": SL, "pad_observations": True})
    assert only_pad.observation_spaces["speaker_0"]["obs"].shape == (11,)


def _original_spread_team_reward(world) -> float:
    """On-policy's Spread reward summed over agents, straight from the world state."""
    agents = world.agents
    pos = np.array([a.state.p_pos for a in agents])
    lms = np.array([lm.state.p_pos for lm in world.landmarks])
    g = -np.linalg.norm(pos[:, None] - lms[None], axis=-1).min(axis=0).sum()
    size = np.array([a.size for a in agents])
    overlaps = (np.linalg.norm(pos[:, None] - pos[None], axis=-1) < size[:, None] + size[None]).sum()
    return len(agents) * g - overlaps  # overlaps include every agent with itself


def _original_reference_team_reward(world) -> float:
    return -sum(float(np.sum(np.square(a.goal_a.state.p_pos - a.goal_b.state.p_pos))) for a in world.agents)


def _original_sl_team_reward(world) -> float:
    a = world.agents[0]
    return -2.0 * float(np.sum(np.square(a.goal_a.state.p_pos - a.goal_b.state.p_pos)))


@pytest.mark.parametrize(
    "cfg,combine,from_world",
    [
        ({"scenario": SPREAD, "N": 3}, lambda r, n: 2.0 * sum(r) - n, _original_spread_team_reward),
        ({"scenario": SPREAD, "N": 6}, lambda r, n: 2.0 * sum(r) - n, _original_spread_team_reward),
        ({"scenario": REF}, lambda r, n: -sum(x * x for x in r), _original_reference_team_reward),
        ({"scenario": SL}, lambda r, n: sum(r), _original_sl_team_reward),
    ],
    ids=["spread3", "spread6", "reference", "speaker_listener"],
)
def test_original_variant_matches_reference_env(cfg, combine, from_world):
    """Adapter == PettingZoo's own parallel wrapper around the same (patched) raw env."""
    env = MPEEnv(cfg)
    raw = make_raw_mpe(cfg["scenario"], N=cfg.get("N", 3))
    ref = aec_to_parallel(raw)
    n = len(env.possible_agents)
    rng = np.random.default_rng(11)
    for episode in range(2):
        obs, _ = env.reset(seed=100 + episode)
        ref_obs, _ = ref.reset(seed=100 + episode)
        for t in range(25):
            _assert_same_obs(env, obs, ref_obs, ref)
            actions = _random_actions(env, rng)
            obs, rew, terms, truncs, _ = env.step(actions)
            ref_obs, ref_rew, ref_terms, ref_truncs, _ = ref.step(actions)
            team = combine([ref_rew[a] for a in env.possible_agents], n)
            assert set(rew) == set(env.possible_agents)
            for a in env.possible_agents:
                assert rew[a] == pytest.approx(team, abs=1e-9)
            assert rew[env.possible_agents[0]] == pytest.approx(from_world(raw.world), abs=1e-9)
            assert truncs["__all__"] is (t == 24) and terms["__all__"] is False
            assert all(ref_truncs.values()) is (t == 24)
        assert ref.agents == [] and env.agents == []


@pytest.mark.parametrize("scenario,kwargs", [(SPREAD, {"N": 3}), (REF, {}), (SL, {})])
def test_mpe2_variant_matches_official_parallel_env(scenario, kwargs):
    """variant='mpe2' reproduces mpe2.<scenario>.parallel_env exactly; team reward = sum."""
    cfg = {"scenario": scenario, "variant": "mpe2", **kwargs}
    lr = {"local_ratio": 0.3} if scenario != SL else {}
    env = MPEEnv({**cfg, **lr})
    ref = _mpe2_parallel(scenario, max_cycles=25, **kwargs, **lr)
    rng = np.random.default_rng(2)
    obs, _ = env.reset(seed=9)
    ref_obs, _ = ref.reset(seed=9)
    for t in range(25):
        _assert_same_obs(env, obs, ref_obs, ref)
        actions = _random_actions(env, rng)
        obs, rew, terms, truncs, _ = env.step(actions)
        ref_obs, ref_rew, _, ref_truncs, _ = ref.step(actions)
        for a in env.possible_agents:
            assert rew[a] == pytest.approx(sum(ref_rew.values()), abs=1e-12)
        assert truncs["__all__"] is (t == 24)
    assert ref.agents == []


def test_original_physics_and_landmark_spawn():
    # Speaker-Listener has no collisions: with zero initial velocity, the original
    # integrator moves the listener on the first step (dt * dt * accel = 0.05),
    # mpe2's integrator only on the second.
    moved = {}
    for variant in ("original", "mpe2"):
        env = MPEEnv({"scenario": SL, "variant": variant, "backend": "mpe2"})
        env.reset(seed=0)
        listener = env.par_env.raw.world.agents[1]
        p0 = listener.state.p_pos.copy()
        env.step({"speaker_0": 0, "listener_0": 2})  # mpe2: action 2 = +x
        moved[variant] = listener.state.p_pos - p0
    np.testing.assert_allclose(moved["original"], [0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(moved["mpe2"], [0.0, 0.0], atol=1e-12)

    # Original Spread spawns landmarks at 0.8 x mpe2's draws (same random numbers).
    orig = MPEEnv({"scenario": SPREAD, "N": 3, "backend": "mpe2"})
    plain = MPEEnv({"scenario": SPREAD, "N": 3, "variant": "mpe2", "backend": "mpe2"})
    for seed in range(5):
        orig.reset(seed=seed)
        plain.reset(seed=seed)
        for lo, lp in zip(orig.par_env.raw.world.landmarks, plain.par_env.raw.world.landmarks):
            np.testing.assert_allclose(lo.state.p_pos, 0.8 * lp.state.p_pos, rtol=0, atol=1e-15)
        for ao, ap in zip(orig.par_env.raw.world.agents, plain.par_env.raw.world.agents):
            np.testing.assert_array_equal(ao.state.p_pos, ap.state.p_pos)


def test_episode_truncates_after_max_cycles():
    for cfg, limit in (({"scenario": SPREAD}, 25), ({"scenario": REF, "max_cycles": 5}, 5)):
        env = MPEEnv(cfg)
        assert env.episode_limit == limit
        rng = np.random.default_rng(0)
        for _ in range(2):  # a second episode after reset works the same
            env.reset()
            assert env.agents == env.possible_agents
            for t in range(limit):
                obs, rew, terms, truncs, infos = env.step(_random_actions(env, rng))
                done = t == limit - 1
                assert truncs["__all__"] is done and terms["__all__"] is False
                assert all(truncs[a] is done for a in env.possible_agents)
                assert set(obs) == set(rew) == set(infos) == set(env.possible_agents)
            assert env.agents == []
            with pytest.raises(RuntimeError):
                env.step(_random_actions(env, rng))


def test_seeding_is_deterministic():
    def rollout(seed):
        env = MPEEnv({"scenario": SPREAD, "N": 3})
        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=seed)
        out = [obs["agent_0"]["state"]]
        for _ in range(5):
            obs, *_ = env.step(_random_actions(env, rng))
            out.append(obs["agent_0"]["state"])
        return np.stack(out)

    np.testing.assert_array_equal(rollout(4), rollout(4))
    assert not np.array_equal(rollout(4), rollout(5))


def test_rllib_env_checker():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    for cfg in ({"scenario": SPREAD}, {"scenario": SL, "pad_observations": True, "agent_id_in_obs": True}):
        check_multiagent_environments(MPEEnv(cfg))


def test_team_return_convention_is_documented():
    assert "2 * sum_i r_i - N" in MPEEnv({"scenario": SPREAD}).team_return_convention
    assert "r_i^2" in MPEEnv({"scenario": REF}).team_return_convention
    assert "sum_i r_i" in MPEEnv({"scenario": SPREAD, "variant": "mpe2"}).team_return_convention
    assert isinstance(GlobalStateMultiAgentEnv.team_return_convention, str)


@pytest.mark.parametrize(
    "cfg,needles",
    [
        ({"scenario": "simple_tag_v3"}, [SPREAD, SL, REF]),
        ({"scenario": SPREAD, "n_agents": 3}, ["n_agents", "'N'", "'max_cycles'", "'pad_observations'"]),
        ({"scenario": SPREAD, "continuous_actions": True}, ["continuous_actions", "Valid keys"]),
        ({"variant": "new"}, ["original", "mpe2"]),
        ({"scenario": SL, "N": 3}, ["exactly 2 agents"]),
        ({"scenario": SPREAD, "local_ratio": 0.5}, ["variant='mpe2'"]),
        ({"scenario": SL, "variant": "mpe2", "local_ratio": 0.5}, ["only applies to"]),
        ({"scenario": SPREAD, "variant": "mpe2", "local_ratio": 1.5}, ["[0, 1]"]),
        ({"scenario": SPREAD, "N": 0}, ["N"]),
        ({"scenario": SPREAD, "max_cycles": 0}, ["max_cycles"]),
        ({"pad_observations": "yes"}, ["pad_observations"]),
        ({"scenario": SPREAD, "variant": "mpe2", "local_ratio": "half"}, ["local_ratio", "'half'"]),
        ({"dynamic_rescaling": "yes"}, ["'dynamic_rescaling'] must be a bool"]),
    ],
)
def test_bad_config_raises_value_error(cfg, needles):
    with pytest.raises(ValueError) as info:
        MPEEnv(cfg)
    for needle in needles:
        assert needle in str(info.value)


def test_spread_accepts_other_n():
    env = MPEEnv({"scenario": SPREAD, "N": 2})
    assert env.possible_agents == ["agent_0", "agent_1"] and env.state_dim == 2 * 12


def test_speaker_listener_accepts_n_2():
    assert MPEEnv({"scenario": SL, "N": 2}).n_agents == 2


def test_make_env_and_registry():
    from ray.rllib.env.env_context import EnvContext
    from ray.tune.registry import ENV_CREATOR, _global_registry

    assert ENV_CREATORS["mpe"] is MPEEnv
    env = make_env("mpe", {"scenario": REF})
    assert isinstance(env, MPEEnv) and env.scenario == REF
    assert isinstance(make_env("mpe", None), MPEEnv)
    with pytest.raises(ValueError) as info:
        make_env("smac", {})
    assert "mamujoco" in str(info.value) and "mpe" in str(info.value)

    register_envs()
    register_envs()  # idempotent
    for name in ("mpe", "mamujoco"):
        assert _global_registry.contains(ENV_CREATOR, name)
    creator = _global_registry.get(ENV_CREATOR, "mpe")
    ctx = EnvContext({"scenario": SPREAD, "N": 6}, worker_index=1, num_workers=2)
    env = creator(ctx)
    assert isinstance(env, MPEEnv) and len(env.possible_agents) == 6
    assert isinstance(creator({}), MPEEnv)


def test_bad_actions_raise_without_corrupting_the_step():
    env = MPEEnv({"scenario": SPREAD, "N": 3})
    twin = MPEEnv({"scenario": SPREAD, "N": 3})
    env.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match="Missing action"):
        env.step({"agent_0": 1, "agent_1": 2})
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step({"agent_0": 1, "agent_1": 2, "agent_2": 5})
    good = {"agent_0": np.int64(1), "agent_1": np.int64(2), "agent_2": np.int64(3)}
    a = env.step(good)
    b = twin.step(good)
    np.testing.assert_array_equal(a[0]["agent_0"]["state"], b[0]["agent_0"]["state"])
    assert a[1] == b[1]


def test_base_wraps_any_pettingzoo_parallel_env():
    """The generic path: a stock PettingZoo parallel env, state() from the env itself."""
    par = _mpe2_parallel(SL, max_cycles=4)
    env = GlobalStateMultiAgentEnv(par, pad_observations=True)
    assert env.state_dim == 14
    assert env.observation_spaces["speaker_0"] == env.observation_spaces["listener_0"]
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for t in range(4):
        np.testing.assert_array_equal(obs["listener_0"]["state"], par.state())
        assert all(env.observation_spaces[a].contains(o) for a, o in obs.items())
        obs, rew, terms, truncs, _ = env.step(_random_actions(env, rng))
        assert rew["speaker_0"] == rew["listener_0"]
        assert truncs["__all__"] is (t == 3) and terms["__all__"] is False
    assert par.agents == [] and env.agents == []


@pytest.mark.parametrize("backend", ["numpy", "mpe2"])
def test_factored_reference_actions_step_as_mpe2s_joint_index(backend):
    # A (move, word) pair is mpe2's index move + 5 * word: the same episode either way.
    ref = "simple_reference_v3"
    factored = MPEEnv({"scenario": ref, "factored_actions": True, "backend": backend})
    joint = MPEEnv({"scenario": ref, "backend": backend})
    assert factored.action_spaces == {a: gym.spaces.MultiDiscrete([5, 10]) for a in factored.possible_agents}
    assert joint.action_spaces == {a: gym.spaces.Discrete(50) for a in joint.possible_agents}
    factored.reset(seed=3)
    joint.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(24):  # the 25th step ends the episode
        pairs = {a: rng.integers([5, 10]) for a in factored.possible_agents}
        f = factored.step(pairs)
        j = joint.step({a: int(p[0] + 5 * p[1]) for a, p in pairs.items()})
        for a in pairs:
            np.testing.assert_array_equal(f[0][a]["obs"], j[0][a]["obs"])
        assert f[1] == j[1]
    with pytest.raises(ValueError, match=r"outside its MultiDiscrete\(\[5, 10\]\).*factored_actions"):
        factored.step({"agent_0": np.array([5, 0]), "agent_1": np.array([0, 0])})


def test_factored_actions_leave_agents_that_only_move_or_only_speak_alone():
    env = MPEEnv({"scenario": "simple_speaker_listener_v4", "factored_actions": True})
    assert env.action_spaces == {"speaker_0": gym.spaces.Discrete(3), "listener_0": gym.spaces.Discrete(5)}
    with pytest.raises(ValueError, match=r"factored_actions'\] must be a bool"):
        MPEEnv({"scenario": SPREAD, "factored_actions": "yes"})
