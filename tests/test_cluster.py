"""MAPPG on a two-node Ray cluster (Ray's own test cluster: two raylets on this machine).

The head node runs the driver and two learners; the env runner is placed on the
second node through that node's custom resource. Checkpoints move between
2-learner and 1-learner runs in both directions; a killed env runner on the
second node is replaced and training goes on.
"""

import os
import signal

import numpy as np
import pytest
import ray
from ray.cluster_utils import Cluster

from rllib_mappg import MAPPGConfig, register_algorithms, register_envs

SECOND_NODE = "second_node"


def _new_session(**init_kwargs) -> None:
    ray.init(**init_kwargs)
    # Tune's registry does not outlive a Ray session: what the package registered at
    # import, again (tests after this module look "MAPPG" etc. up by name).
    register_envs()
    register_algorithms()


@pytest.fixture
def two_node_cluster(ray_session):
    # Leave the suite's single-node Ray instance for the cluster, then restore it.
    ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 2})
    second = cluster.add_node(num_cpus=1, resources={SECOND_NODE: 1})
    _new_session(address=cluster.address, log_to_driver=False)
    cluster.wait_for_nodes()
    try:
        yield cluster, second
    finally:
        ray.shutdown()
        cluster.shutdown()
        _new_session(num_cpus=2, include_dashboard=False, log_to_driver=False)


def config(num_learners: int) -> MAPPGConfig:
    return (
        MAPPGConfig()
        .environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3})
        .env_runners(num_env_runners=1, num_envs_per_env_runner=2,
                     custom_resources_per_env_runner={SECOND_NODE: 1})
        .learners(num_learners=num_learners, num_cpus_per_learner=1 if num_learners else "auto")
        .training(train_batch_size_per_learner=100, num_epochs=1, aux_interval=2,
                  aux_epochs=1, aux_critic_epochs=1)
        .rl_module(model_config={"gru_hidden": 16, "hidden": [16], "input_size": 16,
                                 "critic_hidden": [16]})
        .fault_tolerance(restart_failed_env_runners=True)
        .debugging(seed=0)
    )


def learner_weights(algo):
    if algo.config.num_learners == 0:
        states = [algo.learner_group.get_state(components="learner/rl_module")["learner"]]
    else:
        states = [r.get() for r in algo.learner_group.foreach_learner(
            lambda learner: learner.get_state(components="rl_module"))]
    return [{(mid, k): np.asarray(v) for mid, s in state["rl_module"].items() for k, v in s.items()}
            for state in states]


def aux_rows(algo):
    sizes = algo.learner_group.foreach_learner(lambda learner: learner.aux_buffer_size())
    return [r.get() if hasattr(r, "get") else r for r in sizes]


def runner_nodes(algo):
    return algo.env_runner_group.foreach_env_runner(
        lambda runner: ray.get_runtime_context().get_node_id(), local_env_runner=False)


def assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=str(k))


def test_two_learners_and_a_runner_on_the_second_node_train_checkpoint_and_restore(
        two_node_cluster, tmp_path):
    _, second = two_node_cluster
    algo = config(num_learners=2).build_algo()
    try:
        assert runner_nodes(algo) == [second.node_id]
        results = [algo.train() for _ in range(3)]
        assert [r["mappg"]["aux_phase_ran"] for r in results] == [0.0, 1.0, 0.0]
        aux = results[1]["learners"]
        assert np.isfinite(aux["shared_policy"]["aux_loss"])
        assert aux["__all_modules__"]["aux_num_sequences"] > 0
        first, other = learner_weights(algo)
        assert_same(first, other)
        # Iteration 3 is buffered for the next aux phase: each learner holds its shard.
        shards = aux_rows(algo)
        assert all(s["shared_policy"] > 0 for s in shards)
        checkpoint = algo.save_to_path(str(tmp_path / "two_learners"))
    finally:
        algo.stop()

    # Two learners -> one: same weights, and every buffered row of both learners.
    single = config(num_learners=0).build_algo()
    try:
        single.restore_from_path(checkpoint)
        assert_same(learner_weights(single)[0], first)
        assert aux_rows(single)[0]["shared_policy"] == sum(s["shared_policy"] for s in shards)
        assert single.train()["mappg"]["aux_phase_ran"] == 1.0
        checkpoint = single.save_to_path(str(tmp_path / "one_learner"))
        after_single = learner_weights(single)[0]
    finally:
        single.stop()

    # One learner -> two: both learners get the same weights.
    algo = config(num_learners=2).build_algo()
    try:
        algo.restore_from_path(checkpoint)
        for weights in learner_weights(algo):
            assert_same(weights, after_single)
        assert algo.train()["mappg"]["aux_phase_ran"] == 0.0
        first, other = learner_weights(algo)
        assert_same(first, other)
    finally:
        algo.stop()


def test_training_goes_on_after_the_second_nodes_env_runner_is_killed(two_node_cluster):
    _, second = two_node_cluster
    algo = config(num_learners=0).build_algo()
    try:
        algo.train()
        pids = algo.env_runner_group.foreach_env_runner(lambda runner: os.getpid(),
                                                        local_env_runner=False)
        os.kill(pids[0], signal.SIGKILL)
        sampled = []
        for _ in range(8):
            result = algo.train()
            sampled.append(result["env_runners"].get("num_env_steps_sampled", 0))
            if len(sampled) >= 2 and sampled[-1] > 0:
                break
        assert sampled[-1] > 0, f"no env steps after the kill: {sampled}"
        new_pids = algo.env_runner_group.foreach_env_runner(lambda runner: os.getpid(),
                                                            local_env_runner=False)
        assert len(new_pids) == 1 and new_pids[0] != pids[0]
        assert runner_nodes(algo) == [second.node_id]
    finally:
        algo.stop()
