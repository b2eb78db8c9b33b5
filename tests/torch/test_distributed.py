"""Several learners (num_learners=2): the same numbers as one learner on the same data.

Each learner of a 2-learner group gets half of the episodes (RLlib's sharding);
gradients are averaged over the learners (as RLlib's DDP does), advantages are
standardised and ValueNorm is updated over both shards. With shards of equal
size, the average of the two shards' mean losses is the whole batch's mean loss,
so a policy phase and an aux phase must end on the same parameters as one
learner on all the data, up to float32 summation order: atol 2e-5 on weights that
move by ~1e-3 per step.
"""

import copy

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from rllib_mappg import MAPPGConfig
from rllib_mappg.torch import distributed

ATOL = 2e-5


def _grad_worker(rank: int, init_file: str, out_file: str) -> None:
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=2)
    try:
        shared = torch.nn.Parameter(torch.zeros(3))
        only_rank0 = torch.nn.Parameter(torch.zeros(2))
        nobody = torch.nn.Parameter(torch.zeros(1))
        shared.grad = torch.full((3,), 1.0 + rank * 2)  # 1 and 3: mean 2
        if rank == 0:
            only_rank0.grad = torch.full((2,), 4.0)  # 4 and (missing = 0): mean 2
        finite = distributed.average_gradients([shared, only_rank0, nobody])
        bad = torch.nn.Parameter(torch.zeros(1))
        bad.grad = torch.tensor([float("nan") if rank == 1 else 1.0])
        finite_bad = distributed.average_gradients([bad])
        if rank == 0:
            torch.save({"shared": shared.grad, "only_rank0": only_rank0.grad,
                        "nobody": nobody.grad, "finite": finite, "finite_bad": finite_bad,
                        "max": distributed.all_reduce_max_int(7)}, out_file)
        else:
            distributed.all_reduce_max_int(9)
    finally:
        dist.destroy_process_group()


def test_average_gradients_counts_missing_gradients_as_zero_and_keeps_unused_ones_none(tmp_path):
    out = tmp_path / "out.pt"
    mp.spawn(_grad_worker, args=(str(tmp_path / "store"), str(out)), nprocs=2, join=True)
    got = torch.load(out)
    assert torch.equal(got["shared"], torch.full((3,), 2.0))
    assert torch.equal(got["only_rank0"], torch.full((2,), 2.0))
    # No learner had a gradient: the optimizer must skip it, as with one learner.
    assert got["nobody"] is None
    assert got["finite"] is True and got["finite_bad"] is False
    assert got["max"] == 9


def test_outside_a_group_the_helpers_change_nothing():
    p = torch.nn.Parameter(torch.zeros(2))
    p.grad = torch.ones(2)
    assert distributed.world_size() == 1 and distributed.rank() == 0
    assert distributed.average_gradients([p]) is True
    assert torch.equal(p.grad, torch.ones(2))
    assert distributed.all_reduce_max_int(3) == 3


def config(num_learners: int, model_config=None) -> MAPPGConfig:
    return (
        MAPPGConfig()
        .environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
        .learners(num_learners=num_learners, num_cpus_per_learner=0)
        .training(train_batch_size_per_learner=100, num_epochs=2, minibatch_size=None,
                  aux_interval=1, aux_epochs=2, aux_critic_epochs=1, lr=3e-3,
                  # The tuned examples' eps. With torch's 1e-8 the aux phase's first
                  # Adam step turns the KL gradient at pi = pi_k (zero up to float
                  # noise, ~1e-9) into a step of ~lr/10 whose sign is that noise.
                  adam_eps=1e-5)
        .rl_module(model_config=model_config or {
            "gru_hidden": 16, "hidden": [16], "input_size": 16, "critic_hidden": [16]})
        .debugging(seed=3)
    )


def weights(algo):
    per_learner = [r.get() for r in algo.learner_group.foreach_learner(
        lambda learner: {
            (mid, key): np.asarray(value)
            for mid, module_state in learner.get_state(components="rl_module")["rl_module"].items()
            for key, value in module_state.items()
        })] if algo.config.num_learners > 0 else [{
            (mid, key): np.asarray(value)
            for mid, module_state in algo.learner_group.get_state(
                components="learner/rl_module")["learner"]["rl_module"].items()
            for key, value in module_state.items()}]
    return per_learner


def assert_close(a, b, atol=ATOL):
    assert a.keys() == b.keys()
    diffs = {k: float(np.max(np.abs(a[k] - b[k]))) for k in a}
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= atol, f"largest difference {diffs[worst]} in {worst}"


@pytest.mark.parametrize("critic_gru_hidden", [0, 8])
def test_two_learners_on_halves_match_one_learner_on_all(critic_gru_hidden):
    model_config = {"gru_hidden": 16, "hidden": [16], "input_size": 16, "critic_hidden": [16],
                    "critic_gru_hidden": critic_gru_hidden}
    one = config(0, model_config).build_algo()
    two = config(2, model_config).build_algo()
    try:
        # 8 whole Spread episodes (25 steps each): 4 per learner, no episode split.
        episodes = one.env_runner.sample(num_episodes=8)
        assert sorted(len(e) for e in episodes) == [25] * 8
        two.learner_group.set_state(one.learner_group.get_state())
        start = weights(one)[0]
        assert_close(weights(two)[0], start, atol=0.0)

        def policy_phase(algo):
            return algo.learner_group.update(episodes=copy.deepcopy(episodes), num_epochs=2,
                                             minibatch_size=None)

        policy_phase(one)
        policy_phase(two)
        after_policy_one, (after_policy_two, other_learner) = weights(one)[0], weights(two)
        assert changed(start, after_policy_one)
        assert_close(other_learner, after_policy_two, atol=0.0)  # learners stay identical
        assert_close(after_policy_two, after_policy_one)

        aux_one = one.learner_group.foreach_learner(
            lambda learner: learner.run_aux_phase(kl_coeff=2.0))
        aux_two = two.learner_group.foreach_learner(
            lambda learner: learner.run_aux_phase(kl_coeff=2.0))
        after_aux_one, (after_aux_two, other_learner) = weights(one)[0], weights(two)
        assert changed(after_policy_one, after_aux_one)
        assert_close(other_learner, after_aux_two, atol=0.0)
        assert_close(after_aux_two, after_aux_one)

        # The aux-phase figures a 2-learner run logs equal the 1-learner ones.
        from rllib_mappg.algorithms.mappg.mappg import merge_aux_phase_results
        m1 = merge_aux_phase_results([r.get() for r in aux_one])
        m2 = merge_aux_phase_results([r.get() for r in aux_two])
        assert m1.keys() == m2.keys()
        for mid in m1:
            assert m1[mid].keys() == m2[mid].keys()
            for key in m1[mid]:
                assert m2[mid][key] == pytest.approx(m1[mid][key], rel=1e-4, abs=1e-6), (mid, key)
    finally:
        one.stop()
        two.stop()


def changed(a, b):
    return any(not np.array_equal(a[k], b[k]) for k in a)


def test_two_learners_with_uneven_shards_stay_identical_and_do_not_hang():
    algo = config(2).training(minibatch_size=40, aux_minibatch_size=30).build_algo()
    try:
        # 3 episodes: one learner gets two, the other one (RLlib splits none).
        episodes = algo.env_runner.sample(num_episodes=3)
        algo.learner_group.update(episodes=episodes, num_epochs=2, minibatch_size=40)
        algo.learner_group.foreach_learner(lambda learner: learner.run_aux_phase(kl_coeff=1.0))
        a, b = weights(algo)
        assert_close(a, b, atol=0.0)
    finally:
        algo.stop()


def test_a_nan_loss_on_one_learner_stops_both_with_the_message():
    algo = config(2).build_algo()
    try:
        episodes = algo.env_runner.sample(num_episodes=2)
        # Poison the one episode the second learner gets: its rewards become NaN.
        poisoned = episodes[1]
        for agent_episode in poisoned.agent_episodes.values():
            agent_episode.rewards.data[:] = np.nan
        with pytest.raises(Exception, match="not finite|is nan"):
            algo.learner_group.update(episodes=episodes, num_epochs=1, minibatch_size=None)
    finally:
        algo.stop()


def maddpg_config(num_learners: int):
    from rllib_mappg import MADDPGConfig

    # Box actions: the actor step is deterministic (tanh), unlike the Gumbel-softmax
    # sample of Discrete actions, which each learner would draw on its own.
    return (
        MADDPGConfig()
        .environment("mamujoco", env_config={"scenario": "Walker2d", "agent_conf": "2x3",
                                             "agent_obsk": 0})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
        .learners(num_learners=num_learners, num_cpus_per_learner=0)
        .training(env_steps_per_iteration=100, updates_per_iteration=0,
                  train_batch_size_per_learner=16, learning_starts=10_000,
                  replay_buffer_capacity=1000, lr=3e-3, share_policy=False)
        .rl_module(model_config={"actor_hidden": [16], "critic_hidden": [16]})
        .debugging(seed=0)
    )


def test_maddpg_two_learners_on_halves_match_one_learner_on_all():
    import tree

    one = maddpg_config(0).build_algo()
    two = maddpg_config(2).build_algo()
    try:
        one.train()  # fills the replay buffer; no update (learning_starts)
        two.learner_group.set_state(one.learner_group.get_state())
        kwargs = dict(agent_modules=list(one._agent_modules), action_dims=list(one._action_dims),
                      discrete=list(one._discrete))
        whole = [one._buffer.sample(32) for _ in range(3)]
        halves = [[tree.map_structure(lambda x: x[:16], b), tree.map_structure(lambda x: x[16:], b)]
                  for b in whole]
        out_one = one.learner_group._learner.maddpg_update(whole, **kwargs)
        out_two = [r.get() for r in two.learner_group.foreach_learner(
            lambda learner: learner.maddpg_update(halves, **kwargs))]
        after_one, (after_two, other) = weights(one)[0], weights(two)
        assert_close(other, after_two, atol=0.0)
        assert_close(after_two, after_one)
        assert np.mean([o["critic_loss"] for o in out_two]) == pytest.approx(
            out_one["critic_loss"], rel=1e-4)
    finally:
        one.stop()
        two.stop()
