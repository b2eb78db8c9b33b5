"""MADDPG end to end on tiny budgets: the critic target and loss by hand, Polyak
steps, gradients through the Gumbel-softmax, checkpoints, CLI, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rllib_mappg import MADDPG, MADDPGConfig
from rllib_mappg.names import CRITIC_MODULE_ID

TINY_MODEL = {"actor_hidden": [16], "critic_hidden": [16]}


def tiny(env="mpe", env_config=None, **training):
    defaults = dict(env_steps_per_iteration=100, updates_per_iteration=2,
                    train_batch_size_per_learner=32, learning_starts=50,
                    replay_buffer_capacity=1000)
    defaults.update(training)
    return (
        MADDPGConfig()
        .environment(env, env_config=env_config or {"scenario": "simple_spread_v3", "N": 3})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
        .training(**defaults)
        .rl_module(model_config=TINY_MODEL)
        .debugging(seed=0)
    )


def module_params(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_training_fills_the_buffer_and_logs_losses():
    algo = tiny().build_algo()
    try:
        r1 = algo.train()
        r2 = algo.train()
    finally:
        algo.stop()
    assert r1["maddpg"]["buffer_size"] == 100 and r2["maddpg"]["buffer_size"] == 200
    assert r2["maddpg"]["updates"] == 2
    losses = r2["learners"][CRITIC_MODULE_ID]
    for key in ("critic_loss", "actor_loss", "q_mean", "target_mean"):
        assert np.isfinite(losses[key])
    assert np.isfinite(r2["env_runners"]["team_episode_return_mean"])


def test_no_update_before_learning_starts():
    algo = tiny(learning_starts=150).build_algo()
    try:
        learner = algo.learner_group._learner
        before = module_params(learner.module["shared_policy"])
        assert algo.train()["maddpg"]["updates"] == 0
        after = module_params(learner.module["shared_policy"])
        assert all(torch.equal(before[k], after[k]) for k in before)
        assert algo.train()["maddpg"]["updates"] == 2
    finally:
        algo.stop()


def _hand_batch(algo, batch_size=5):
    algo.train()  # fills the buffer (no update: learning_starts is high)
    return algo._buffer.sample(batch_size)


def test_critic_loss_and_target_by_hand_and_polyak_steps_of_exactly_tau():
    tau = 0.25
    algo = tiny(learning_starts=10_000, standardise_rewards=False, tau=tau, gamma=0.9).build_algo()
    try:
        batch = _hand_batch(algo)
        learner = algo.learner_group._learner
        actor = learner.module["shared_policy"]
        critic = learner.module[CRITIC_MODULE_ID]
        n = 3
        # By hand, before the update: one-hot argmax of the target actor's logits at
        # o', the target critic at (s', a'), y = r + gamma (1 - done) Q'.
        with torch.no_grad():
            target_joint = torch.cat([
                F.one_hot(actor._target_pi(torch.as_tensor(batch["next_obs"][i])).argmax(-1), 5).float()
                for i in range(n)], -1)
            ids = torch.eye(n)
            s2 = torch.as_tensor(batch["next_state"])
            q_next = torch.stack([
                critic._target_q(torch.cat([s2, target_joint, ids[i].expand(len(s2), n)], -1)).squeeze(-1)
                for i in range(n)], -1)
            y = (torch.as_tensor(batch["reward"]).unsqueeze(-1)
                 + 0.9 * (1 - torch.as_tensor(batch["terminated"])).unsqueeze(-1) * q_next)
            joint = torch.cat([F.one_hot(torch.as_tensor(batch["actions"][i]).long(), 5).float()
                               for i in range(n)], -1)
            s = torch.as_tensor(batch["state"])
            q = torch.stack([
                critic._q(torch.cat([s, joint, ids[i].expand(len(s), n)], -1)).squeeze(-1)
                for i in range(n)], -1)
            expected_loss = float(((q - y) ** 2).mean())
        critic_target_before = module_params(critic._target_q)
        actor_target_before = module_params(actor._target_pi)
        out = learner.maddpg_update([batch], agent_modules=algo._agent_modules,
                                    action_dims=algo._action_dims, discrete=algo._discrete)
        assert out["critic_loss"] == pytest.approx(expected_loss, rel=1e-5)
        assert out["target_mean"] == pytest.approx(float(y.mean()), rel=1e-5)
        # Targets move by exactly tau towards the updated online networks.
        for online, before, target in ((critic._q, critic_target_before, critic._target_q),
                                       (actor._pi, actor_target_before, actor._target_pi)):
            now = module_params(online)
            got = module_params(target)
            for k in before:
                torch.testing.assert_close(got[k], (1 - tau) * before[k] + tau * now[k])
    finally:
        algo.stop()


def test_actor_gradient_flows_through_the_gumbel_softmax_sample():
    algo = tiny(learning_starts=10_000, reg=0.0).build_algo()
    try:
        batch = _hand_batch(algo)
        learner = algo.learner_group._learner
        actor = learner.module["shared_policy"]
        before = module_params(actor._pi)
        learner.maddpg_update([batch], agent_modules=algo._agent_modules,
                              action_dims=algo._action_dims, discrete=algo._discrete)
        after = module_params(actor._pi)
        # With reg = 0 the only path from the actor loss to the actor is the
        # straight-through sample fed to the critic.
        assert any(not torch.equal(before[k], after[k]) for k in before)
    finally:
        algo.stop()


def test_continuous_actions_walker_one_actor_per_agent_and_noise_schedule():
    algo = tiny(env="mamujoco",
                env_config={"scenario": "Walker2d", "agent_conf": "2x3", "agent_obsk": 0,
                            "max_episode_steps": 50},
                share_policy=False, exploration_noise_std=0.3, exploration_noise_final_std=0.1,
                exploration_noise_anneal_timesteps=200).build_algo()
    try:
        r1 = algo.train()
        r2 = algo.train()
        assert set(algo._agent_modules) == {"agent_0", "agent_1"}
        assert r1["maddpg"]["noise_std"] == pytest.approx(0.2)  # after 100 of 200 steps
        assert r2["maddpg"]["noise_std"] == pytest.approx(0.1)
        runner_actor = algo.env_runner.module["agent_0"]
        assert float(runner_actor.noise_log_std) == pytest.approx(np.log(0.1))
        assert not hasattr(runner_actor, "_target_pi")  # inference-only copy
        assert np.isfinite(r2["learners"][CRITIC_MODULE_ID]["critic_loss"])
    finally:
        algo.stop()


FRESH_PROCESS_RESTORE = """
import json, sys
import numpy as np
from ray.rllib.algorithms.algorithm import Algorithm  # nothing from rllib_mappg first
algo = Algorithm.from_checkpoint(sys.argv[1])
learner = algo.learner_group._learner
out = {"type": type(algo).__name__, "iteration": algo.training_iteration,
       "buffer": len(algo._buffer), "buffer_reward_sum": float(algo._buffer.get_state()["data"]["reward"].sum())
       if algo._buffer.get_state()["data"] is not None else None,
       "params": {k: float(v.double().sum()) for mid in ("shared_policy", "shared_critic")
                  for k, v in ((mid + "/" + n, t) for n, t in learner.module[mid].state_dict().items())},
       "adam": float(sum(v["exp_avg"].double().sum() for v in
                         learner.get_optimizer("shared_policy").state_dict()["state"].values()))}
print(json.dumps(out))
algo.stop()
"""


@pytest.mark.parametrize("store_buffer", [True, False])
def test_checkpoint_round_trip_in_a_fresh_process(tmp_path, store_buffer):
    algo = tiny(store_buffer_in_checkpoints=store_buffer).build_algo()
    try:
        algo.train()
        algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
        learner = algo.learner_group._learner
        expected = {f"{mid}/{n}": float(t.double().sum())
                    for mid in ("shared_policy", CRITIC_MODULE_ID)
                    for n, t in learner.module[mid].state_dict().items()}
        adam = float(sum(v["exp_avg"].double().sum() for v in
                         learner.get_optimizer("shared_policy").state_dict()["state"].values()))
        reward_sum = float(algo._buffer.get_state()["data"]["reward"].sum())
    finally:
        algo.stop()
    proc = subprocess.run([sys.executable, "-c", FRESH_PROCESS_RESTORE, str(tmp_path / "ckpt")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["type"] == "MADDPG" and got["iteration"] == 2
    # Online and target networks of actor and critic, and Adam's moments.
    assert any("_target_pi" in k for k in got["params"]) and any("_target_q" in k for k in got["params"])
    for k, v in expected.items():
        assert got["params"][k] == pytest.approx(v, rel=1e-6, abs=1e-6), k
    assert got["adam"] == pytest.approx(adam, rel=1e-6)
    if store_buffer:
        assert got["buffer"] == 200 and got["buffer_reward_sum"] == pytest.approx(reward_sum)
    else:
        assert got["buffer"] == 0


def test_rllib_evaluate_runs_a_maddpg_checkpoint(tmp_path):
    from rllib_mappg.evaluation import evaluate_checkpoint

    algo = tiny().build_algo()
    try:
        algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    result = evaluate_checkpoint(tmp_path / "ckpt", episodes=2)
    assert result["algorithm"] == "MADDPG" and len(result["returns"]) == 2
    assert result["episode_length"]["mean"] == 25


@pytest.mark.parametrize("training,match", [
    ({"tau": 0.0}, r"tau must be a finite number in \(0, 1\], got 0.0"),
    ({"updates_per_iteration": -1}, "updates_per_iteration must be an int >= 0"),
    ({"exploration_noise_std": 0.0}, "exploration_noise_std must be a finite number > 0"),
    ({"replay_buffer_capacity": 0}, "replay_buffer_capacity must be an int >= 1, got 0"),
    ({"lr": -1e-3}, "lr must be a finite number >= 0"),
])
def test_bad_options_are_rejected_with_what_to_change(training, match):
    with pytest.raises(ValueError, match=match):
        tiny(**training).validate()


def test_unknown_key_names_the_closest_option():
    config = tiny().update_from_dict({"taus": 0.1})
    with pytest.raises(ValueError, match=r"'taus' \(did you mean 'tau'\?\)"):
        config.validate()


def test_maddpg_is_a_registered_trainable():
    from ray.tune.registry import get_trainable_cls

    assert get_trainable_cls("MADDPG") is MADDPG


def random_policy_team_return(episodes=400, seed=0):
    """Uniformly random actions on Spread-3, the same env and return convention."""
    from rllib_mappg.envs import MPEEnv

    env = MPEEnv({"scenario": "simple_spread_v3", "N": 3})
    rng = np.random.default_rng(seed)
    total = 0.0
    for ep in range(episodes):
        env.reset(seed=seed * 1000 + ep)
        for _ in range(env.episode_limit):
            _, rew, *_ = env.step({a: int(rng.integers(5)) for a in env.possible_agents})
            total += rew["agent_0"]
    return total / episodes


def test_a_short_spread3_run_beats_the_random_policy():
    """20k env steps (640 updates of 64-unit networks, ~15 s): the greedy actors' team
    return over 64 evaluation episodes beats uniformly random play by a wide margin
    (measured over seeds 0-4: -171 to -184 against random's ~-216)."""
    config = (
        MADDPGConfig()
        .environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3, "agent_id_in_obs": True})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=16)
        .training(env_steps_per_iteration=800, updates_per_iteration=32, train_batch_size_per_learner=256,
                  learning_starts=400, replay_buffer_capacity=100_000, lr=1e-3)
        .rl_module(model_config={"actor_hidden": [64, 64], "critic_hidden": [64, 64]})
        .evaluation(evaluation_config={"explore": False}, evaluation_duration=64,
                    evaluation_duration_unit="episodes")
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        before = algo.evaluate()["env_runners"]["team_episode_return_mean"]
        for _ in range(25):
            algo.train()
        after = algo.evaluate()["env_runners"]["team_episode_return_mean"]
    finally:
        algo.stop()
    random_return = random_policy_team_return()
    assert -225 < random_return < -207  # ~-216 over 1000 episodes (rllib_mappg.envs.mpe)
    assert after > random_return + 20, (before, after, random_return)
    assert after > before + 20, (before, after)
