"""ArrayZeroPad, ArrayAddOneTs and ArrayAddStates: the same learner batch as
RLlib's AddTimeDimToBatchAndZeroPad, AddOneTsToEpisodesAndTruncate and
AddStatesFromEpisodesToBatch."""

import copy

import numpy as np
import pytest
import torch
import tree

from ray.rllib.connectors.common.add_states_from_episodes_to_batch import (
    AddStatesFromEpisodesToBatch,
)
from ray.rllib.connectors.common.add_time_dim_to_batch_and_zero_pad import (
    AddTimeDimToBatchAndZeroPad,
)
from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.utils.postprocessing.zero_padding import create_mask_and_seq_lens
from ray.rllib.utils.spaces.space_utils import BatchedNdArray

from rllib_mappg.connectors.add_one_ts import ArrayAddOneTs
from rllib_mappg.connectors.add_states import ArrayAddStates
from rllib_mappg.connectors.zero_pad import ArrayZeroPad, mask_and_seq_lens
from tests.algorithms.mappg.test_mappg import tiny


def assert_identical(a, b, path="batch"):
    """Same nesting, keys in the same order, same types, dtypes, shapes and bits."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            assert_identical(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, (np.ndarray, torch.Tensor)):
        assert a.dtype == b.dtype and a.shape == b.shape, (path, a.dtype, b.dtype, a.shape, b.shape)
        x, y = (a.numpy(), b.numpy()) if isinstance(a, torch.Tensor) else (a, b)
        assert np.array_equal(x, y, equal_nan=True), path
    else:
        assert a == b, path


def episode_summary(episode):
    agents = sorted(episode.agent_episodes.items())
    return (episode.id_, len(episode), episode.is_terminated, episode.is_truncated, [
        (aid, sa.id_, sa.multi_agent_episode_id, len(sa), sa.t, sa.is_terminated, sa.is_truncated,
         np.asarray(sa.get_rewards()).tolist(), np.asarray(sa.get_actions()).tolist())
        for aid, sa in agents])


class _Module:
    """A stand-in RLModule: stateful, with a max_seq_len."""

    def __init__(self, max_seq_len, stateful=True):
        self.model_config = {"max_seq_len": max_seq_len}
        self._stateful = stateful

    def is_stateful(self):
        return self._stateful


@pytest.mark.parametrize("sampled_len", [80, 300])
def test_learner_pipeline_gives_rllibs_batch(sampled_len):
    # Episodes from a real MAPPG runner (2 envs: finished and cut episodes, several
    # sample() calls, so chunks with lookback), through the learner's own pipeline
    # (agent order, critic GAE) once with ArrayAddOneTs, ArrayZeroPad and ArrayAddStates
    # and once with RLlib's pieces in their place: every column of the final train batch identical,
    # and the episodes changed alike.
    algo = tiny(train_batch_size_per_learner=sampled_len).build_algo()
    try:
        learner = algo.learner_group._learner
        ours = learner._learner_connector
        assert any(type(c) is ArrayZeroPad for c in ours.connectors)
        assert any(type(c) is ArrayAddStates for c in ours.connectors)
        assert not any(type(c) in (AddTimeDimToBatchAndZeroPad, AddStatesFromEpisodesToBatch)
                       for c in ours.connectors)
        stock = copy.deepcopy(ours)
        for piece, rllib_piece in ((ArrayZeroPad, AddTimeDimToBatchAndZeroPad(as_learner_connector=True)),
                                   (ArrayAddOneTs, AddOneTsToEpisodesAndTruncate()),
                                   (ArrayAddStates, AddStatesFromEpisodesToBatch(as_learner_connector=True))):
            stock.insert_before(piece, rllib_piece)
            stock.remove(piece)
        assert [type(c).__name__ for c in stock.connectors][:4] == [
            "AddOneTsToEpisodesAndTruncate", "AddObservationsFromEpisodesToBatch",
            "AddColumnsFromEpisodesToTrainBatch", "AddTimeDimToBatchAndZeroPad"]
        assert "AddStatesFromEpisodesToBatch" in [type(c).__name__ for c in stock.connectors]
        for _ in range(2):
            episodes = algo.env_runner.sample(num_timesteps=sampled_len, explore=True)
            ours_eps, stock_eps = copy.deepcopy(episodes), copy.deepcopy(episodes)
            got = ours(rl_module=learner.module, batch={}, episodes=ours_eps,
                       shared_data={}, metrics=None)
            want = stock(rl_module=learner.module, batch={}, episodes=stock_eps,
                         shared_data={}, metrics=None)
            assert_identical(dict(got), dict(want))
            assert [episode_summary(e) for e in ours_eps] == [episode_summary(e) for e in stock_eps]
            assert got["shared_policy"][Columns.OBS]["obs"].shape[1] == 10  # max_seq_len
    finally:
        algo.stop()


def _both(batch, module, episodes=()):
    ours, theirs = {}, {}
    out_ours = ArrayZeroPad(as_learner_connector=True)(
        rl_module=module, batch=copy.deepcopy(batch), episodes=list(episodes), shared_data=ours)
    out_theirs = AddTimeDimToBatchAndZeroPad(as_learner_connector=True)(
        rl_module=module, batch=copy.deepcopy(batch), episodes=list(episodes), shared_data=theirs)
    assert ours == theirs
    return out_ours, out_theirs


@pytest.mark.parametrize("length", [1, 4, 5, 9, 10, 11])
def test_item_lists_of_every_kind_pad_as_rllib_pads_them(length):
    rng = np.random.default_rng(length)
    key = ("eps",)
    data = rng.normal(size=(length, 3)).astype(np.float32)
    split = max(1, length // 2)
    batch = {
        # One batched item (AddObservationsFromEpisodesToBatch's form), nested.
        Columns.OBS: {key: [{"state": BatchedNdArray(data[:, :2] * 2), "obs": BatchedNdArray(data)}]},
        # Deeper nesting (dm-tree's path), keys not in sorted order.
        "nested": {key: [{"z": (BatchedNdArray(data[:, 0]), BatchedNdArray(data[:, 1:])),
                          "a": BatchedNdArray(data[:, 2])}]},
        # Several batched items in one list.
        Columns.ACTIONS: {key: [BatchedNdArray(np.arange(split, dtype=np.int32)),
                                BatchedNdArray(np.arange(split, length, dtype=np.int32))]},
        # One Python value per step (AddOneTsToEpisodesAndTruncate's flags).
        Columns.TERMINATEDS: {key: [bool(i % 2) for i in range(length)]},
        Columns.REWARDS: {key: [float(i) for i in range(length)]},
        # Batched then single items (chunk-aligned, which RLlib's function needs):
        # handed to RLlib's function.
        "mixed": {key: [BatchedNdArray(data[:5]), *list(data[5:])]},
        Columns.INFOS: {key: [{} for _ in range(length)]},
    }
    got, want = _both(batch, _Module(max_seq_len=5))
    assert_identical(got, want)
    n_chunks = -(-length // 5)
    assert len(got[Columns.OBS][key]) == n_chunks


def test_stateless_modules_stay_unpadded_and_masks_match():
    class Multi(dict):
        model_config = {"max_seq_len": 4}

        def is_stateful(self):
            return True

    module = Multi(a=_Module(4), b=_Module(4, stateful=False))
    items = {("e", "x", "a"): [BatchedNdArray(np.ones(6))], ("e", "y", "b"): [BatchedNdArray(np.ones(6))]}
    got, want = _both({Columns.OBS: items}, module)
    assert_identical(got, want)
    assert len(got[Columns.OBS][("e", "y", "b")]) == 1  # untouched
    for length in range(0, 23):
        mask, lens = mask_and_seq_lens(length, 10)
        want_mask, want_lens = create_mask_and_seq_lens(length, 10)
        assert lens == want_lens
        assert_identical([np.asarray(m) for m in mask], want_mask)


def test_env_to_module_use_is_rllibs_path():
    batch = {Columns.OBS: [np.zeros((2, 3), np.float32)]}
    piece = ArrayZeroPad(as_learner_connector=False)
    shared = {}
    out = piece(rl_module=_Module(5), batch=copy.deepcopy(batch), episodes=[], shared_data=shared)
    assert shared == {"_added_single_ts_time_rank": True}
    tree.assert_same_structure(out, batch)


@pytest.mark.parametrize("seed", range(4))
def test_episode_padding_and_unpadding_match_rllibs_functions(seed):
    from ray.rllib.utils.postprocessing.zero_padding import (
        split_and_zero_pad_n_episodes,
        unpad_data_if_necessary,
    )

    from rllib_mappg.connectors.zero_pad import pad_episodes, unpad_episodes

    rng = np.random.default_rng(seed)
    lens = list(rng.integers(1, 27, size=int(rng.integers(1, 40))))
    T = int(rng.integers(1, 12))
    rows = rng.normal(size=sum(lens)).astype(np.float32)
    padded = pad_episodes(rows, lens, T)
    want = np.stack(split_and_zero_pad_n_episodes(rows, episode_lens=lens, max_seq_len=T), axis=0)
    assert_identical(padded, want)
    assert_identical(unpad_episodes(padded, lens), unpad_data_if_necessary(lens, want))
    assert_identical(unpad_episodes(rows, lens), rows)  # 1-D data: as it is
    wide = rng.normal(size=(sum(lens), 3))
    assert np.array_equal(unpad_episodes(pad_episodes(wide, lens, T), lens), wide)
