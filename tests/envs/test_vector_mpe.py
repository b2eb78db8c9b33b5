"""The numpy MPE (rllib_mappg.envs.vector_mpe) against the package's mpe2-backed MPE env.

Equivalence is checked through the env adapters users get (``MPEEnv`` with
``backend="mpe2"`` on one side, ``VectorMPEEnv`` / ``backend="numpy"`` on the other):
observations, global state, team reward and episode flags, step by step.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rllib_mappg.envs import MPEEnv, make_env
from rllib_mappg.envs.mpe import make_raw_mpe, make_vector_mpe_world, parse_mpe_config
from rllib_mappg.envs.vector_mpe_env import VectorMPEEnv, make_vector_env

SPREAD = "simple_spread_v3"
SL = "simple_speaker_listener_v4"
REF = "simple_reference_v3"
TOL = dict(rtol=0, atol=1e-6)

SCENARIOS = [
    {"scenario": SPREAD, "N": 3},
    {"scenario": SPREAD, "N": 6},
    {"scenario": SPREAD, "N": 8},
    {"scenario": SL},
    {"scenario": REF},
]


def _move_towards(rel: np.ndarray) -> int:
    """The discrete move (1: -x, 2: +x, 3: -y, 4: +y) along rel's larger component."""
    if abs(rel[0]) >= abs(rel[1]):
        return 2 if rel[0] > 0 else 1
    return 4 if rel[1] > 0 else 3


def scripted_actions(env: MPEEnv, obs: dict, rng: np.random.Generator) -> dict:
    """Purposeful play: Spread agents all head for landmark 0 (so they collide), the
    speaker names the goal and the listener follows it, Reference agents head for
    their goal colour's landmark and say its index."""
    acts = {}
    if env.scenario == SPREAD:
        for a in env.possible_agents:
            acts[a] = _move_towards(obs[a]["obs"][4:6])
    elif env.scenario == SL:
        acts["speaker_0"] = int(np.argmax(obs["speaker_0"]["obs"]))
        lo = obs["listener_0"]["obs"]
        said = lo[8:11]
        goal = int(np.argmax(said)) if said.any() else 0
        acts["listener_0"] = _move_towards(lo[2 + 2 * goal:4 + 2 * goal])
    else:
        for a in env.possible_agents:
            o = obs[a]["obs"]
            goal = int(np.argmax(o[8:11]))
            acts[a] = _move_towards(o[2 + 2 * goal:4 + 2 * goal]) + 5 * goal
    return acts


def random_actions(env: MPEEnv, obs: dict, rng: np.random.Generator) -> dict:
    return {a: int(rng.integers(env.action_spaces[a].n)) for a in env.possible_agents}


def assert_same_step(ref_out, vec_out, where, read_only=True):
    obs_r, obs_v = ref_out[0], vec_out[0]
    assert list(obs_r) == list(obs_v), where
    for a in obs_r:
        for key in ("obs", "state"):
            assert obs_v[a][key].dtype == np.float32 and obs_v[a][key].shape == obs_r[a][key].shape
            np.testing.assert_allclose(obs_v[a][key], obs_r[a][key], **TOL, err_msg=f"{where} {a} {key}")
        # (SyncVectorMultiAgentEnv's reset and step deep-copy, which drops the flag.)
        assert not read_only or not obs_v[a]["state"].flags.writeable
    if len(ref_out) == 5:
        for a, r in ref_out[1].items():
            assert vec_out[1][a] == pytest.approx(r, abs=1e-6), f"{where} reward {a}"
        assert ref_out[2] == vec_out[2], f"{where} terminateds"
        assert ref_out[3] == vec_out[3], f"{where} truncateds"


@pytest.mark.parametrize("policy", [random_actions, scripted_actions], ids=["random", "scripted"])
@pytest.mark.parametrize("cfg", SCENARIOS, ids=lambda c: f"{c['scenario']}-{c.get('N', 2)}")
def test_200_episodes_step_for_step_like_mpe2(cfg, policy):
    """200 episodes of mpe2 (one after another) and the same 200 as the sub-envs of one
    vector env, from the same seeds: same layouts, observations, states, rewards, flags."""
    episodes, seed0 = 200, 1000
    ref = MPEEnv({**cfg, "backend": "mpe2"})
    rng = np.random.default_rng(0)
    recorded = []  # per episode: [(reset obs, infos), (step outputs)...], actions
    for ep in range(episodes):
        out = [ref.reset(seed=seed0 + ep)]
        actions = []
        for _ in range(ref.episode_limit):
            acts = policy(ref, out[-1][0], rng)
            actions.append(acts)
            out.append(ref.step(acts))
        recorded.append((out, actions))
    vec = VectorMPEEnv({**cfg, "backend": "numpy"}, episodes)
    obs, _ = vec.reset(seed=[seed0 + ep for ep in range(episodes)])
    for ep in range(episodes):
        assert_same_step(recorded[ep][0][0], (obs[ep],), f"episode {ep} reset", read_only=False)
    for t in range(ref.episode_limit):
        results = vec.step_envs([recorded[ep][1][t] for ep in range(episodes)])
        for ep in range(episodes):
            assert_same_step(recorded[ep][0][t + 1], results[ep], f"episode {ep} step {t + 1}")
    # The last step truncates every agent (MPE never terminates).
    last = recorded[0][0][-1]
    assert last[3]["__all__"] and not last[2]["__all__"]


@pytest.mark.parametrize("cfg", [
    {"scenario": SPREAD, "N": 3, "variant": "mpe2", "local_ratio": 0.3},
    {"scenario": REF, "variant": "mpe2"},
    {"scenario": SL, "variant": "mpe2"},
    {"scenario": SPREAD, "N": 4, "pad_observations": True, "agent_id_in_obs": True, "time_in_state": True},
    {"scenario": SL, "pad_observations": True, "agent_id_in_obs": True, "max_cycles": 7},
], ids=["spread-mpe2-lr0.3", "reference-mpe2", "sl-mpe2", "spread4-pad-id-time", "sl-pad-id-len7"])
def test_variants_and_adapter_options_match_mpe2(cfg):
    ref = MPEEnv({**cfg, "backend": "mpe2"})
    one = MPEEnv({**cfg, "backend": "numpy"})
    assert one.observation_spaces == ref.observation_spaces and one.action_spaces == ref.action_spaces
    assert one.team_return_convention == ref.team_return_convention
    rng = np.random.default_rng(1)
    for ep in range(20):
        out_r, out_v = ref.reset(seed=ep), one.reset(seed=ep)
        assert_same_step(out_r, out_v, f"episode {ep} reset")
        for t in range(ref.episode_limit):
            acts = random_actions(ref, out_r[0], rng)
            out_r, out_v = ref.step(acts), one.step(acts)
            assert_same_step(out_r, out_v, f"episode {ep} step {t + 1}")
        assert out_v[3]["__all__"]


@pytest.mark.parametrize("cfg", SCENARIOS[:1] + SCENARIOS[3:], ids=["spread-3", "sl", "reference"])
def test_state_loaded_from_mpe2_mid_episode_steps_the_same(cfg):
    """The world's state set from mpe2's (not from a shared seed) after a reset and 10 steps."""
    parsed = parse_mpe_config(cfg)
    from rllib_mappg.envs.mpe import MPEParallel

    raw = make_raw_mpe(parsed["scenario"], N=parsed["N"])
    par = MPEParallel(raw)
    world = make_vector_mpe_world(parsed, 3)
    rng = np.random.default_rng(2)
    n = {a: par.action_space(a).n for a in par.possible_agents}
    par.reset(seed=123)
    for _ in range(10):
        par.step({a: int(rng.integers(n[a])) for a in par.possible_agents})
    world.reset([0, 1, 2], [7, 8, 9])
    world.load_mpe2_state(1, raw)
    for _ in range(15):
        acts = {a: int(rng.integers(n[a])) for a in par.possible_agents}
        obs, rew, *_ = par.step(acts)
        row = [acts[a] for a in par.possible_agents]
        r = world.step(np.array([0, 1, 2]), np.array([row, row, row]))
        got = world.observations()
        for i, a in enumerate(par.possible_agents):
            np.testing.assert_allclose(got[i][1], obs[a], **TOL)
            assert r[1, i] == pytest.approx(rew[a], abs=1e-6)
    assert world.t[1] == raw.steps == 25


def test_auto_reset_after_truncation_continues_each_sub_envs_stream():
    """The stock-runner contract (SyncVectorMultiAgentEnv's next-step auto-reset): the step
    after the last one resets, and the next episode's layout is the one mpe2 draws next
    from the same stream."""
    cfg = {"scenario": SPREAD, "N": 3, "max_cycles": 5}
    refs = [MPEEnv({**cfg, "backend": "mpe2"}) for _ in range(3)]
    vec = VectorMPEEnv({**cfg, "backend": "numpy"}, 3)
    obs, _ = vec.reset(seed=[11, 12, 13])
    for i, r in enumerate(refs):
        assert_same_step(r.reset(seed=11 + i), (obs[i],), "reset", read_only=False)
    actions = [{a: 1 for a in refs[0].possible_agents}] * 3
    for t in range(5):
        obs, rewards, terms, truncs, _ = vec.step(actions)
        for i, r in enumerate(refs):
            out = r.step(actions[i])
            assert_same_step(out, (obs[i], rewards[i], terms[i], truncs[i]), f"step {t}", read_only=False)
    assert all(tr["__all__"] for tr in truncs)
    obs, rewards, terms, truncs, _ = vec.step(actions)  # the auto-reset step
    for i, r in enumerate(refs):
        assert_same_step(r.reset(), (obs[i],), "auto-reset", read_only=False)
        assert set(rewards[i].values()) == {0.0} and not truncs[i]["__all__"]


def test_a_sub_env_steps_on_its_own_and_others_stay_put():
    vec = VectorMPEEnv({"scenario": SPREAD, "N": 3, "backend": "numpy"}, 4)
    vec.reset(seed=[1, 2, 3, 4])
    before = vec.world.pos.copy()
    acts = {a: 2 for a in vec.envs[0].possible_agents}
    out = vec.step_envs([None, acts, None, None])
    assert len(out[0]) == 2 and len(out[1]) == 5
    assert not np.array_equal(vec.world.pos[1], before[1])
    # Sub-envs 0, 2, 3 were reset (new layouts from their own streams), not stepped.
    assert (vec.world.t == [0, 1, 0, 0]).all()
    vec.envs[2].step(acts)
    assert (vec.world.t == [0, 1, 1, 0]).all()


def test_bad_actions_and_options_raise_clear_errors():
    vec = VectorMPEEnv({"scenario": SPREAD, "N": 3, "backend": "numpy"}, 2)
    vec.reset(seed=[1, 2])
    good = {a: 0 for a in vec.envs[0].possible_agents}
    with pytest.raises(ValueError, match="Missing action for agent 'agent_2'"):
        vec.step_envs([good, {"agent_0": 0, "agent_1": 0}])
    with pytest.raises(ValueError, match=r"Action 5 of agent 'agent_0' is outside Discrete\(5\)"):
        vec.step_envs([good, {**good, "agent_0": 5}])
    # Nothing was stepped by the rejected calls.
    assert (vec.world.t == 0).all()
    with pytest.raises(ValueError, match="Unknown MPE backend 'jax'"):
        MPEEnv({"backend": "jax"})
    with pytest.raises(ValueError, match="one request per sub-env"):
        vec.step_envs([good])
    # Without a render_mode the numpy backend draws nothing (as mpe2 does).
    assert MPEEnv({"backend": "numpy"}).render() is None
    with pytest.raises(ValueError, match="VectorMPEEnv is the numpy backend"):
        VectorMPEEnv({"backend": "mpe2"}, 2)


def test_registry_and_runner_hook_pick_the_backend():
    assert make_env("mpe", {}).backend == "numpy"  # the default
    assert make_env("mpe", {"backend": "mpe2"}).backend == "mpe2"
    assert make_vector_env("mpe", {}, 2) is not None
    assert make_vector_env("mpe", {"backend": "numpy"}, 3).num_envs == 3
    assert make_vector_env(MPEEnv, {"backend": "numpy"}, 2) is not None
    assert make_vector_env("mpe", {"backend": "mpe2"}, 3) is None
    assert make_vector_env("mamujoco", {}, 3) is None


@pytest.mark.parametrize("runner", ["lean", "stock"])
def test_runner_samples_the_same_episodes_with_either_backend(runner):
    """A whole sample() of three calls (auto-resets, truncation at 25 steps, episodes cut
    between calls, returns and metrics) is the same with the numpy backend as with mpe2,
    for the same seed, weights and torch RNG."""
    from rllib_mappg.env_runners import LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner
    from tests.env_runners.test_lean_multi_agent_env_runner import assert_same_episodes
    from tests.algorithms.mappg.test_mappg import tiny

    cls = LeanMultiAgentEnvRunner if runner == "lean" else SeededMultiAgentEnvRunner
    episodes, returns = {}, {}
    state = None
    for backend in ("mpe2", "numpy"):
        config = tiny(env_config={"scenario": SPREAD, "N": 3, "backend": backend}).env_runners(
            num_envs_per_env_runner=4)
        config.validate()
        r = cls(config=config, worker_index=0)
        try:
            assert type(r.env).__name__ == ("VectorMPEEnv" if backend == "numpy" else "SyncVectorMultiAgentEnv")
            if state is None:
                state = r.get_state()
            else:
                r.set_state(state)
            eps = []
            for k in range(3):
                torch.manual_seed(100 + k)
                eps.append(r.sample(num_timesteps=120, explore=True, force_reset=(k == 0)))
            episodes[backend] = eps
            returns[backend] = r.get_metrics()["episode_return_mean"].peek()
        finally:
            r.stop()
    for a, b in zip(episodes["mpe2"], episodes["numpy"]):
        assert_same_episodes(a, b)
    assert sum(e.is_done for call in episodes["numpy"] for e in call) >= 12
    assert returns["numpy"] == pytest.approx(returns["mpe2"])


def test_training_iterations_are_the_same_with_either_backend():
    """Two MAPPG iterations (one with an aux phase), remote runner: same team returns,
    episode counts and learned weights with the numpy backend as with mpe2."""
    from tests.algorithms.mappg.test_mappg import params, tiny

    out = {}
    for backend in ("mpe2", "numpy"):
        config = tiny(env_config={"scenario": SPREAD, "N": 3, "backend": backend}).env_runners(
            num_env_runners=1, num_envs_per_env_runner=4)
        algo = config.build_algo()
        try:
            results = [algo.train() for _ in range(2)]
            out[backend] = (
                [r["env_runners"]["team_episode_return_mean"] for r in results],
                [r["env_runners"]["num_episodes_lifetime"] for r in results],
                [r["mappg"]["aux_phase_ran"] for r in results],
                params(algo, "shared_policy"),
            )
        finally:
            algo.stop()
    (ret_a, eps_a, aux_a, w_a), (ret_b, eps_b, aux_b, w_b) = out["mpe2"], out["numpy"]
    assert ret_a == ret_b and eps_a == eps_b and aux_a == aux_b == [False, True]
    for k in w_a:
        np.testing.assert_array_equal(w_a[k], w_b[k], err_msg=k)


def test_a_failing_sub_env_step_leaves_no_staged_result_behind():
    vec = VectorMPEEnv({"scenario": SPREAD, "N": 3, "backend": "numpy"}, 3)
    vec.reset(seed=[1, 2, 3])
    acts = {a: 2 for a in vec.envs[0].possible_agents}
    # Sub-env 1's episode is over (as after rejected env data): its step raises...
    vec.envs[1]._episode_over = True
    with pytest.raises(RuntimeError, match="call reset"):
        vec.step_envs([acts, acts, acts])
    # ...the world did not step it, and sub-env 2 (stepped in the batch, never
    # consumed) steps afresh with the actions it is given now.
    assert vec.world.t.tolist() == [1, 0, 1]
    ref = MPEEnv({"scenario": SPREAD, "N": 3, "backend": "mpe2"})
    ref.reset(seed=3)
    ref.step(acts)
    other = {a: 4 for a in acts}
    assert_same_step(ref.step(other), vec.envs[2].step(other), "after the failed call")
    with pytest.raises(ValueError, match="outside the agents' Discrete spaces"):
        vec.world.step(np.array([0]), np.array([[0, 0, 7]]))


def test_a_users_own_mpe_registration_is_used_by_the_runners():
    from ray.tune.registry import register_env

    from rllib_mappg.envs import register_envs

    class Tagged(MPEEnv):
        pass

    register_env("mpe", lambda cfg: Tagged(cfg))
    try:
        assert make_vector_env("mpe", {}, 2) is None  # RLlib's make_env then builds Tagged envs
    finally:
        register_envs()
    assert make_vector_env("mpe", {}, 2) is not None


@pytest.mark.parametrize("scenario, extra", [
    ("simple_spread_v3", {"N": 3}), ("simple_spread_v3", {"N": 6}),
    ("simple_speaker_listener_v4", {}), ("simple_reference_v3", {}),
])
def test_numpy_frames_match_mpe2s_renderer(scenario, extra):
    """The same state drawn by mpe2 (pygame) and by the numpy backend: the same discs
    in the same places and colours; only disc edges and mpe2's message text differ."""
    from rllib_mappg.envs.mpe import MPEEnv

    envs = [MPEEnv({"scenario": scenario, **extra, "backend": b, "render_mode": "rgb_array"})
            for b in ("mpe2", "numpy")]
    for env in envs:
        env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(6):
        actions = {a: int(rng.integers(envs[0].action_space[a].n)) for a in envs[0].agents}
        for env in envs:
            env.step(actions)
    theirs, ours = (env.render() for env in envs)
    assert ours.shape == theirs.shape == (700, 700, 3) and ours.dtype == np.uint8
    differ = np.any(ours != theirs, axis=-1)
    assert np.any(theirs != 255, axis=-1).mean() > 0.005
    # Where the frames differ: within 3 px of a disc's rim (rasterisation), or in the
    # corner where mpe2 prints messages; nowhere else.
    from rllib_mappg.envs.mpe_render import entity_sizes

    world = envs[1].par_env.world
    pos = world.pos[0]
    cam = np.max(np.abs(pos))
    xs = np.floor(pos[:, 0] / cam * 350) * 0.9 + 350
    ys = np.floor(-pos[:, 1] / cam * 350) * 0.9 + 350
    grid_y, grid_x = np.mgrid[0:700, 0:700] + 0.5
    rim = np.zeros((700, 700), bool)
    for x, y, r in zip(xs, ys, entity_sizes(scenario, world.n_agents, world.n_landmarks) * 350):
        rim |= np.abs(np.hypot(grid_x - x, grid_y - y) - r) <= 3
    text = np.zeros((700, 700), bool)
    text[int(0.8 * 700):, : int(0.6 * 700)] = True
    assert differ[~rim & ~text].sum() == 0


def test_render_mode_is_checked_and_none_gives_no_frames():
    from rllib_mappg.envs.mpe import MPEEnv

    env = MPEEnv({"scenario": "simple_spread_v3"})
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError, match=r"render_mode.*'rgb_array'"):
        MPEEnv({"scenario": "simple_spread_v3", "render_mode": "human"})
