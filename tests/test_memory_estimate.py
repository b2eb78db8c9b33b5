"""memory_estimate: the lower bound against hand-computed values."""

import gymnasium as gym
import numpy as np
import pytest

from rllib_mappg.memory_estimate import (
    LEARNER_BATCH_COPIES,
    RUNNER_SAMPLE_COPIES,
    check_trial_fits_memory,
    estimate_trial_bytes,
    space_bytes,
)


def test_space_bytes():
    space = gym.spaces.Dict({"obs": gym.spaces.Box(-1, 1, (18,), np.float32),
                             "state": gym.spaces.Box(-1, 1, (3, 10), np.float64)})
    assert space_bytes(space) == 18 * 4 + 30 * 8
    assert space_bytes(gym.spaces.Discrete(5)) == 8


def test_estimate_by_hand():
    est = estimate_trial_bytes(agent_obs_bytes=[100, 100, 100], batch_env_steps=1000,
                               learner_buffer_bytes=4000 * 300, num_learners=0,
                               num_env_runners=2, num_envs_per_env_runner=8, env_bytes=50)
    step = 300
    assert LEARNER_BATCH_COPIES == 4 and RUNNER_SAMPLE_COPIES == 2
    assert est["learner"] == step * (4 * 1000 + 4000)
    assert est["env_runners"] == 2 * step * 1000 + 2 * 8 * 50
    assert est["total"] == est["learner"] + est["env_runners"]
    # Two learners hold two batches; no remote runner still means one local one.
    two = estimate_trial_bytes(agent_obs_bytes=[300], batch_env_steps=1000,
                               learner_buffer_bytes=0, num_learners=2,
                               num_env_runners=0, num_envs_per_env_runner=8, env_bytes=50)
    assert two["learner"] == 2 * 300 * 4000 and two["env_runners"] == 2 * 300 * 2000 + 8 * 50


def test_refusal_says_what_to_lower():
    est = {"learner": 30 * 2**30, "env_runners": 2**30, "total": 31 * 2**30}
    check_trial_fits_memory(est, 32 * 2**30, what="x", name="MAPPGConfig")
    with pytest.raises(ValueError, match=r"needs at least 31\.0 GiB .*more than the 16\.0 GiB .*env_config N"):
        check_trial_fits_memory(est, 16 * 2**30, what="x", name="MAPPGConfig")


def test_mpe_agent_count_is_bounded_by_memory_not_by_a_fixed_number(monkeypatch):
    from rllib_mappg import MAPPGConfig
    import rllib_mappg.multi_agent_config as mac

    def config(n):
        return MAPPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": n})

    config(8).validate()
    with pytest.raises(ValueError, match="100 agents"):
        config(100).validate()
    # The same N=20 that fits here is refused on a machine with 1 GiB available.
    config(20).validate()
    monkeypatch.setattr(mac, "available_bytes", lambda: 2**30)
    with pytest.raises(ValueError, match="more than the 1.0 GiB"):
        config(20).validate()


def test_maddpg_buffer_counts_the_state_once_per_transition():
    from rllib_mappg import MADDPGConfig

    config = MADDPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 8})
    config.validate()  # Spread-8 with the default 1.25M-transition buffer fits
    from rllib_mappg.envs import make_env

    env = make_env("mpe", {"scenario": "simple_spread_v3", "N": 8})
    spaces = {a: env.get_observation_space(a) for a in env.possible_agents}
    env.close()
    local = space_bytes(spaces["agent_0"]["obs"])
    state = space_bytes(spaces["agent_0"]["state"])
    steps, buffered = config._memory_sizes(spaces)
    assert steps == config.env_steps_per_iteration
    assert buffered == 2 * config.replay_buffer_capacity * (8 * local + state)


def test_available_memory_is_the_kernels_memavailable_without_psutil(tmp_path, monkeypatch):
    import sys

    import rllib_mappg.memory_estimate as me

    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24681184 kB\nMemFree:        1 kB\n"
                       "MemAvailable:   19904524 kB\n")
    monkeypatch.setattr(me, "MEMINFO", meminfo)
    # The package does not depend on psutil: it must not be needed where /proc is.
    monkeypatch.setitem(sys.modules, "psutil", None)
    assert me.available_bytes() == 19904524 * 1024
    # No /proc/meminfo and no psutil: unknown, and the memory check is skipped.
    monkeypatch.setattr(me, "MEMINFO", tmp_path / "missing")
    assert me.available_bytes() is None
    check_trial_fits_memory({"learner": 1, "env_runners": 1, "total": 2**60}, None,
                            what="x", name="MAPPGConfig")


def test_the_real_meminfo_agrees_with_psutil():
    import os

    import rllib_mappg.memory_estimate as me

    psutil = pytest.importorskip("psutil")
    if not os.path.exists(me.MEMINFO):
        pytest.skip("no /proc/meminfo on this system")
    # Two reads a moment apart: equal up to what other processes did in between.
    assert abs(me.available_bytes() - psutil.virtual_memory().available) < 2**28
