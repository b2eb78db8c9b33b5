"""The thread-sharded policy-phase step: same update as one pass, views not copies."""

import copy

import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns

from rllib_mappg import MAPPGConfig
from rllib_mappg.torch.thread_shards import ThreadShards, split_rows


def test_split_rows_gives_contiguous_views_of_every_column():
    batch = {"a": {Columns.OBS: {"obs": torch.arange(40.0).view(10, 4)},
                   Columns.LOSS_MASK: torch.ones(10, dtype=torch.bool)},
             "b": {Columns.ACTIONS: torch.arange(12)}}
    shards = split_rows(batch, 2, min_rows=3)
    assert [s["a"][Columns.OBS]["obs"].shape[0] for s in shards] == [5, 5]
    assert [s["b"][Columns.ACTIONS].tolist() for s in shards] == [list(range(6)), list(range(6, 12))]
    # Views: no copy of the minibatch per shard.
    assert shards[1]["a"][Columns.OBS]["obs"].data_ptr() == batch["a"][Columns.OBS]["obs"][5].data_ptr()


@pytest.mark.parametrize("batch", [
    {"a": {"x": torch.zeros(5, 2)}},                          # too few rows for 2 x 3
    {"a": {"x": torch.zeros(10, 2), "y": torch.zeros(9)}},    # a column off the row axis
    {"a": {"x": torch.zeros(10, 2), "n": torch.tensor(3.0)}},  # a scalar
])
def test_split_rows_declines_what_it_cannot_split(batch):
    assert split_rows(batch, 2, min_rows=3) is None


def test_gradients_are_the_sum_over_shards_in_shard_order():
    w = torch.tensor([1.0, 2.0], requires_grad=True)
    unused = torch.zeros(1, requires_grad=True)
    x = torch.tensor([[1.0, 0.0], [0.0, 1.0], [3.0, 4.0], [1.0, 1.0]])
    pool = ThreadShards(2, min_rows=1)
    try:
        shards = split_rows({"m": {"x": x}}, 2, min_rows=1)
        grads, outs = pool.gradients(shards, lambda s: {"loss": (s["m"]["x"] @ w).sum()},
                                     [w, unused])
    finally:
        pool.shutdown()
    assert grads[0].tolist() == x.sum(0).tolist()
    assert grads[1] is None
    assert [o["loss"].item() for o in outs] == [3.0, 14.0]  # 1 + 2; (3 + 8) + (1 + 2)
    assert not outs[0]["loss"].requires_grad


def restore(learner, state) -> None:
    learner.set_state(copy.deepcopy(state))
    # Learner.set_state skips module weights whose weights_seq_no it has seen already.
    learner.module.set_state(copy.deepcopy(state["rl_module"]))


def tiny_config(share_policy: bool, shards: int) -> MAPPGConfig:
    return (MAPPGConfig()
            .environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(train_batch_size_per_learner=400, num_epochs=2, share_policy=share_policy,
                      use_aux_phase=False, learner_thread_shards=shards)
            .rl_module(model_config={"gru_hidden": 16, "hidden": [16], "input_size": 16,
                                     "layer_norm": True})
            .debugging(seed=0))


@pytest.mark.parametrize("share_policy", [True, False])
def test_sharded_policy_phase_step_equals_one_pass(share_policy):
    algo = tiny_config(share_policy, shards=2).build_algo()
    try:
        learner = algo.learner_group._learner
        assert learner._thread_shards is not None
        episodes = algo.env_runner.sample(num_timesteps=400)
        start = copy.deepcopy(learner.get_state())
        results = {}
        pool = learner._thread_shards
        for name, pool in [("sharded", pool), ("sharded_again", pool), ("one_pass", None)]:
            restore(learner, start)
            learner._thread_shards = pool
            calls = []
            if pool is not None:
                original = type(learner)._sharded_update
                learner._sharded_update = lambda b, s: (calls.append(1), original(learner, b, s))[1]
            metrics = algo.learner_group.update(episodes=copy.deepcopy(episodes), num_epochs=2)
            state = learner.get_state()["rl_module"]
            results[name] = ({mid: {k: np.array(v) for k, v in w.items()} for mid, w in state.items()},
                             metrics)
            if pool is not None:
                assert len(calls) == 2  # both epochs' steps took the sharded path
    finally:
        algo.stop()
    (sharded, m_sharded), (one_pass, m_one) = results["sharded"], results["one_pass"]
    # Reproducible: the shards' gradients are summed in shard order, not as they finish.
    for mid, weights in sharded.items():
        for key, value in weights.items():
            assert np.array_equal(value, results["sharded_again"][0][mid][key]), (mid, key)
    moved = False
    for mid, weights in one_pass.items():
        for key, value in weights.items():
            np.testing.assert_allclose(sharded[mid][key], value, rtol=1e-5, atol=1e-6,
                                       err_msg=f"{mid}/{key}")
            moved |= not np.array_equal(value, np.array(start["rl_module"][mid][key]))
    assert moved
    peek = lambda v: v.peek() if hasattr(v, "peek") else v  # noqa: E731
    logged = 0
    for mid in one_pass:
        for key in ("policy_loss", "entropy", "clip_fraction", "vf_loss"):
            if key in m_one[0].get(mid, {}):
                logged += 1
                assert peek(m_sharded[0][mid][key]) == pytest.approx(peek(m_one[0][mid][key]),
                                                                    rel=1e-4, abs=1e-6)
    assert logged >= 4


@pytest.mark.parametrize("aux_optimizer", ["separate", "shared"])
def test_sharded_aux_phase_equals_one_pass(aux_optimizer):
    config = tiny_config(True, shards=2).training(
        use_aux_phase=True, aux_interval=2, aux_epochs=2, aux_critic_epochs=2,
        aux_optimizer=aux_optimizer)
    algo = config.build_algo()
    try:
        learner = algo.learner_group._learner
        algo.train()  # one policy phase: one iteration in the aux buffer
        start = copy.deepcopy(learner.get_state())
        results = {}
        for name, pool in [("sharded", learner._thread_shards), ("one_pass", None)]:
            restore(learner, start)
            learner._thread_shards = pool
            learner._aux_optimizers = {}  # made on first use: fresh Adam states for both
            torch.manual_seed(0)  # the same minibatch order
            calls = []
            original = type(learner)._shard_gradients
            learner._shard_gradients = lambda *a: (calls.append(1), original(learner, *a))[1]
            metrics = learner.run_aux_phase(kl_coeff=2.0)
            # 2 actor + 2 critic epochs of one minibatch, all in thread shards (or none).
            assert len(calls) == (4 if pool is not None else 0)
            state = learner.get_state()["rl_module"]
            results[name] = ({mid: {k: np.array(v) for k, v in w.items()}
                              for mid, w in state.items()}, metrics)
    finally:
        algo.stop()
    (sharded, m_sharded), (one_pass, m_one) = results["sharded"], results["one_pass"]
    for mid, weights in one_pass.items():
        for key, value in weights.items():
            np.testing.assert_allclose(sharded[mid][key], value, rtol=1e-5, atol=1e-6,
                                       err_msg=f"{mid}/{key}")
    assert not np.array_equal(one_pass["shared_policy"]["_aux_value_head.weight"],
                              np.array(start["rl_module"]["shared_policy"]["_aux_value_head.weight"]))
    for mid, values in m_one.items():
        for key, value in values.items():
            assert m_sharded[mid][key] == pytest.approx(value, rel=1e-4, abs=1e-7), (mid, key)
