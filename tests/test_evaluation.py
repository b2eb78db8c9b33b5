"""Checkpoint evaluation in one process, `rllib evaluate`, and deploying one actor."""

import argparse
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from rllib_mappg import MAPPGConfig
from rllib_mappg.names import CRITIC_MODULE_ID, TEAM_RETURN_KEY
from rllib_mappg.cli import CLIError
from rllib_mappg.cli.evaluate import add_evaluate_arguments, cmd_evaluate
from rllib_mappg.evaluation import (
    act,
    evaluate_checkpoint,
    load_actor_modules,
    load_checkpoint_config,
)
from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule
from tests.algorithms.mappg.test_mappg import params, tiny

ROOT = Path(__file__).resolve().parents[1]
EVALUATION_DOC = (ROOT / "docs" / "evaluation.md").read_text()
RESULT_KEYS = {"checkpoint", "algorithm", "env", "env_config", "episodes", "explore", "seed",
               "team_return", "episode_length", "returns", "lengths"}
STAT_KEYS = {"mean", "std", "min", "max"}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A MAPPG checkpoint of Spread-3 after one tiny training iteration."""
    path = tmp_path_factory.mktemp("mappg") / "checkpoint_000000"
    algo = tiny().build_algo()
    try:
        algo.train()
        algo.save_to_path(str(path))
    finally:
        algo.stop()
    return path


@pytest.fixture(scope="module")
def ppo_checkpoint(tmp_path_factory):
    from ray.rllib.algorithms.ppo import PPOConfig

    path = tmp_path_factory.mktemp("ppo") / "checkpoint_000000"
    algo = (
        PPOConfig().environment("CartPole-v1").env_runners(num_env_runners=0)
        .training(train_batch_size_per_learner=64, minibatch_size=32, num_epochs=1)
        .build_algo()
    )
    try:
        algo.save_to_path(str(path))
    finally:
        algo.stop()
    return path


def snapshot(root: Path):
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*"))}


def run_subprocess(code: str, cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


# ------------------------------------------------------------------- python API
def test_greedy_evaluation_is_repeatable_and_well_formed(checkpoint):
    first = evaluate_checkpoint(checkpoint, episodes=3, seed=5)
    again = evaluate_checkpoint(str(checkpoint), episodes=3, seed=5)
    assert first["returns"] == again["returns"]
    assert set(first) == RESULT_KEYS
    assert json.loads(json.dumps(first)) == first
    assert first["checkpoint"] == str(checkpoint)
    assert first["algorithm"] == "MAPPG" and first["env"] == "mpe"
    assert first["env_config"] == {"scenario": "simple_spread_v3", "N": 3}
    assert (first["episodes"], first["explore"], first["seed"]) == (3, False, 5)
    assert first["lengths"] == [25, 25, 25]  # Spread's max_cycles
    assert all(isinstance(r, float) for r in first["returns"]) and len(first["returns"]) == 3
    for key in ("team_return", "episode_length"):
        assert set(first[key]) == STAT_KEYS
        assert all(isinstance(v, float) for v in first[key].values())
    returns = np.array(first["returns"])
    assert first["team_return"]["mean"] == pytest.approx(np.mean(returns))
    assert first["team_return"]["std"] == pytest.approx(np.std(returns))
    assert (first["team_return"]["min"], first["team_return"]["max"]) == (returns.min(), returns.max())
    assert first["episode_length"] == {"mean": 25.0, "std": 0.0, "min": 25.0, "max": 25.0}
    # Episode i is seeded with seed + i, so shifted runs share episodes.
    shifted = evaluate_checkpoint(checkpoint, episodes=2, seed=6)
    assert shifted["returns"] == first["returns"][1:]
    assert len(set(first["returns"])) == 3


def test_explore_samples_actions_reproducibly_without_touching_torch_rng(checkpoint):
    greedy = evaluate_checkpoint(checkpoint, episodes=2, seed=0)
    rng = torch.get_rng_state()
    explore = evaluate_checkpoint(checkpoint, episodes=2, seed=0, explore=True)
    assert torch.equal(rng, torch.get_rng_state())
    assert explore["explore"] is True and explore["lengths"] == [25, 25]
    assert explore["returns"] != greedy["returns"]
    assert evaluate_checkpoint(checkpoint, episodes=2, seed=0, explore=True)["returns"] == explore["returns"]


def test_env_config_override_is_merged_over_the_checkpoints(checkpoint):
    result = evaluate_checkpoint(checkpoint, episodes=2, env_config={"max_cycles": 10})
    assert result["lengths"] == [10, 10]
    assert result["env_config"] == {"scenario": "simple_spread_v3", "N": 3, "max_cycles": 10}
    # The checkpoint itself is not changed by the override.
    assert load_checkpoint_config(checkpoint).env_config == {"scenario": "simple_spread_v3", "N": 3}


@pytest.mark.parametrize("override,match", [
    ({"N": 4}, "observes .*trained on"),
    ({"max_cyles": 10}, r"Unknown env_config key.*max_cyles"),
    ({"scenario": "simple_tag_v3"}, "Unknown MPE scenario"),
])
def test_bad_env_config_override_is_rejected(checkpoint, override, match):
    with pytest.raises(ValueError, match=match):
        evaluate_checkpoint(checkpoint, episodes=1, env_config=override)


def test_load_config_and_actor_modules(checkpoint):
    config = load_checkpoint_config(checkpoint)
    assert isinstance(config, MAPPGConfig)
    assert config.env == "mpe" and config.policy_mapping_fn("agent_2", None) == "shared_policy"
    modules = load_actor_modules(checkpoint)
    assert set(modules) == {"shared_policy"}  # the critic is excluded
    assert CRITIC_MODULE_ID not in modules
    assert isinstance(modules["shared_policy"], MAPPGActorTorchRLModule)


def test_bad_paths_say_what_is_wrong(checkpoint, ppo_checkpoint, tmp_path):
    with pytest.raises(FileNotFoundError, match="No such checkpoint"):
        load_checkpoint_config(tmp_path / "missing")
    with pytest.raises(ValueError, match="rllib_checkpoint.json is missing.*checkpoint_000000"):
        load_checkpoint_config(tmp_path)
    with pytest.raises(ValueError, match=f"inside the checkpoint {re.escape(str(checkpoint))}"):
        load_checkpoint_config(checkpoint / "learner_group")
    # RLlib's own checkpoints have no manifest: read only when trusted.
    with pytest.raises(ValueError, match="has no rllib_mappg_manifest.json.*trust_unverified=True"):
        load_checkpoint_config(ppo_checkpoint)
    with pytest.raises(ValueError, match="checkpoint of PPO"):
        load_checkpoint_config(ppo_checkpoint, trust_unverified=True)
    with pytest.raises(ValueError, match="checkpoint of PPO"):
        evaluate_checkpoint(ppo_checkpoint, episodes=1, trust_unverified=True)


def _damaged_copy(checkpoint, tmp_path, damage):
    import shutil

    copy = tmp_path / "checkpoint_000001"
    shutil.copytree(checkpoint, copy)
    weights = sorted(copy.glob("learner_group/learner/rl_module/shared_policy/module_state*"))[0]
    data = bytearray(weights.read_bytes())
    weights.write_bytes(damage(data))
    return copy, weights.relative_to(copy)


@pytest.mark.parametrize("damage,problem", [
    (lambda data: bytes(data[: len(data) // 2]), "has [0-9,]+ bytes, [0-9,]+ were written \\(truncated\\?\\)"),
    (lambda data: bytes(data[:-100]) + bytes(b ^ 0xFF for b in data[-100:]),
     "differs from what was written"),
], ids=["truncated", "flipped_bytes"])
def test_damaged_checkpoint_is_refused_naming_the_file_and_the_fallback(
        checkpoint, tmp_path, capsys, damage, problem):
    import shutil

    from ray.rllib.algorithms.algorithm import Algorithm

    from rllib_mappg.checkpoint_manifest import CheckpointDamagedError

    intact = tmp_path / "checkpoint_000000"
    shutil.copytree(checkpoint, intact)
    damaged, rel = _damaged_copy(checkpoint, tmp_path, damage)
    code, out, err = run_cli(capsys, damaged)
    assert code == 2 and not out
    assert re.search(f"Checkpoint {re.escape(str(damaged))} is damaged: {re.escape(str(rel))} "
                     f"{problem}.*The newest intact checkpoint beside it is "
                     f"{re.escape(str(intact))}", err), err
    for load in (lambda: load_actor_modules(damaged), lambda: Algorithm.from_checkpoint(str(damaged))):
        with pytest.raises(CheckpointDamagedError, match=re.escape(str(rel))):
            load()
    # The intact one beside it evaluates.
    assert run_cli(capsys, intact)[0] == 0


def test_trust_unverified_evaluates_changed_weights(checkpoint, tmp_path, capsys):
    # A user who edited the weights on purpose vouches for them with the flag.
    import pickle

    def edit(data):
        state = pickle.loads(bytes(data))
        first = next(iter(state))
        state[first] = state[first] + 0.01
        return pickle.dumps(state)

    damaged, _ = _damaged_copy(checkpoint, tmp_path, edit)
    assert run_cli(capsys, damaged)[0] == 2
    code, out, err = run_cli(capsys, damaged, "--trust-unverified", "--episodes", "1")
    assert code == 0 and "team return" in out, err


def _box_actor(bias, normalize_actions, clip_actions):
    obs_space = gym.spaces.Dict({"obs": gym.spaces.Box(-1, 1, (3,), np.float32),
                                 "state": gym.spaces.Box(-1, 1, (5,), np.float32)})
    act_space = gym.spaces.Box(0.0, 4.0, (2,), np.float32)
    module = MAPPGActorTorchRLModule(observation_space=obs_space, action_space=act_space,
                                     model_config={"gru_hidden": 8, "hidden": [8], "input_size": 8})
    with torch.no_grad():  # greedy action = the Gaussian mean = the head's bias
        module._pi_head.weight.zero_()
        module._pi_head.bias.copy_(torch.tensor(bias))
    obs = [obs_space.sample() for _ in range(3)]
    actions, states = act(module, obs, [module.get_initial_state() for _ in obs], explore=False,
                          normalize_actions=normalize_actions, clip_actions=clip_actions)
    assert len(states) == 3 and states[0]["h"].shape == (8,)
    return np.stack(actions)


@pytest.mark.parametrize("normalize,clip,expected", [
    (True, False, [3.0, 0.0]),    # low + (a + 1) (high - low) / 2, then clipped
    (True, True, [3.0, 0.0]),     # normalize_actions wins, as in RLlib's connector
    (False, True, [0.5, 0.0]),    # clipped into [0, 4]
    (False, False, [0.5, -3.0]),  # sent as computed
])
def test_box_actions_are_unsquashed_or_clipped_like_rllibs_env_runner(normalize, clip, expected):
    actions = _box_actor([0.5, -3.0], normalize, clip)
    np.testing.assert_allclose(actions, np.tile(expected, (3, 1)), atol=1e-6)


# --------------------------------------------------------------------------- CLI
def run_cli(capsys, *argv):
    parser = argparse.ArgumentParser(prog="rllib evaluate")
    add_evaluate_arguments(parser)
    args = parser.parse_args([str(a) for a in argv])
    try:
        code = cmd_evaluate(args)
    except CLIError as e:  # what rllib_mappg.cli.main does
        print(f"rllib: error: {e}", file=sys.stderr)
        code = 2
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_prints_summary_and_writes_json(checkpoint, tmp_path, capsys):
    before = snapshot(checkpoint)
    out_file = tmp_path / "eval.json"
    code, out, err = run_cli(capsys, checkpoint, "--episodes", 2, "--seed", 3, "--output", out_file)
    assert code == 0, err
    data = json.loads(out_file.read_text())
    assert data == evaluate_checkpoint(checkpoint, episodes=2, seed=3)
    assert "2 episodes, greedy" in out and "team return" in out and "episode length" in out
    for stat in ("mean", "std", "min", "max"):
        assert stat in out
    assert f"{data['team_return']['mean']:.3f}" in out
    assert str(out_file) in out
    code, out, _ = run_cli(capsys, checkpoint, "--episodes", 1, "--explore",
                           "--env-config", '{"max_cycles": 10}')
    assert code == 0 and "explore" in out and "10.0" in out
    assert snapshot(checkpoint) == before  # nothing written into the checkpoint


def test_cli_keeps_an_existing_output_unless_forced(checkpoint, tmp_path, capsys):
    out_file = tmp_path / "eval.json"
    out_file.write_text("precious")
    code, _, err = run_cli(capsys, checkpoint, "--episodes", 1, "--output", out_file)
    assert code == 2 and "already exists" in err and "--force" in err
    assert out_file.read_text() == "precious"
    code, _, err = run_cli(capsys, checkpoint, "--episodes", 1, "--output", out_file, "--force")
    assert code == 0, err
    assert json.loads(out_file.read_text())["episodes"] == 1


def test_cli_refuses_to_write_into_the_checkpoint(checkpoint, capsys):
    before = snapshot(checkpoint)
    code, _, err = run_cli(capsys, checkpoint, "--output", checkpoint / "eval.json")
    assert code == 2 and "inside the checkpoint directory" in err
    assert snapshot(checkpoint) == before


@pytest.mark.parametrize("argv,match", [
    (["MISSING"], "No such checkpoint"),
    (["TMP"], "not an RLlib algorithm checkpoint: rllib_checkpoint.json is missing"),
    (["PPO"], "has no rllib_mappg_manifest.json.*pass --trust-unverified"),
    (["PPO", "--trust-unverified"], "checkpoint of PPO"),
    (["CKPT", "--env-config", "{max_cycles: 10}"], "--env-config is not valid JSON"),
    (["CKPT", "--env-config", "[1]"], "must be a JSON object"),
    (["CKPT", "--env-config", '{"max_cyles": 10}'], "Unknown env_config key.*max_cyles.*--env-config"),
    (["CKPT", "--env-config", '{"scenario": "nope"}'], "Unknown MPE scenario 'nope'"),
    (["CKPT", "--env-config", '{"N": 5}'], "changes what the agents observe"),
    (["CKPT", "--episodes", "0"], "--episodes must be >= 1"),
])
def test_cli_errors_exit_2_with_a_message(checkpoint, ppo_checkpoint, tmp_path, capsys, argv, match):
    paths = {"MISSING": tmp_path / "missing", "TMP": tmp_path, "PPO": ppo_checkpoint,
             "CKPT": checkpoint}
    code, out, err = run_cli(capsys, *[paths.get(a, a) for a in argv])
    assert code == 2
    assert re.search(match, err), err
    assert not out


@pytest.mark.parametrize("argv,message", [
    (["--seed", "99999999999999999999"],
     "--seed must be < 2**32 = 4294967296 (numpy's seed limit), got 99999999999999999999."),
    (["--seed", "4294967296"], "--seed must be < 2**32 = 4294967296 (numpy's seed limit), got 4294967296."),
    (["--episodes", "1000000000"],
     "--episodes must be <= 100000, got 1000000000; for more, run it again with --seed raised "
     "by 100000 (episode i is seeded with seed + i)."),
    (["--env-config", '{"max_cycles": Infinity}'],
     "--env-config: env_config.max_cycles is inf; every number in a config must be finite."),
])
def test_flag_bounds_exit_2_before_the_checkpoint_is_read(tmp_path, capsys, argv, message):
    out_file = tmp_path / "eval.json"
    # A missing checkpoint: the flag is refused before anything is loaded or written.
    code, out, err = run_cli(capsys, tmp_path / "missing", *argv, "--output", out_file)
    assert (code, out, err) == (2, "", f"rllib: error: {message}\n")
    assert not out_file.exists()


def test_rllib_evaluate_states_its_bounds_and_checks_them_from_main(tmp_path, capsys):
    from rllib_mappg import cli

    parser = argparse.ArgumentParser(prog="rllib evaluate")
    add_evaluate_arguments(parser)
    assert "1 to 100000" in " ".join(parser.format_help().split())
    assert "0 <= seed < 2**32" in " ".join(parser.format_help().split())
    assert cli.main(["evaluate", str(tmp_path / "missing"), "--seed", str(2**70)]) == 2
    assert "--seed must be < 2**32" in capsys.readouterr().err


def test_explore_and_no_explore_are_exclusive(capsys):
    parser = argparse.ArgumentParser()
    add_evaluate_arguments(parser)
    assert parser.parse_args(["ckpt"]).explore is False
    assert parser.parse_args(["ckpt", "--explore"]).explore is True
    assert parser.parse_args(["ckpt", "--no-explore"]).explore is False
    with pytest.raises(SystemExit) as e:
        parser.parse_args(["ckpt", "--explore", "--no-explore"])
    assert e.value.code == 2


def test_rllib_evaluate_via_cli_main(checkpoint, tmp_path, capsys):
    from rllib_mappg import cli

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    if "evaluate" not in sub.choices:
        pytest.skip("`rllib evaluate` is not wired into rllib_mappg.cli yet")
    out_file = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(checkpoint), "--episodes", "2", "--output", str(out_file)]) == 0
    assert json.loads(out_file.read_text())["lengths"] == [25, 25]
    assert cli.main(["evaluate", str(checkpoint), "--output", str(out_file)]) == 2
    assert "already exists" in capsys.readouterr().err


# ----------------------------------------------------- RLlib's own evaluation
def test_algo_evaluate_reports_team_return_with_a_local_greedy_env_runner():
    config = tiny().evaluation(
        evaluation_interval=1, evaluation_duration=2, evaluation_duration_unit="episodes",
        evaluation_num_env_runners=0, evaluation_config={"explore": False},
    )
    algo = config.build_algo()
    try:
        result = algo.train()
        assert algo.eval_env_runner.config.explore is False
        learner = params(algo, "shared_policy")
        runner = algo.eval_env_runner.module["shared_policy"].get_state()
        evaluated = algo.evaluate()
    finally:
        algo.stop()
    for res in (result["evaluation"], evaluated):
        env = res["env_runners"]
        assert np.isfinite(env[TEAM_RETURN_KEY])
        assert env["num_episodes"] >= 2
        assert env["episode_return_mean"] == pytest.approx(3 * env[TEAM_RETURN_KEY], rel=1e-6)
    # The evaluation runner acts with the trained weights (the critic stays behind).
    assert CRITIC_MODULE_ID not in algo.eval_env_runner.module.keys()
    assert set(runner) <= set(learner)
    for key, value in runner.items():
        np.testing.assert_array_equal(np.asarray(value), learner[key])


# -------------------------------------------------------------------- deployment
def test_one_module_acts_on_local_observations_without_ray(checkpoint, tmp_path):
    code = textwrap.dedent(f"""
        import numpy as np, ray, torch
        from ray.rllib.core.columns import Columns
        from ray.rllib.core.rl_module.rl_module import RLModule
        from rllib_mappg.envs import make_env

        module = RLModule.from_checkpoint({str(checkpoint)!r} + "/learner_group/learner/rl_module/shared_policy")
        env = make_env("mpe", {{"scenario": "simple_spread_v3", "N": 3}})
        obs, _ = env.reset(seed=1)
        h = {{a: module.get_initial_state()["h"] for a in obs}}
        dist_cls = module.get_inference_action_dist_cls()
        for step in range(5):
            actions = {{}}
            for agent, o in obs.items():
                batch = {{Columns.OBS: {{"obs": torch.from_numpy(o["obs"])[None, None]}},
                          Columns.STATE_IN: {{"h": torch.from_numpy(h[agent])[None]}}}}
                with torch.no_grad():
                    out = module.forward_inference(batch)
                    full = module.forward_inference({{
                        Columns.OBS: {{k: torch.from_numpy(np.array(v))[None, None] for k, v in o.items()}},
                        Columns.STATE_IN: batch[Columns.STATE_IN]}})
                # The global state changes nothing: acting is decentralised.
                assert torch.equal(out[Columns.ACTION_DIST_INPUTS], full[Columns.ACTION_DIST_INPUTS])
                logits = out[Columns.ACTION_DIST_INPUTS][:, 0]
                action = dist_cls.from_logits(logits).to_deterministic().sample()[0].item()
                assert env.get_action_space(agent).contains(action), action
                assert action == int(torch.argmax(logits[0]))
                h[agent] = out[Columns.STATE_OUT]["h"][0].numpy()
                actions[agent] = action
            assert all(np.abs(v).sum() > 0 for v in h.values())
            obs, rewards, term, trunc, _ = env.step(actions)
            assert not (term["__all__"] or trunc["__all__"])
        assert not ray.is_initialized()
        print("OK")
    """)
    assert run_subprocess(code, tmp_path).stdout.strip().endswith("OK")


def readme_python_block(heading: str, index: int = 0) -> str:
    section = EVALUATION_DOC.split(f"\n{heading}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)[index]


def test_readme_sections_sit_right_before_options():
    evaluation = EVALUATION_DOC.index("\n## Evaluation\n")
    deploy = EVALUATION_DOC.index("\n## Deploying one agent's policy\n")
    options = EVALUATION_DOC.index("\n## Options\n")
    assert evaluation < deploy < options
    assert "\n## " not in EVALUATION_DOC[deploy + 1:options]


def test_readme_deployment_snippet_runs_and_matches_the_evaluator(checkpoint, tmp_path):
    code = readme_python_block("## Deploying one agent's policy")
    assert code.count('"/path/to/checkpoint"') == 1
    code = code.replace('"/path/to/checkpoint"', repr(str(checkpoint)))
    code += "\nimport ray\nassert not ray.is_initialized()\n"
    out = run_subprocess(code, tmp_path).stdout
    printed = float(re.search(r"team return (-?[\d.]+)", out).group(1))
    # The snippet's greedy seed-0 episode is the evaluator's first episode.
    expected = evaluate_checkpoint(checkpoint, episodes=1, seed=0)["returns"][0]
    assert printed == pytest.approx(expected, abs=0.051)


def test_readme_evaluation_snippet_runs(checkpoint, tmp_path):
    code = readme_python_block("## Evaluation")
    assert code.count('"/path/to/checkpoint"') == 1
    code = code.replace('"/path/to/checkpoint"', repr(str(checkpoint)))
    code = code.replace("episodes=100", "episodes=2")
    code += "\nimport ray\nassert not ray.is_initialized() and result['episodes'] == 2\n"
    assert "'mean'" in run_subprocess(code, tmp_path).stdout


def test_readme_rllib_evaluate_snippet_runs(tmp_path):
    # A checkpoint as the tuned examples make them: remote env runners, no
    # evaluation runners, so the local env runner has no env.
    ckpt = tmp_path / "ckpt"
    algo = tiny().env_runners(num_env_runners=1, num_envs_per_env_runner=1).build_algo()
    try:
        algo.save_to_path(str(ckpt))
    finally:
        algo.stop()
    code = readme_python_block("## Evaluation", index=1)
    assert code.count('"/path/to/checkpoint"') == 1
    code = code.replace('"/path/to/checkpoint"', repr(str(ckpt)))
    out = run_subprocess(code, tmp_path).stdout.split()
    assert np.isfinite(float(out[-2])) and int(out[-1]) >= 10


@pytest.mark.parametrize("env, env_config", [
    ("mpe", {"scenario": "simple_spread_v3", "N": 3}),
    ("mamujoco", {"scenario": "Walker2d", "agent_conf": "2x3", "max_episode_steps": 40}),
], ids=["mpe", "mamujoco"])
def test_evaluate_a_checkpoint_trained_with_remote_env_runners(env, env_config, tmp_path):
    """As the tuned examples train (remote runners, no evaluation runners): the
    restored algorithm evaluates with RLlib's own evaluate(), and a user's
    evaluation settings apply."""
    from ray.rllib.algorithms.algorithm import Algorithm

    config = tiny(env=env, env_config=env_config, share_policy=env == "mpe").env_runners(
        num_env_runners=1, num_envs_per_env_runner=1)
    algo = config.build_algo()
    try:
        assert getattr(algo.env_runner, "env", None) is None
        algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    user_config = config.copy(copy_frozen=False).evaluation(
        evaluation_duration=3, evaluation_duration_unit="episodes",
        evaluation_config={"explore": False})
    for user_eval in (False, True):
        if user_eval:
            restored = user_config.build_algo()
            restored.restore_from_path(str(tmp_path / "ckpt"))
        else:
            restored = Algorithm.from_checkpoint(str(tmp_path / "ckpt"))
        try:
            result = restored.evaluate()
            runner = restored.eval_env_runner
            assert runner.config.explore is (not user_eval)
            # It acts with the checkpoint's actor weights (the critic stays behind).
            learner_w = restored.learner_group.get_weights()
            assert CRITIC_MODULE_ID not in runner.module.keys()
            for mid in runner.module.keys():
                for k, v in runner.module[mid].get_state().items():
                    np.testing.assert_allclose(np.asarray(v), np.asarray(learner_w[mid][k]))
            # So do the remote training runners, from the restore on (not only after
            # the next training iteration's sync).
            remote = restored.env_runner_group.foreach_env_runner(
                lambda r: {m: r.module[m].get_state() for m in r.module.keys()}, local_env_runner=False)
            assert len(remote) == 1 and set(remote[0]) == set(runner.module.keys())
            for mid, weights in remote[0].items():
                for k, v in weights.items():
                    np.testing.assert_allclose(np.asarray(v), np.asarray(learner_w[mid][k]), err_msg=f"{mid}/{k}")
        finally:
            restored.stop()
        env_results = result["env_runners"]
        assert np.isfinite(env_results[TEAM_RETURN_KEY])
        assert env_results["num_episodes"] >= (3 if user_eval else 1)


def test_relative_checkpoint_paths_work(checkpoint, monkeypatch, capsys):
    monkeypatch.chdir(checkpoint.parent)
    code, out, err = run_cli(capsys, f"./{checkpoint.name}", "--episodes", "1")
    assert code == 0 and str(checkpoint) in out, err


def test_relative_paths_in_from_checkpoint_restore_and_save(checkpoint, tmp_path, monkeypatch):
    import shutil

    import pyarrow
    from ray.rllib.algorithms.algorithm import Algorithm

    from rllib_mappg.algorithms.mappg.mappg import MAPPG
    from rllib_mappg.checkpoint_manifest import is_intact

    shutil.copytree(checkpoint, tmp_path / "ck")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    algo = MAPPG.from_checkpoint("ck")
    try:
        assert algo.training_iteration == 1
        algo.restore_from_path("./ck")
        algo.restore_from_path("~/ck")
        assert algo.save_to_path("copy") == str(tmp_path / "copy")
        assert is_intact(tmp_path / "copy")
    finally:
        algo.stop()
    # RLlib's base class reads the path before it dispatches to the checkpoint's
    # class; docs/evaluation.md says so (this fails once RLlib takes relative paths).
    with pytest.raises(pyarrow.lib.ArrowInvalid, match="URI has empty scheme"):
        Algorithm.from_checkpoint("ck")
    assert ("`Algorithm.from_checkpoint` on RLlib's base class needs an absolute path"
            in " ".join(EVALUATION_DOC.split()))


# ------------------------------------------------------------------- videos
def read_gif(path: Path) -> np.ndarray:
    import imageio.v3 as iio

    return np.asarray(iio.imread(path, index=None))


def test_video_of_a_trained_mpe_checkpoint_shows_the_episode(checkpoint, tmp_path, capsys):
    video = tmp_path / "spread.gif"
    args = ["rllib", "evaluate", str(checkpoint), "--episodes", "2", "--video", str(video)]
    from rllib_mappg.cli import main

    assert main(args[1:]) == 0
    out = capsys.readouterr().out
    frames = read_gif(video)
    # The reset and each of the 25 steps of the first episode, 700 x 700 RGB (the GIF
    # writer merges a frame identical to the one before into it: an agent at rest).
    assert f"Wrote {video} (26 frames)" in out
    assert 5 <= len(frames) <= 26 and frames.shape[1:] == (700, 700, 3)
    for frame in frames:
        assert (frame < 250).any(axis=-1).mean() > 0.005  # not blank: entities drawn
    assert all(np.any(a != b) for a, b in zip(frames[:-1], frames[1:]))
    # The episode itself is the one evaluated without a video (same seed, greedy).
    plain = evaluate_checkpoint(checkpoint, episodes=2)
    recorded = evaluate_checkpoint(checkpoint, episodes=2, video=tmp_path / "again.gif")
    assert recorded["returns"] == plain["returns"] and recorded["video_frames"] == 26
    # An existing video is kept unless --force.
    assert main(args[1:]) == 2
    assert "already exists and was left unchanged" in capsys.readouterr().err


def test_video_max_frames_reaches_the_evaluator_and_says_where_the_video_stops(
        tmp_path, capsys, monkeypatch):
    """No checkpoint and no rendering: the flag's value is what evaluate_checkpoint gets,
    and a video cut short of its episode says so."""
    import inspect

    import rllib_mappg.checkpoints
    import rllib_mappg.evaluation
    from rllib_mappg.cli import main
    from rllib_mappg.cli.evaluate import DEFAULT_VIDEO_MAX_FRAMES

    assert (inspect.signature(evaluate_checkpoint).parameters["video_max_frames"].default
            == DEFAULT_VIDEO_MAX_FRAMES == 500)
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    monkeypatch.setattr(rllib_mappg.checkpoints, "read_checkpoint",
                        lambda path, trust: (ckpt, None, None))
    calls = []

    def fake_evaluate(path, *, video, video_max_frames, **kwargs):
        calls.append(video_max_frames)
        stats = {"mean": 1.0, "std": 0.0, "min": 1.0, "max": 1.0}
        return {"checkpoint": str(path), "algorithm": "MAPPG", "env": "mamujoco",
                "env_config": {}, "episodes": 1, "explore": False, "seed": 0,
                "team_return": stats, "episode_length": {**stats, "mean": 1000.0},
                "returns": [1.0], "lengths": [1000], "video": str(video),
                "video_frames": min(1001, video_max_frames)}

    monkeypatch.setattr(rllib_mappg.evaluation, "evaluate_checkpoint", fake_evaluate)
    video = tmp_path / "walker.gif"
    assert main(["evaluate", str(ckpt), "--video", str(video)]) == 0
    assert calls == [500]
    assert (f"Wrote {video} (500 frames; the episode ran 1000 steps, the video stops at "
            "--video-max-frames 500)") in capsys.readouterr().out
    assert main(["evaluate", str(ckpt), "--video", str(video), "--video-max-frames", "1001"]) == 0
    assert calls == [500, 1001]
    assert f"Wrote {video} (1001 frames)\n" in capsys.readouterr().out
    assert main(["evaluate", str(ckpt), "--video", str(video), "--video-max-frames", "0"]) == 2
    assert "--video-max-frames must be >= 1, got 0." in capsys.readouterr().err
    assert calls == [500, 1001]
    parser = argparse.ArgumentParser(prog="rllib evaluate")
    add_evaluate_arguments(parser)
    text = " ".join(parser.format_help().split())
    assert "--video-max-frames N" in text and "the episode runs on to its end" in text


@pytest.mark.parametrize("name, match", [
    ("out.avi", "give a .gif or .mp4 file name"),
    ("missing/out.gif", "does not exist"),
])
def test_bad_video_paths_are_refused_before_any_episode(checkpoint, tmp_path, name, match):
    with pytest.raises(ValueError, match=match):
        evaluate_checkpoint(checkpoint, video=tmp_path / name)


def test_video_refuses_the_checkpoint_directory_and_names_the_mp4_extra(checkpoint, tmp_path,
                                                                          capsys, monkeypatch):
    from rllib_mappg.cli import main

    assert main(["evaluate", str(checkpoint), "--video", str(checkpoint / "v.gif")]) == 2
    assert "inside the checkpoint directory" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    assert main(["evaluate", str(checkpoint), "--video", str(tmp_path / "v.mp4")]) == 2
    assert "rllib-mappg[video]" in capsys.readouterr().err


def test_video_of_a_walker_checkpoint_renders_offscreen(tmp_path, monkeypatch):
    """MaMuJoCo through MuJoCo's offscreen renderer (EGL without a display)."""
    config = tiny(env="mamujoco", share_policy=False,
                  env_config={"scenario": "Walker2d", "agent_conf": "2x3", "max_episode_steps": 12})
    algo = config.build_algo()
    try:
        algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    probe = subprocess.run(
        [sys.executable, "-c", "import os; os.environ.setdefault('MUJOCO_GL', 'egl'); "
         "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); mujoco.Renderer(m, 8, 8)"],
        capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        pytest.skip(f"no offscreen OpenGL here (MUJOCO_GL=egl): {probe.stderr.strip().splitlines()[-1]}")
    monkeypatch.delenv("DISPLAY", raising=False)
    code = (f"from rllib_mappg.evaluation import evaluate_checkpoint\n"
            f"r = evaluate_checkpoint({str(tmp_path / 'ckpt')!r}, episodes=1, "
            f"video={str(tmp_path / 'walker.gif')!r})\n"
            f"print(r['video_frames'], r['lengths'][0])\n")
    proc = run_subprocess(code, tmp_path)
    n_frames, length = map(int, proc.stdout.split()[-2:])
    frames = read_gif(tmp_path / "walker.gif")
    assert n_frames == length + 1 and 2 <= len(frames) <= n_frames
    assert frames.shape[1:] == (480, 480, 3)
    assert all(frame.std() > 5 for frame in frames)  # a scene, not a blank image
    assert np.any(frames[0] != frames[-1])
