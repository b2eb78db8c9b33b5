"""MAPPG end to end on tiny budgets: aux cadence, metrics, ablation switches, errors."""

import os

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.tune.registry import register_env

from rllib_mappg import MAPPG, MAPPGConfig, MAPPOConfig
from rllib_mappg.names import CRITIC_MODULE_ID, TEAM_RETURN_KEY


def tiny(config_cls=MAPPGConfig, env="mpe", env_config=None, **training):
    defaults = dict(train_batch_size_per_learner=100, num_epochs=1, aux_interval=2,
                    aux_epochs=1, aux_critic_epochs=1)
    defaults.update(training)
    return (
        config_cls()
        .environment(env, env_config=env_config or {"scenario": "simple_spread_v3", "N": 3})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
        .training(**defaults)
        .rl_module(model_config={"gru_hidden": 16, "hidden": [16, 16], "input_size": 16})
        .debugging(seed=0)
    )


def params(algo, module_id):
    state = algo.learner_group.get_state(components=f"learner/rl_module/{module_id}")
    flat = state["learner"]["rl_module"][module_id]
    return {k: np.array(v) for k, v in flat.items()}


def changed(before, after):
    return any(not np.array_equal(before[k], after[k]) for k in before)



@pytest.mark.parametrize("share_policy", [True, False])
def test_array_connectors_train_exactly_as_rllibs_own_pieces(share_policy):
    # 45 env steps per env and iteration: episode chunks end mid-episode too.
    runs = {}
    for arrays in (True, False):
        algo = tiny(train_batch_size_per_learner=90, share_policy=share_policy,
                    use_array_connectors=arrays).build_algo()
        try:
            pieces = {type(c).__name__ for c in algo.learner_group._learner._learner_connector.connectors}
            ours = {"ArrayAddOneTs", "ArrayZeroPad", "ArrayAddStates"}
            rllibs = {"AddOneTsToEpisodesAndTruncate", "AddTimeDimToBatchAndZeroPad",
                      "AddStatesFromEpisodesToBatch"}
            assert (ours if arrays else rllibs) <= pieces and not (rllibs if arrays else ours) & pieces
            losses = [{mid: v.get("total_loss") for mid, v in algo.train()["learners"].items()
                       if isinstance(v, dict)} for _ in range(2)]
            runs[arrays] = losses, {mid: params(algo, mid) for mid in algo.learner_group.get_state(
                components="learner/rl_module")["learner"]["rl_module"]}
        finally:
            algo.stop()
    (losses_a, weights_a), (losses_r, weights_r) = runs[True], runs[False]
    assert losses_a == losses_r
    assert weights_a.keys() == weights_r.keys()
    for mid in weights_a:
        assert not changed(weights_a[mid], weights_r[mid]), mid

def test_aux_phase_runs_every_k_iterations_with_metrics():
    algo = tiny(aux_interval=2).build_algo()
    try:
        results = [algo.train() for _ in range(4)]
    finally:
        algo.stop()
    ran = [r["mappg"]["aux_phase_ran"] for r in results]
    assert ran == [0.0, 1.0, 0.0, 1.0]
    aux = results[1]["learners"]
    for key in ("aux_value_loss", "aux_kl", "aux_loss"):
        assert np.isfinite(aux["shared_policy"][key])
    assert np.isfinite(aux[CRITIC_MODULE_ID]["aux_critic_loss"])
    assert aux["__all_modules__"]["md_beta"] == pytest.approx(results[1]["mappg"]["md_beta"])
    # Two iterations of 100 env steps x 3 agents went into the phase.
    assert aux["__all_modules__"]["aux_num_sequences"] > 0
    assert results[1]["mappg"]["aux_phase_time_s"] > 0
    assert np.isfinite(results[-1]["env_runners"][TEAM_RETURN_KEY])
    # Every agent gets the team reward: the summed return is 3x the team return.
    env = results[-1]["env_runners"]
    assert env["episode_return_mean"] == pytest.approx(3 * env[TEAM_RETURN_KEY], rel=1e-6)


def test_md_beta_follows_the_t_k_schedule():
    algo = tiny(aux_interval=1, md_t_start=1.0, md_t_end=0.5, md_anneal_timesteps=400).build_algo()
    try:
        betas = [algo.train()["mappg"]["md_beta"] for _ in range(2)]
    finally:
        algo.stop()
    # After 100 and 200 sampled env steps: t = 1 - 0.5 * steps / 400.
    assert betas == pytest.approx([1 / 0.875, 1 / 0.75])


def test_mappo_config_never_runs_aux_phase():
    algo = tiny(MAPPOConfig, aux_interval=1).build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        sizes = algo.learner_group.foreach_learner(lambda l: l.aux_buffer_size())
    finally:
        algo.stop()
    assert [r["mappg"]["aux_phase_ran"] for r in results] == [0.0, 0.0]
    assert [s.get() for s in sizes] == [{}]


@pytest.mark.parametrize(
    "variant,aux_epochs,aux_critic_epochs,aux_kl",
    [("MAPPG", 1, 1, "mirror_descent"), ("NV", 1, 0, "mirror_descent"),
     ("NMD", 1, 1, "ppg"), ("NA", 1, 0, "ppg")],
)
def test_ablations_switch_exactly_their_terms(variant, aux_epochs, aux_critic_epochs, aux_kl):
    # aux_interval large: the buffer fills, then the phase is run by hand.
    algo = tiny(aux_interval=1000, aux_epochs=aux_epochs, aux_critic_epochs=aux_critic_epochs,
                aux_kl=aux_kl, beta_clone=0.3).build_algo()
    try:
        algo.train()
        actor0, critic0 = params(algo, "shared_policy"), params(algo, CRITIC_MODULE_ID)
        beta = algo.config.md_beta(10**9)
        out = [r.get() for r in algo.learner_group.foreach_learner(
            lambda l, b=beta: l.run_aux_phase(kl_coeff=b))][0]
        actor1, critic1 = params(algo, "shared_policy"), params(algo, CRITIC_MODULE_ID)
    finally:
        algo.stop()
    assert changed(actor0, actor1)
    assert changed(critic0, critic1) == (aux_critic_epochs > 0)
    assert ("aux_critic_loss" in out.get(CRITIC_MODULE_ID, {})) == (aux_critic_epochs > 0)
    # PPG keeps its fixed beta_clone; mirror descent uses 1/t_k (1/md_t_end at the end).
    assert beta == pytest.approx(0.3 if aux_kl == "ppg" else 1 / 0.1)
    assert out["__all_modules__"]["md_beta"] == pytest.approx(beta)


def test_no_parameter_sharing_on_mamujoco_gives_one_actor_per_agent_and_one_critic():
    config = tiny(env="mamujoco", share_policy=False,
                  env_config={"scenario": "Walker2d", "agent_conf": "2x3", "max_episode_steps": 30})
    algo = config.build_algo()
    try:
        result = algo.train()
        modules = set([r.get() for r in algo.learner_group.foreach_learner(lambda l: list(l.module.keys()))][0])
        runner_modules = set(algo.env_runner.module.keys())
    finally:
        algo.stop()
    assert modules == {"agent_0", "agent_1", CRITIC_MODULE_ID}
    # The critic never ships to env runners.
    assert runner_modules == {"agent_0", "agent_1"}
    assert result["env_runners"]["episode_len_mean"] <= 30


def test_mlp_actor_trains_through_both_phases_and_acts_from_its_placeholder_state():
    # gru_hidden 0 (HARL's MLP MAPPO): the policy and aux phases both update it.
    config = tiny(env="mamujoco", aux_interval=1,
                  env_config={"scenario": "Walker2d", "agent_conf": "2x3",
                              "observation_rule": "happo", "max_episode_steps": 30})
    config.rl_module(model_config={"gru_hidden": 0, "hidden": [16, 16], "input_size": 16})
    algo = config.build_algo()
    try:
        before = params(algo, "shared_policy")
        result = algo.train()
        after = params(algo, "shared_policy")
        runner_state = algo.env_runner.module["shared_policy"].get_initial_state()
    finally:
        algo.stop()
    assert result["mappg"]["aux_phase_ran"] == 1.0
    assert np.isfinite(result["learners"]["shared_policy"]["aux_value_loss"])
    assert changed(before, after)
    assert not any("_gru" in k for k in after)
    assert runner_state["h"].shape == (1,)


def test_checkpoint_round_trip_keeps_actor_outputs_and_value_norm(tmp_path):
    algo = tiny().build_algo()
    try:
        algo.train()
        algo.save_to_path(str(tmp_path))
        critic_before = params(algo, CRITIC_MODULE_ID)
        actor_before = algo.env_runner.module["shared_policy"]
    finally:
        pass
    restored = Algorithm.from_checkpoint(str(tmp_path))
    try:
        critic_after = params(restored, CRITIC_MODULE_ID)
        actor_after = restored.env_runner.module["shared_policy"]
        obs_space = actor_before.observation_space
        b = {
            Columns.OBS: {k: torch.as_tensor(np.stack([s.sample() for _ in range(4)]))[:, None]
                          for k, s in obs_space.spaces.items()},
            Columns.STATE_IN: {"h": torch.randn(4, 16)},
        }
        with torch.no_grad():
            torch.testing.assert_close(
                actor_before.forward_inference(b)[Columns.ACTION_DIST_INPUTS],
                actor_after.forward_inference(b)[Columns.ACTION_DIST_INPUTS])
        for k in critic_before:
            np.testing.assert_array_equal(critic_before[k], critic_after[k])
        assert "value_norm.debiasing_term" in critic_after
        assert float(critic_after["value_norm.debiasing_term"]) > 0
        assert isinstance(restored, MAPPG)
        restored.train()
    finally:
        algo.stop()
        restored.stop()


class _NoStateEnv(MultiAgentEnv):
    def __init__(self, config=None):
        super().__init__()
        self.agents = self.possible_agents = ["a", "b"]
        self.observation_spaces = {a: gym.spaces.Box(-1, 1, (2,), np.float32) for a in self.agents}
        self.action_spaces = {a: gym.spaces.Discrete(2) for a in self.agents}

    def reset(self, *, seed=None, options=None):
        return {a: np.zeros(2, np.float32) for a in self.agents}, {}

    def step(self, actions):
        raise NotImplementedError


def _no_state_env(cfg):
    return _NoStateEnv(cfg)


@pytest.mark.parametrize(
    "training,match",
    [
        ({"aux_interval": 0}, "aux_interval"),
        ({"aux_epochs": -1}, "aux_epochs must be an int >= 0, got -1"),
        ({"aux_critic_epochs": -2}, "aux_critic_epochs must be an int >= 0, got -2"),
        ({"aux_kl": "reverse"}, "aux_kl must be one of"),
        ({"md_t_start": 0.5, "md_t_end": 0.9}, "md_t_end .* must be <= md_t_start"),
        ({"md_t_end": 0.0}, "md_t_end must be a finite number > 0, got 0.0"),
        ({"md_anneal": "cosine"}, "md_anneal must be one of"),
        ({"adam_eps": 0.0}, "adam_eps must be a finite number > 0"),
        ({"aux_optimizer": "own"}, "aux_optimizer must be one of"),
        ({"bootstrap_time_limit": "yes"}, "bootstrap_time_limit must be true or false"),
    ],
)
def test_bad_aux_options_fail_before_any_worker_starts(training, match):
    with pytest.raises(ValueError, match=match):
        tiny(**training).validate()


def test_config_key_typo_suggests_the_closest_key():
    config = MAPPGConfig().update_from_dict({"aux_intervall": 3})
    with pytest.raises(ValueError, match="'aux_intervall' \\(did you mean 'aux_interval'\\?\\)"):
        config.validate()


def test_unknown_model_config_key_is_rejected():
    with pytest.raises(ValueError, match="gru_hiden"):
        tiny().rl_module(model_config={"gru_hiden": 8}).validate()


@pytest.mark.parametrize("model_config,match", [
    ({"activation": "gelu"}, "activation.*'relu' or 'tanh'"),
    ({"layer_norm": 1}, "layer_norm.*must be a bool"),
    ({"orthogonal_init": "true"}, "orthogonal_init.*must be a bool"),
])
def test_bad_network_options_are_rejected(model_config, match):
    with pytest.raises(ValueError, match=match):
        tiny().rl_module(model_config=model_config).validate()


def test_adam_eps_reaches_every_optimizer():
    algo = tiny(adam_eps=1e-5).build_algo()
    try:
        learner = algo.learner_group._learner
        eps = {mid: [o.defaults["eps"] for _, o in learner.get_optimizers_for_module(mid)]
               for mid in learner.module.keys()}
    finally:
        algo.stop()
    assert eps == {"shared_policy": [1e-5], CRITIC_MODULE_ID: [1e-5]}


@pytest.mark.parametrize("aux_minibatch_size,expected", [(None, 3), (150, 6), (10_000, 1)])
def test_aux_minibatches_are_sized_like_the_policy_phase(aux_minibatch_size, expected):
    # 3 buffered iterations of 100 env steps x 3 agents = 900 steps of the shared actor.
    algo = tiny(aux_interval=3, aux_minibatch_size=aux_minibatch_size, aux_critic_epochs=0,
                minibatch_size=None).build_algo()
    steps = []
    learner = algo.learner_group._learner
    original = learner.aux_actor_step
    learner.aux_actor_step = lambda *args: (steps.append(1), original(*args))
    try:
        for _ in range(3):
            algo.train()
    finally:
        algo.stop()
    # One aux epoch (tiny's aux_epochs=1): one actor aux step per minibatch.
    assert len(steps) == expected


def test_env_without_global_state_is_rejected():
    # Registered here, not at import: Tune's registry forgets registrations when a
    # test (tests/test_cluster.py) swaps the Ray session.
    register_env("no_state_env", _no_state_env)
    with pytest.raises(ValueError, match="global state"):
        MAPPGConfig().environment("no_state_env").validate()


def test_shared_policy_with_different_action_spaces_is_rejected():
    with pytest.raises(ValueError, match="share_policy: False"):
        tiny(env_config={"scenario": "simple_speaker_listener_v4"}).validate()


@pytest.mark.parametrize("num_env_runners", [1, 2])
def test_trains_with_remote_env_runners(num_env_runners):
    config = tiny(aux_interval=1).env_runners(num_env_runners=num_env_runners,
                                              num_cpus_per_env_runner=0.5)
    algo = config.build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        # Weights reach the runners after every iteration, the critic never does.
        runner_modules = algo.env_runner_group.foreach_env_runner(
            lambda r: sorted(r.module.keys()), local_env_runner=False)
    finally:
        algo.stop()
    assert results[-1]["mappg"]["aux_phase_ran"] == 1.0
    assert results[-1]["num_env_steps_sampled_lifetime"] == 200
    assert runner_modules == [["shared_policy"]] * num_env_runners


def test_restore_mid_cycle_keeps_aux_timing_t_k_and_buffered_data(tmp_path):
    def config():
        return tiny(aux_interval=3, md_t_end=0.5, md_anneal_timesteps=600)

    straight = config().build_algo()
    try:
        expected = [straight.train() for _ in range(3)][-1]
    finally:
        straight.stop()

    first = config().build_algo()
    try:
        first.train()
        first.train()
        first.save_to_path(str(tmp_path))
    finally:
        first.stop()
    resumed = Algorithm.from_checkpoint(str(tmp_path))
    try:
        got = resumed.train()
    finally:
        resumed.stop()
    assert got["training_iteration"] == expected["training_iteration"] == 3
    assert got["mappg"]["aux_phase_ran"] == expected["mappg"]["aux_phase_ran"] == 1.0
    assert got["mappg"]["md_beta"] == pytest.approx(expected["mappg"]["md_beta"])
    # The phase trained on all three iterations' data, two of them from the checkpoint.
    n = "aux_num_sequences"
    assert got["learners"]["__all_modules__"][n] == expected["learners"]["__all_modules__"][n]


def actor_outputs(module, inputs):
    """Action-distribution inputs of ``module`` for numpy obs/state/h arrays."""
    with torch.no_grad():
        return module.forward_inference({
            Columns.OBS: {"obs": torch.as_tensor(inputs["obs"]), "state": torch.as_tensor(inputs["state"])},
            Columns.STATE_IN: {"h": torch.as_tensor(inputs["h"])},
        })[Columns.ACTION_DIST_INPUTS].numpy()


FRESH_PROCESS_RESTORE = """
import json, sys
import numpy as np, torch
from ray.rllib.algorithms.algorithm import Algorithm  # nothing from rllib_mappg first
from ray.rllib.core.columns import Columns
algo = Algorithm.from_checkpoint(sys.argv[1])
inputs = np.load(sys.argv[2])
module = algo.env_runner.module["shared_policy"]
sys.path.insert(0, sys.argv[3])
from test_mappg import actor_outputs
out = actor_outputs(module, inputs)
steps = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"))
print(json.dumps({"out": out.tolist(), "iteration": algo.training_iteration,
                  "md_beta": algo.config.md_beta(steps), "type": type(algo).__name__}))
algo.stop()
"""


def test_restore_in_a_fresh_process_gives_identical_actor_and_schedule(tmp_path):
    import json
    import subprocess
    import sys

    algo = tiny(md_t_end=0.5, md_anneal_timesteps=400).build_algo()
    try:
        algo.train()
        algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
        module = algo.env_runner.module["shared_policy"]
        rng = np.random.default_rng(0)
        space = module.observation_space
        inputs = {"obs": rng.normal(size=(3, 1) + space["obs"].shape).astype(np.float32),
                  "state": rng.normal(size=(3, 1) + space["state"].shape).astype(np.float32),
                  "h": rng.normal(size=(3, 16)).astype(np.float32)}
        np.savez(tmp_path / "inputs.npz", **inputs)
        expected = actor_outputs(module, inputs)
        steps = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"))
        expected_beta = algo.config.md_beta(steps)
    finally:
        algo.stop()
    proc = subprocess.run(
        [sys.executable, "-c", FRESH_PROCESS_RESTORE, str(tmp_path / "ckpt"), str(tmp_path / "inputs.npz"),
         os.path.dirname(__file__)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(np.array(got["out"]), expected, rtol=0, atol=1e-6)
    assert got["iteration"] == 2 and got["type"] == "MAPPG"
    assert got["md_beta"] == pytest.approx(expected_beta)


def _adam_state(optim):
    return {k: v.clone() for k, v in optim.state_dict()["state"][0].items()}


@pytest.mark.parametrize("aux_optimizer", ["separate", "shared"])
def test_aux_optimizer_keeps_or_shares_the_policy_phase_adam(aux_optimizer):
    algo = tiny(aux_optimizer=aux_optimizer, aux_interval=2).build_algo()
    try:
        algo.train()
        learner = algo.learner_group._learner
        policy_optim = learner.get_optimizers_for_module("shared_policy")[0][1]
        before_policy_phase = _adam_state(policy_optim)
        algo.train()  # policy phase, then the aux phase
        after = _adam_state(policy_optim)
        # Replay the second policy phase alone: its Adam step count is one more.
        state = learner.get_state()
    finally:
        algo.stop()
    steps = after["step"] - before_policy_phase["step"]
    if aux_optimizer == "separate":
        assert steps == 1  # tiny: one policy-phase epoch of one minibatch
        assert "mappg_aux_optimizers" in state
        assert state["mappg_aux_optimizers"]["shared_policy"]["state"][0]["step"] > 0
    else:
        assert steps > 1  # the aux steps went through the same Adam
        assert "mappg_aux_optimizers" not in state


def test_aux_optimizer_state_survives_a_checkpoint(tmp_path):
    algo = tiny(aux_optimizer="separate", aux_interval=1).build_algo()
    try:
        algo.train()
        saved = algo.learner_group._learner._aux_optimizers["shared_policy"].state_dict()
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = Algorithm.from_checkpoint(path)
    try:
        again = restored.learner_group._learner._aux_optimizers["shared_policy"].state_dict()
    finally:
        restored.stop()
    for key in ("exp_avg", "exp_avg_sq", "step"):
        assert torch.equal(torch.as_tensor(saved["state"][3][key]), torch.as_tensor(again["state"][3][key]))


def test_factored_reference_actions_train_through_both_phases_and_act_as_pairs():
    # env_config factored_actions: Reference's agents act with MultiDiscrete([5, 10]),
    # one categorical per entry (the official MAPPO's actor), through sampling, the
    # policy phase, the aux phase's KL and greedy acting.
    config = tiny(aux_interval=1, env_config={"scenario": "simple_reference_v3",
                                              "factored_actions": True})
    algo = config.build_algo()
    try:
        before = params(algo, "shared_policy")
        result = algo.train()
        after = params(algo, "shared_policy")
        module = algo.env_runner.module["shared_policy"]
        obs = np.stack([module.observation_space["obs"].sample() for _ in range(3)])
        h = np.zeros((3, 16), np.float32)
        actions, _ = module.compute_actions(obs, {"h": h}, explore=False)
        logits = module.forward_inference({
            Columns.OBS: {"obs": torch.as_tensor(obs)[:, None]},
            Columns.STATE_IN: {"h": torch.as_tensor(h)}})[Columns.ACTION_DIST_INPUTS][:, 0]
    finally:
        algo.stop()
    assert result["mappg"]["aux_phase_ran"] == 1.0
    assert np.isfinite(result["learners"]["shared_policy"]["aux_kl"])
    assert changed(before, after)
    assert logits.shape == (3, 15)  # 5 move logits, then 10 word logits
    # Greedy: each entry's own argmax, not the argmax over 50 joint actions.
    np.testing.assert_array_equal(
        actions, np.stack([logits[:, :5].argmax(-1).numpy(), logits[:, 5:].argmax(-1).numpy()], -1))


def test_maddpg_refuses_factored_actions_with_what_to_change():
    from rllib_mappg import MADDPGConfig

    config = MADDPGConfig().environment(
        "mpe", env_config={"scenario": "simple_reference_v3", "factored_actions": True})
    with pytest.raises(ValueError, match=r"MADDPG serves Discrete and Box.*factored_actions"):
        config.validate()
