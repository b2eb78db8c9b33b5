"""elongate_by_one_ts and ArrayAddStates against RLlib's functions on real episodes."""

import copy

import numpy as np
import pytest

from ray.rllib.connectors.common.add_states_from_episodes_to_batch import (
    AddStatesFromEpisodesToBatch,
)
from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.postprocessing.episodes import add_one_ts_to_episodes_and_truncate

from rllib_mappg.connectors.add_one_ts import elongate_by_one_ts
from rllib_mappg.connectors.add_states import ArrayAddStates
from tests.connectors.test_zero_pad import assert_identical
from tests.algorithms.mappg.test_mappg import tiny


def buffers(sa):
    return {"observations": sa.observations, "infos": sa.infos, "actions": sa.actions,
            "rewards": sa.rewards,
            **{f"extra/{k}": v for k, v in sa.extra_model_outputs.items()}}


def assert_same_episode(a, b):
    assert (a.t_started, a.t, len(a), a.is_terminated, a.is_truncated) == (
        b.t_started, b.t, len(b), b.is_terminated, b.is_truncated)
    ba, bb = buffers(a), buffers(b)
    assert list(ba) == list(bb)
    for name in ba:
        x, y = ba[name], bb[name]
        assert (x.lookback, x.finalized) == (y.lookback, y.finalized), name
        assert_identical(x.data, y.data, name)


@pytest.fixture(scope="module")
def sampled():
    # Several short sample() calls on 2 envs: finished episodes, cut chunks that
    # continue earlier ones (t_started > 0, lookback), agents of 3 kinds of length.
    algo = tiny().build_algo()
    try:
        calls = [algo.env_runner.sample(num_timesteps=n, explore=True) for n in (30, 30, 70)]
        module = algo.learner_group._learner.module
        yield calls, module
    finally:
        algo.stop()


def agent_episodes(episodes):
    return [sa for e in episodes for _, sa in sorted(e.agent_episodes.items())]


def test_elongation_matches_rllibs_function(sampled):
    calls, _ = sampled
    seen_cut = False
    for episodes in calls:
        for sa in agent_episodes(episodes):
            ours, theirs = copy.deepcopy(sa), copy.deepcopy(sa)
            elongate_by_one_ts(ours)
            add_one_ts_to_episodes_and_truncate([theirs])
            assert_same_episode(ours, theirs)
            assert ours.is_truncated or ours.is_terminated
            seen_cut |= sa.t_started > 0
    assert seen_cut


def test_elongation_of_a_list_episode_goes_through_rllib():
    # A non-numpy episode (list buffers): RLlib's function, same result.
    sa = SingleAgentEpisode(observations=[np.zeros(2), np.ones(2)], actions=[1], rewards=[0.5],
                            infos=[{}, {"a": 1}], extra_model_outputs={"x": [np.float32(3)]},
                            len_lookback_buffer=0)
    ours, theirs = copy.deepcopy(sa), copy.deepcopy(sa)
    elongate_by_one_ts(ours)
    add_one_ts_to_episodes_and_truncate([theirs])
    assert_same_episode(ours, theirs)
    assert len(ours) == 2 and ours.is_truncated


def states_in(piece, module, episodes):
    batch = piece(rl_module=module, batch={}, episodes=episodes, shared_data={})
    return batch[Columns.STATE_IN]


def test_states_match_rllibs_piece_on_cut_chunks(sampled):
    calls, module = sampled
    for episodes in calls:
        for e in episodes:
            for sa in e.agent_episodes.values():
                elongate_by_one_ts(sa)
        got = states_in(ArrayAddStates(as_learner_connector=True), module, episodes)
        want = states_in(AddStatesFromEpisodesToBatch(as_learner_connector=True), module, episodes)
        assert_identical(got, want)
    # A continuing chunk starts from its lookback state, not from zeros.
    cut = [sa for sa in agent_episodes(calls[1]) if sa.t_started > 0]
    assert cut
    lookback = cut[0].extra_model_outputs[Columns.STATE_OUT]
    assert np.any(lookback.data["h"][lookback.lookback - 1] != 0)


def test_states_without_state_outs_go_through_rllib(sampled):
    # Episodes from offline data carry no state_out: RLlib's path (initial state).
    calls, module = sampled
    episodes = copy.deepcopy(calls[0])
    for e in episodes:
        for sa in e.agent_episodes.values():
            del sa.extra_model_outputs[Columns.STATE_OUT]
    got = states_in(ArrayAddStates(as_learner_connector=True), module, episodes)
    want = states_in(AddStatesFromEpisodesToBatch(as_learner_connector=True), module, episodes)
    assert_identical(got, want)
