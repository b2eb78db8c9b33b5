"""The joint replay buffer: FIFO, sampling, state round trip, and episodes to rows."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_mappg.replay_buffers import JointTransitionBuffer, episodes_to_joint_transitions


def rows(start, n, agents=2):
    r = np.arange(start, start + n, dtype=np.float32)
    return {"obs": [np.stack([r, -r], 1) for _ in range(agents)],
            "next_obs": [np.stack([r + 1, -r], 1) for _ in range(agents)],
            "actions": [r.astype(np.int64) % 5 for _ in range(agents)],
            "state": r[:, None].repeat(3, 1), "next_state": r[:, None].repeat(3, 1) + 1,
            "reward": r, "terminated": np.zeros(n, np.float32)}


def test_fifo_keeps_the_newest_rows_and_samples_only_filled_rows():
    buf = JointTransitionBuffer(capacity=10, seed=0)
    buf.add(rows(0, 6))
    assert len(buf) == 6
    assert set(buf.sample(200)["reward"].tolist()) <= set(range(6))
    buf.add(rows(6, 7))  # wraps: rows 3..12 remain
    assert len(buf) == 10 and buf.num_added == 13
    got = set(buf.sample(500)["reward"].tolist())
    assert got == set(range(3, 13))
    sample = buf.sample(4)
    assert len(sample["obs"]) == 2 and sample["obs"][0].shape == (4, 2)
    # Every column of a sampled row comes from the same env step.
    np.testing.assert_array_equal(sample["state"][:, 0], sample["reward"])
    np.testing.assert_array_equal(sample["obs"][1][:, 0], sample["reward"])


def test_more_rows_than_capacity_keeps_the_last_ones():
    buf = JointTransitionBuffer(capacity=4, seed=0)
    buf.add(rows(0, 9))
    assert set(buf.sample(100)["reward"].tolist()) == {5, 6, 7, 8}


def test_state_round_trip_restores_contents_and_sampling_stream():
    buf = JointTransitionBuffer(capacity=8, seed=3)
    buf.add(rows(0, 11))
    state = buf.get_state()
    other = JointTransitionBuffer(capacity=8, seed=99)
    other.set_state(state)
    for key in ("reward", "state"):
        np.testing.assert_array_equal(buf.sample(16)[key], other.sample(16)[key])
    with pytest.raises(ValueError, match="replay_buffer_capacity is 5"):
        JointTransitionBuffer(capacity=5).set_state(state)


def test_bad_capacity_and_empty_sampling():
    with pytest.raises(ValueError, match="capacity must be an int >= 1"):
        JointTransitionBuffer(capacity=0)
    with pytest.raises(ValueError, match="empty replay buffer"):
        JointTransitionBuffer(capacity=3).sample(1)


def test_episodes_become_aligned_joint_rows():
    from tests.algorithms.maddpg.test_maddpg import tiny

    algo = tiny().build_algo()
    try:
        episodes = algo.env_runner.sample(num_timesteps=60, random_actions=True)
        agents = algo._agents
        out = episodes_to_joint_transitions(episodes, agents)
    finally:
        algo.stop()
    n = sum(len(e) for e in episodes)
    assert len(out["reward"]) == n and out["state"].shape[0] == n
    assert len(out["obs"]) == 3 and out["obs"][0].shape[0] == n
    # Within each chunk, next_obs is the following step's obs (chunks are contiguous).
    start = 0
    for ep in episodes:
        m = len(ep)
        np.testing.assert_array_equal(out["next_obs"][0][start:start + m - 1],
                                      out["obs"][0][start + 1:start + m])
        np.testing.assert_array_equal(out["next_state"][start:start + m - 1],
                                      out["state"][start + 1:start + m])
        # Team reward: every agent's reward is the team reward.
        r0 = np.asarray(ep.agent_episodes[agents[0]].get_rewards(), np.float32)
        np.testing.assert_allclose(out["reward"][start:start + m], r0, rtol=1e-6)
        start += m
    # MPE's 25-step end is a truncation: it bootstraps, nothing is terminal.
    assert out["terminated"].sum() == 0
