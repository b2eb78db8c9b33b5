"""LeanMultiAgentEnvRunner: same episodes, metrics and contracts as RLlib's stock runner."""

import json
import os
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import ray
import torch

from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.tune.registry import register_env

from rllib_mappg.callbacks import TeamReturnCallback
from rllib_mappg.names import TEAM_RETURN_KEY
from rllib_mappg.env_runners import LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner
from tests.algorithms.mappg.test_mappg import tiny

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
WALKER = {"scenario": "Walker2d", "agent_conf": "2x3", "max_episode_steps": 40}


def spread_config():
    return tiny().env_runners(num_envs_per_env_runner=3)


def spread_mpe2_config():
    """Spread on mpe2 itself: the lean runner steps each sub-env in turn (the numpy
    default is stepped with one VectorMPEEnv.step_envs call)."""
    return tiny(env_config={"scenario": "simple_spread_v3", "N": 3, "backend": "mpe2"}).env_runners(
        num_envs_per_env_runner=3)


def walker_config():
    return tiny(env="mamujoco", share_policy=False, env_config=WALKER).env_runners(
        num_envs_per_env_runner=3)


def runner_pair(config):
    """A stock and a lean local runner with the same module weights.

    The stock loop runs in ``SeededMultiAgentEnvRunner`` (RLlib's runner with the
    package's per-sub-env seeding, which the lean runner shares).
    """
    config.validate()
    stock = SeededMultiAgentEnvRunner(config=config, worker_index=0)
    lean = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    assert lean._lean_reason is None
    lean.set_state(stock.get_state())
    return stock, lean


def assert_same(a, b, path):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and x.shape == y.shape, (path, x.dtype, y.dtype, x.shape, y.shape)
        np.testing.assert_array_equal(x, y, err_msg=path)


def env_t_map(episode, agent):
    # The stock runner's successor of a not-yet-reset episode (an env that finished
    # in the last step of a sample() call) carries one "S" (skip) lookback entry in
    # its env-to-agent timestep map; the agent data is the same.
    buf = episode.env_t_to_agent_t[agent]
    skips = sum(1 for x in buf.data[:buf.lookback] if x == "S")
    return [x for x in buf.data if x != "S"], buf.lookback - skips


def assert_same_episodes(stock_eps, lean_eps):
    assert len(stock_eps) == len(lean_eps)
    for e1, e2 in zip(stock_eps, lean_eps):
        assert (e1.env_t_started, e1.env_t, e1.is_terminated, e1.is_truncated) == (
            e2.env_t_started, e2.env_t, e2.is_terminated, e2.is_truncated)
        assert list(e1.agent_episodes) == list(e2.agent_episodes)
        for aid, s1 in e1.agent_episodes.items():
            s2 = e2.agent_episodes[aid]
            assert (s1.t_started, s1.t, s1.is_terminated, s1.is_truncated, s1.module_id, s1.is_numpy) == (
                s2.t_started, s2.t, s2.is_terminated, s2.is_truncated, s2.module_id, s2.is_numpy)
            for name in ("observations", "actions", "rewards", "infos"):
                b1, b2 = getattr(s1, name), getattr(s2, name)
                assert (b1.lookback, b1.finalized, b1.space) == (b2.lookback, b2.finalized, b2.space), name
                assert_same(b1.data, b2.data, f"{aid}/{name}")
            assert set(s1.extra_model_outputs) == set(s2.extra_model_outputs)
            for key, b1 in s1.extra_model_outputs.items():
                b2 = s2.extra_model_outputs[key]
                assert b1.lookback == b2.lookback, key
                assert_same(b1.data, b2.data, f"{aid}/{key}")
            assert env_t_map(e1, aid) == env_t_map(e2, aid)
        assert e1.get_return() == e2.get_return()


def sample_both(stock, lean, calls, explore, num_timesteps=100, seed=100):
    """Same torch RNG state before each call of either runner."""
    out = []
    for k in range(calls):
        torch.manual_seed(seed + k)
        e1 = stock.sample(num_timesteps=num_timesteps, explore=explore, force_reset=(k == 0))
        torch.manual_seed(seed + k)
        e2 = lean.sample(num_timesteps=num_timesteps, explore=explore, force_reset=(k == 0))
        out.append((e1, e2))
    return out


@pytest.mark.parametrize("make_config", [spread_config, spread_mpe2_config, walker_config],
                         ids=["spread", "spread-mpe2", "walker"])
@pytest.mark.parametrize("explore", [False, True], ids=["greedy", "explore"])
def test_same_episodes_as_stock_runner(make_config, explore):
    stock, lean = runner_pair(make_config())
    try:
        calls = sample_both(stock, lean, calls=4, explore=explore)
        for e1, e2 in calls:
            assert_same_episodes(e1, e2)
        # Episodes cut at the end of a call continue in the next one: same id,
        # env_t_started where the chunk before ended, a one-step lookback.
        ongoing = {e.id_: e.env_t for e in calls[0][1] if not e.is_done}
        assert ongoing
        continued = [e for e in calls[1][1] if e.id_ in ongoing]
        assert continued
        for e in continued:
            assert e.env_t_started == ongoing[e.id_]
            for sa in e.agent_episodes.values():
                assert sa.observations.lookback == 1 and sa.t_started == e.env_t_started
        # Stock metric keys and values (connector timers aside).
        m1, m2 = stock.get_metrics(), lean.get_metrics()
        for key in ("num_env_steps_sampled", "num_env_steps_sampled_lifetime", "num_episodes",
                    "num_episodes_lifetime", "episode_return_mean", "episode_len_mean",
                    "episode_len_max", "num_agent_steps_sampled", "num_agent_steps_sampled_lifetime",
                    "num_module_steps_sampled", "num_module_steps_sampled_lifetime",
                    "agent_episode_returns_mean", "module_episode_returns_mean", TEAM_RETURN_KEY):
            peek = lambda m: {k: v.peek() for k, v in m.items()} if isinstance(m, dict) else m.peek()  # noqa
            assert peek(m1[key]) == pytest.approx(peek(m2[key])), key
    finally:
        stock.stop()
        lean.stop()


@pytest.mark.parametrize("make_config", [spread_config, walker_config], ids=["spread", "walker"])
def test_recorded_logp_and_dist_inputs_are_the_modules(make_config):
    config = make_config()
    config.validate()
    lean = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        episodes = lean.sample(num_timesteps=60, explore=True) + lean.sample(num_timesteps=60)
        checked = 0
        for episode in episodes:
            for sa in episode.agent_episodes.values():
                module = lean.module[sa.module_id]
                T = len(sa)
                obs = sa.get_observations(slice(0, T))
                h_prev = np.concatenate([
                    sa.get_extra_model_outputs(Columns.STATE_OUT, slice(-1, T - 1),
                                               neg_index_as_lookback=True)["h"][:1]
                    if sa.t_started > 0 else module.get_initial_state()["h"][None],
                    sa.get_extra_model_outputs(Columns.STATE_OUT, slice(0, T - 1))["h"],
                ])
                # Every step as a one-step sequence from the recorded GRU state.
                batch = {Columns.OBS: {k: torch.as_tensor(v)[:, None] for k, v in obs.items()},
                         Columns.STATE_IN: {"h": torch.as_tensor(h_prev)}}
                with torch.no_grad():
                    out = module.forward_exploration(batch)
                    inputs = out[Columns.ACTION_DIST_INPUTS][:, 0]
                    dist = module.get_exploration_action_dist_cls().from_logits(inputs)
                    logp = dist.logp(torch.as_tensor(sa.get_actions(slice(0, T)))).numpy()
                np.testing.assert_allclose(
                    inputs.numpy(), sa.get_extra_model_outputs(Columns.ACTION_DIST_INPUTS, slice(0, T)),
                    rtol=1e-5, atol=1e-6)
                np.testing.assert_allclose(
                    logp, sa.get_extra_model_outputs(Columns.ACTION_LOGP, slice(0, T)),
                    rtol=1e-5, atol=1e-5)
                np.testing.assert_allclose(
                    out[Columns.STATE_OUT]["h"].numpy(),
                    sa.get_extra_model_outputs(Columns.STATE_OUT, slice(0, T))["h"], rtol=1e-5, atol=1e-6)
                checked += T
        assert checked >= 100
    finally:
        lean.stop()


def test_explore_false_gives_greedy_actions():
    config = spread_config()
    config.validate()
    lean = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        for episode in lean.sample(num_timesteps=60, explore=False):
            for sa in episode.agent_episodes.values():
                inputs = sa.get_extra_model_outputs(Columns.ACTION_DIST_INPUTS, slice(0, len(sa)))
                np.testing.assert_array_equal(sa.get_actions(slice(0, len(sa))), inputs.argmax(-1))
    finally:
        lean.stop()


class _SyncEnv(MultiAgentEnv):
    """Two agents with Box observations; ``drop_out`` ends agent "b" early."""

    def __init__(self, config=None):
        super().__init__()
        config = config or {}
        self.drop_out = config.get("drop_out", False)
        self.agents = self.possible_agents = ["a", "b"]
        self.observation_spaces = {a: gym.spaces.Box(-5, 5, (3,), np.float32) for a in self.agents}
        self.action_spaces = {"a": gym.spaces.Discrete(3), "b": gym.spaces.Box(-2.0, 2.0, (2,), np.float32)}
        self.rng = np.random.default_rng(0)

    def _obs(self):
        return {a: self.rng.uniform(-1, 1, 3).astype(np.float32) for a in self.agents}

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {"t": 0} for a in self.agents}

    def step(self, actions):
        assert set(actions) == set(self.agents)
        self.t += 1
        rewards = {"a": float(actions["a"]), "b": float(np.sum(actions["b"]))}
        done = self.t >= 7 + int(self.rng.integers(0, 5))
        terms = {a: False for a in self.agents}
        truncs = {a: done for a in self.agents}
        if self.drop_out and self.t == 2:
            terms["b"] = True
            self.agents = ["a"]
        terms["__all__"], truncs["__all__"] = False, done
        return self._obs(), rewards, terms, truncs, {a: {"t": self.t} for a in rewards}


register_env("lean_test_sync_env", lambda cfg: _SyncEnv(cfg))


def ppo_config(**env_config):
    return (
        PPOConfig()
        .environment("lean_test_sync_env", env_config=env_config)
        .multi_agent(policies={"pa", "pb"}, policy_mapping_fn=lambda aid, *a, **k: f"p{aid}")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=3)
        .debugging(seed=3)
    )


@pytest.mark.parametrize("explore", [False, True], ids=["greedy", "explore"])
def test_same_episodes_for_a_stateless_module_and_box_actions(explore):
    # RLlib's default PPO MLP (no STATE_IN/OUT, no time axis), per-agent modules,
    # Discrete and unsquashed Box actions, env infos.
    stock, lean = runner_pair(ppo_config())
    try:
        for e1, e2 in sample_both(stock, lean, calls=3, explore=explore, num_timesteps=40):
            assert_same_episodes(e1, e2)
    finally:
        stock.stop()
        lean.stop()


def test_agents_leaving_early_raise_a_clear_error():
    config = ppo_config(drop_out=True)
    config.validate()
    lean = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        with pytest.raises(NotImplementedError, match="use_lean_env_runner=False"):
            lean.sample(num_timesteps=30)
    finally:
        lean.stop()


class _CountingCallback(TeamReturnCallback):
    def __init__(self):
        super().__init__()
        self.counts = {"created": 0, "start": 0, "end": 0}

    def on_episode_created(self, *, episode, **kwargs):
        self.counts["created"] += 1

    def on_episode_start(self, *, episode, **kwargs):
        self.counts["start"] += 1
        assert episode.is_reset and len(episode) == 0
        episode.custom_data["start_obs"] = episode.get_observations(0)

    def on_episode_end(self, *, episode, prev_episode_chunks=None, metrics_logger=None, **kwargs):
        super().on_episode_end(episode=episode, prev_episode_chunks=prev_episode_chunks,
                               metrics_logger=metrics_logger, **kwargs)
        self.counts["end"] += 1
        assert episode.is_done
        assert "start_obs" in episode.custom_data  # carried across cut chunks
        first = prev_episode_chunks[0] if prev_episode_chunks else episode
        assert first.env_t_started == 0
        assert sum(len(c) for c in prev_episode_chunks or []) + len(episode) == episode.env_t


class _StepCallback(RLlibCallback):
    steps = 0

    def on_episode_step(self, *, episode, **kwargs):
        type(self).steps += 1


def test_episode_callbacks_and_the_stock_fallback():
    config = spread_config().callbacks(_CountingCallback)
    config.validate()
    lean = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        assert lean._lean_reason is None
        for _ in range(4):
            lean.sample(num_timesteps=60)
        counts = lean._callbacks[0].counts
        # 80 steps in each of 3 envs, 25-step episodes, cut across calls.
        assert counts["end"] >= 6 and counts["start"] >= counts["end"]
        assert counts["created"] >= counts["start"]
        assert np.isfinite(lean.get_metrics()[TEAM_RETURN_KEY].peek())
    finally:
        lean.stop()
    # on_episode_step needs a per-step episode: the stock loop takes over.
    config = spread_config().callbacks(_StepCallback)
    config.validate()
    fallback = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        assert "on_episode_step" in fallback._lean_reason
        fallback.sample(num_timesteps=30)
        assert _StepCallback.steps >= 30
    finally:
        fallback.stop()
    # Episodes kept as lists: only the stock loop returns them.
    config = spread_config().env_runners(episodes_to_numpy=False)
    config.validate()
    fallback = LeanMultiAgentEnvRunner(config=config, worker_index=0)
    try:
        assert "episodes_to_numpy" in fallback._lean_reason
        episodes = fallback.sample(num_timesteps=30)
        assert episodes and not any(e.is_numpy for e in episodes)
    finally:
        fallback.stop()


def test_config_switches_runner_and_training_matches_stock():
    results = {}
    for lean in (True, False):
        config = tiny(use_lean_env_runner=lean)
        config.validate()
        assert config.env_runner_cls is (LeanMultiAgentEnvRunner if lean else SeededMultiAgentEnvRunner)
        algo = config.build_algo()
        try:
            assert type(algo.env_runner) is config.env_runner_cls
            results[lean] = [algo.train() for _ in range(2)]
        finally:
            algo.stop()
    # Same seeds, same episodes, same learner pipeline: the same updates.
    for r_lean, r_stock in zip(results[True], results[False]):
        for key in ("policy_loss", "entropy", "approx_kl"):
            assert r_lean["learners"]["shared_policy"][key] == pytest.approx(
                r_stock["learners"]["shared_policy"][key], rel=1e-5, abs=1e-7), key
        for key in ("episode_return_mean", "episode_len_mean", "num_env_steps_sampled_lifetime",
                    TEAM_RETURN_KEY):
            assert r_lean["env_runners"][key] == pytest.approx(r_stock["env_runners"][key]), key
    assert results[True][-1]["mappg"]["aux_phase_ran"] == 1.0
    with pytest.raises(ValueError, match="use_lean_env_runner must be true or false"):
        tiny(use_lean_env_runner="yes").validate()
    with pytest.raises(ValueError, match="torch_threads_per_learner must be an int >= 1 \\(or 'auto' or None\\)"):
        tiny(torch_threads_per_learner=0).validate()
    # Any other env_runner_cls is left alone.
    custom = type("CustomRunner", (LeanMultiAgentEnvRunner,), {})
    config = tiny().env_runners(env_runner_cls=custom)
    config.validate()
    assert config.env_runner_cls is custom


def test_greedy_evaluation_with_the_lean_runner():
    config = tiny().evaluation(
        evaluation_interval=1, evaluation_duration=3, evaluation_duration_unit="episodes",
        evaluation_num_env_runners=0, evaluation_config={"explore": False})
    algo = config.build_algo()
    try:
        result = algo.train()
        runner = algo.eval_env_runner
        assert isinstance(runner, LeanMultiAgentEnvRunner)
        episodes = runner.sample(num_episodes=2, explore=False)
    finally:
        algo.stop()
    ev = result["evaluation"]["env_runners"]
    assert ev["num_episodes"] >= 3 and ev["episode_len_mean"] == 25
    assert np.isfinite(ev[TEAM_RETURN_KEY])
    assert len(episodes) == 2 and all(e.is_done and e.env_t_started == 0 for e in episodes)


def _params(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_killed_env_runner_is_restarted_without_ending_training():
    config = tiny(aux_interval=1).env_runners(num_env_runners=1, num_cpus_per_env_runner=0.5)
    config.fault_tolerance(restart_failed_env_runners=True)
    algo = config.build_algo()
    try:
        algo.train()
        group = algo.env_runner_group
        actor = group._worker_manager._actors[group.healthy_env_runner_ids()[0]]
        old_pid = ray.get(actor.apply.remote(lambda r: os.getpid()))
        ray.kill(actor, no_restart=False)
        deadline = time.time() + 60
        results = []
        # Training goes on (an iteration may sample nothing while the actor is down);
        # the runner comes back with the current weights.
        while time.time() < deadline:
            results.append(algo.train())
            if group.num_healthy_remote_workers() == 1 and results[-1]["env_runners"].get(
                    "num_env_steps_sampled", 0) > 0 and len(results) >= 2:
                break
        assert group.num_healthy_remote_workers() == 1
        assert group.num_remote_worker_restarts() >= 1
        new = group.foreach_env_runner(
            lambda r: (os.getpid(), type(r).__name__, {k: v.detach().clone() for k, v in
                                                        r.module["shared_policy"].state_dict().items()}),
            local_env_runner=False)
        pid, cls_name, remote_params = new[0]
        assert pid != old_pid and cls_name == "LeanMultiAgentEnvRunner"
        local_params = _params(algo.env_runner.module["shared_policy"])
        for k, v in local_params.items():
            torch.testing.assert_close(remote_params[k], v)
        assert results[-1]["env_runners"]["num_env_steps_sampled"] > 0
        assert algo.training_iteration == 1 + len(results)
    finally:
        algo.stop()


def test_throughput_benchmark_quick_mode(tmp_path):
    out = tmp_path / "throughput.json"
    proc = subprocess.run(
        [sys.executable, os.path.join(REPO, "benchmarks", "throughput.py"), "--quick",
         "--json", str(out)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "| Spread-3 |" in proc.stdout and "(c)/(a)" in proc.stdout
    data = json.loads(out.read_text())
    entry = data["envs"]["spread3"]
    for key in ("raw", "stock", "lean"):
        assert entry["sampling"][key]["steps_per_s"] > 0
    assert entry["training"]["mappg"]["aux_phases"] >= 1
    # (g): both phases timed through RLlib and as plain torch loops.
    assert "(g) limit" in proc.stdout
    (limit,) = data["phase_limit"]["runs"]  # --quick: Spread-3 only
    assert limit["n_agents"] == 3
    assert all(limit["medians"][k] > 0 for k in (
        "policy_rllib", "policy_plain", "aux_rllib", "aux_plain", "connector"))
    assert entry["training"]["mappo"]["aux_phases"] == 0
    assert entry["maddpg"]["steps_per_s"] > 0 and entry["maddpg"]["updates_per_s"] > 0
    assert "MADDPG (e)" in proc.stdout
    assert {"lean_over_raw", "lean_over_stock", "mappg_train_over_raw",
            "mappg_over_mappo_wall"} <= set(entry["ratios"])
    assert data["machine"]["cpus"] >= 1 and data["table_markdown"]
    # (h): the sample-then-train ceiling beside the targets.
    assert "(h) ceiling" in proc.stdout and data["ceilings"]["spread3"]["mappo"] > 0
    # A saved run's tables again, measuring nothing; a wrong path says what to give.
    script = os.path.join(REPO, "benchmarks", "throughput.py")
    again = subprocess.run([sys.executable, script, "--from-json", str(out)],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.strip() == data["table_markdown"].strip()
    missing = subprocess.run([sys.executable, script, "--from-json", str(tmp_path / "nope.json")],
                             capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert missing.returncode == 2 and "no saved run at" in missing.stderr


def test_throughput_ceiling_by_hand():
    sys.path.insert(0, os.path.join(REPO, "benchmarks"))
    try:
        import throughput
    finally:
        sys.path.remove(os.path.join(REPO, "benchmarks"))
    envs = {"spread3": {"sampling": {"raw": {"steps_per_s": 4000.0}}},
            "spread8_numpy": {"sampling": {"raw": {"steps_per_s": 2000.0},
                                           "raw_vec": {"steps_per_s": 8000.0}}},
            "spread6_numpy": {"sampling": {"raw": {"steps_per_s": 3000.0}}},
            "walker": {"sampling": {"raw": {"steps_per_s": 5000.0}}}}
    limit3 = {"n_agents": 3, "train_batch": 3200, "aux_interval": 4,
              "medians": {"policy_plain": 1.0, "aux_plain": 2.0}}
    # Spread-8's limit: the thread-sharded plain loop is the faster one, so it counts.
    limit8 = {"n_agents": 8, "train_batch": 3200, "aux_interval": 4,
              "medians": {"policy_plain": 3.0, "policy_plain_shards": 2.0, "aux_plain": 4.0}}
    got = throughput.ceilings(envs, {3: limit3, 8: limit8})
    # Walker's iteration is not one (g) timed, nor Spread-6's here: no ceiling for them.
    assert set(got) == {"spread3", "spread8_numpy"}
    # 3200 steps at 4000/s = 0.8 s, then 1 s of policy phase; MAPPG adds 2 s per 4 iterations.
    assert got["spread3"]["mappo"] == pytest.approx(3200 / 1.8)
    assert got["spread3"]["mappg"] == pytest.approx(12800 / (3.2 + 4.0 + 2.0))
    assert got["spread3"]["mappg_over_raw"] == pytest.approx(12800 / 9.2 / 4000)
    # Sampling at the vector env's 8000/s: 0.4 s, then 2 s.
    assert got["spread8_numpy"]["mappo"] == pytest.approx(3200 / 2.4)
    # A saved run from before (g) took N: one Spread-3 run at the top level.
    old = {k: v for k, v in limit3.items() if k != "n_agents"}
    assert throughput.limits_by_agents({"phase_limit": old}) == {3: old}


@pytest.mark.parametrize("make_config", [
    # 64-step episodes in lockstep: every env resets at step 64, where the runner's
    # per-module tables first grow; the next step starts all GRU states afresh.
    lambda: tiny(env_config={"scenario": "simple_spread_v3", "N": 3, "max_cycles": 64}).env_runners(
        num_envs_per_env_runner=2),
    # Without a lookback the GRU state still carries over into the next call's chunk
    # (the stock runner's env-to-module batch is cached before the cut).
    lambda: walker_config().env_runners(episode_lookback_horizon=0),
    lambda: walker_config().env_runners(episode_lookback_horizon=3),
], ids=["table-boundary", "walker-lookback-0", "walker-lookback-3"])
def test_same_episodes_at_table_boundaries_other_lookbacks_and_episode_counts(make_config):
    stock, lean = runner_pair(make_config())
    try:
        for e1, e2 in sample_both(stock, lean, calls=2, explore=True, num_timesteps=150):
            assert_same_episodes(e1, e2)
        # A whole number of episodes per sub-env: where only some sub-envs start
        # another episode, the stock loop still acts for the others (frozen) and its
        # forward passes have more rows than the lean runner's, so the module's float
        # outputs may differ in the last bit (tests/env_runners/test_episode_quota.py).
        n = 2 * stock.num_envs
        torch.manual_seed(7)
        e1 = stock.sample(num_episodes=n, explore=False)
        torch.manual_seed(7)
        e2 = lean.sample(num_episodes=n, explore=False)
        assert len(e2) == n and all(e.is_done for e in e2)
        assert_same_episodes(e1, e2)
    finally:
        stock.stop()
        lean.stop()
