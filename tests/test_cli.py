"""`rllib train file`: exit codes and messages for bad input, and one real tiny run."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rllib_mappg.cli import iteration_line, main, progress_text, trial_label

TINY = textwrap.dedent("""\
    tiny-spread:
      run: MAPPG
      env: mpe
      stop:
        training_iteration: 2
      config:
        env_config: {scenario: simple_spread_v3, N: 3}
        train_batch_size_per_learner: 100
        num_epochs: 1
        aux_interval: 2
        aux_epochs: 1
        aux_critic_epochs: 1
        num_env_runners: 0
        num_envs_per_env_runner: 2
        model_config: {hidden: [16, 16], gru_hidden: 16, input_size: 16}
    """)


def write(tmp_path, text, name="exp.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def run_main(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr().err


def test_missing_file(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", str(tmp_path / "nope.yaml"))
    assert code == 2 and "No such file" in err


def test_a_trial_larger_than_the_ray_instance_fails_before_tune_waits_forever(tmp_path, capsys):
    # The suite's Ray instance has 2 CPUs; 1 (trial driver) + 2 learners x 1 CPU = 3.
    path = write(tmp_path, TINY.replace("num_env_runners: 0", "num_env_runners: 0\n    num_learners: 2\n    num_cpus_per_learner: 1"))
    code, err = run_main(capsys, "train", "file", path, "--storage-path", str(tmp_path / "runs"))
    assert code == 2
    assert "3 CPUs wanted, 2 available" in err and "num_cpus_per_learner" in err
    assert not (tmp_path / "runs" / "tiny-spread").exists()


def test_bad_yaml(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", write(tmp_path, "a: [1, 2\nb: :"))
    assert code == 2 and "not valid YAML" in err


def test_unknown_run_names_the_valid_ones(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY.replace("run: MAPPG", "run: PPOO")))
    assert code == 2 and "'PPOO'" in err and "MAPPG, MAPPO" in err


def test_unknown_config_key_suggests_the_closest(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file",
                         write(tmp_path, TINY.replace("aux_epochs: 1", "aux_epoch: 1")))
    assert code == 2 and "'aux_epoch'" in err and "did you mean 'aux_epochs'" in err


def test_bad_option_value_is_named(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--config",
                         '{"aux_interval": 0}')
    assert code == 2 and "aux_interval" in err


def test_unknown_scenario_is_named(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--config",
                         '{"env_config": {"scenario": "simple_spred"}}')
    assert code == 2 and "simple_spred" in err and "simple_spread_v3" in err


def test_stop_must_be_json(tmp_path, capsys):
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--stop", "{iters: 3}")
    assert code == 2 and "--stop is not valid JSON" in err


def test_existing_experiment_is_not_overwritten(tmp_path, capsys):
    old = tmp_path / "results" / "tiny-spread"
    old.mkdir(parents=True)
    (old / "keep.txt").write_text("saved")
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY),
                         "--storage-path", str(tmp_path / "results"))
    assert code == 2 and "--resume" in err
    assert (old / "keep.txt").read_text() == "saved"


def test_iteration_line_shows_aux_metrics():
    line = iteration_line({
        "training_iteration": 4, "num_env_steps_sampled_lifetime": 400,
        "env_runners": {"team_episode_return_mean": -200.0, "episode_return_mean": -600.0,
                        "episode_len_mean": 25},
        "mappg": {"aux_phase_ran": 1.0, "md_beta": 1.5, "env_steps_per_s": 100.0,
                  "sample_time_s": 1.0, "policy_phase_time_s": 0.5, "aux_phase_time_s": 0.2},
        "learners": {"shared_policy": {"aux_value_loss": 0.25, "aux_kl": 0.001},
                     "shared_critic": {"aux_critic_loss": 0.5}},
    })
    assert "team return   -200.0" in line and "md_beta 1.500" in line
    assert "aux_value_loss 0.2500" in line and "aux_critic_loss 0.5000" in line



def test_maddpg_line_comes_from_its_own_class_by_name_or_result_key():
    result = {
        "training_iteration": 2, "num_env_steps_sampled_lifetime": 3200,
        "env_runners": {"team_episode_return_mean": -150.0},
        "maddpg": {"env_steps_per_s": 800.0, "sample_time_s": 1.5, "updates": 64,
                   "update_time_s": 2.25, "buffer_size": 3200},
        "learners": {"shared_critic": {"critic_loss": 0.125, "actor_loss": -1.5}},
    }
    line = iteration_line(result)
    assert line == iteration_line(result, algorithm="MADDPG")
    # A trainable name outside the package's registry: told by the result, no error.
    assert line == iteration_line(result, algorithm="MyMADDPG")
    assert line.endswith("| 800 steps/s | sample 1.50s | updates 64 in 2.25s | buffer 3200 | "
                         "critic_loss 0.1250 actor_loss -1.5000")
    # MAPPO's line: MAPPG's fields, no aux part in a result without an aux phase.
    mappo = iteration_line({"mappg": {"env_steps_per_s": 10.0}}, algorithm="MAPPO")
    assert mappo.endswith("| 10 steps/s | sample -s | policy -s")

def test_progress_text_gives_share_elapsed_and_eta():
    result = {"num_env_steps_sampled_lifetime": 500, "training_iteration": 1, "time_total_s": 100.0}
    assert progress_text(result, {"num_env_steps_sampled_lifetime": 2000}) == (
        "25.0% of 2k env steps | elapsed 0:01:40, ETA 0:05:00")
    # Tune stops at the first criterion reached: the one nearest its limit speaks.
    assert progress_text(result, {"num_env_steps_sampled_lifetime": 2_000_000,
                                  "training_iteration": 4}) == (
        "25.0% of 4 iterations | elapsed 0:01:40, ETA 0:05:00")
    assert progress_text({**result, "training_iteration": 3}, {"training_iteration": 4,
                                                                "time_total_s": 7200}) == (
        "75.0% of 4 iterations | elapsed 0:01:40, ETA 0:00:33")
    # A threshold on the return has no share; no ETA before the first step.
    assert progress_text(result, {"env_runners/team_episode_return_mean": -130}) == "elapsed 0:01:40"
    assert progress_text({"time_total_s": 5.0}, {"training_iteration": 10}) == (
        "0.0% of 10 iterations | elapsed 0:00:05")
    line = iteration_line(result, {"num_env_steps_sampled_lifetime": 2000})
    assert line.startswith("iter    1 | env steps       500 | 25.0% of 2k env steps | elapsed")


def test_sweep_lines_are_labelled_with_the_searched_values():
    class Trial:
        trial_id = "5ad86_00001"
        evaluated_params = {"aux_interval": 2, "md_t_end": 0.05, "env_config/N": 6}

    assert trial_label(Trial()) == "aux_interval=2 md_t_end=0.05 env_config.N=6"
    Trial.evaluated_params = {}
    assert trial_label(Trial()) == "5ad86_00001"


def test_name_and_stop_timesteps_override_the_file(tmp_path, capsys):
    from rllib_mappg.cli import build_parser, train_file_experiments

    path = write(tmp_path, TINY)
    args = build_parser().parse_args(["train", "file", path, "--name", "again",
                                      "--stop-timesteps", "300"])
    (name, exp), = train_file_experiments(args).items()
    assert name == "again" and exp["stop"] == {"num_env_steps_sampled_lifetime": 300}
    args = build_parser().parse_args(["train", "file", path, "--stop-timesteps", "300",
                                      "--stop", '{"training_iteration": 9}'])
    (exp,) = train_file_experiments(args).values()
    assert exp["stop"] == {"training_iteration": 9, "num_env_steps_sampled_lifetime": 300}
    code, err = run_main(capsys, "train", "file", path, "--stop-timesteps", "0")
    assert code == 2 and "--stop-timesteps must be a positive number" in err
    code, err = run_main(capsys, "train", "file", path, "--name", "a/b")
    assert code == 2 and "not a usable folder name" in err
    two = write(tmp_path, TINY + TINY.replace("tiny-spread:", "tiny-two:"), "two.yaml")
    code, err = run_main(capsys, "train", "file", two, "--name", "x")
    assert code == 2 and "holds 2 (tiny-spread, tiny-two)" in err


def test_another_agent_count_for_an_mpe_file_warns_once_and_keeps_the_run(capsys):
    """Spread-6's 20M budget and settings stay when --config sets N: 4; one warning line
    says so, and the run is still the one asked for."""
    from rllib_mappg.cli import build_parser, train_file_experiments

    spread6 = str(Path(__file__).resolve().parents[1] / "tuned_examples" / "mappg_spread6.yaml")

    def warnings(*flags):
        args = build_parser().parse_args(["train", "file", spread6, *flags])
        experiments = train_file_experiments(args)
        return experiments, [line for line in capsys.readouterr().err.splitlines()
                             if line.startswith("warning:")]

    experiments, lines = warnings("--config", '{"env_config": {"N": 4}}')
    (exp,) = experiments.values()
    assert exp["config"]["env_config"]["N"] == 4
    assert exp["stop"] == {"num_env_steps_sampled_lifetime": 20_000_000}
    assert lines == [f"warning: the budget (20,000,000 env steps) and settings of {spread6} were "
                     "tuned for N=6 and stay as they are for --config's N=4 (--stop-timesteps "
                     "sets another budget)."]
    # With a budget of the user's own, only the settings are left to mention.
    _, lines = warnings("--config", '{"env_config": {"N": 4}}', "--stop-timesteps", "1000")
    assert lines == [f"warning: the settings of {spread6} were tuned for N=6 and stay as they "
                     "are for --config's N=4."]
    for flags in (["--config", '{"env_config": {"N": 6}}'], ["--config", '{"seed": 3}'], []):
        assert warnings(*flags)[1] == [], flags


def test_agent_count_warning_only_for_mpe_files_that_set_n():
    from rllib_mappg.cli import agent_count_warning

    def exp(env="mpe", n=3):
        return {"env": env, "stop": {"training_iteration": 5},
                "config": {"env_config": {"scenario": "simple_spread_v3", "N": n}}}

    override = {"env_config": {"N": 5}}
    assert agent_count_warning("f.yaml", exp(), override, False) == (
        'warning: the budget ({"training_iteration": 5}) and settings of f.yaml were tuned for '
        "N=3 and stay as they are for --config's N=5 (--stop-timesteps sets another budget).")
    assert agent_count_warning("f.yaml", exp(env="mamujoco"), override, False) is None
    # Speaker-Listener's N is null: there is no agent count of the file's to keep.
    assert agent_count_warning("f.yaml", exp(n=None), override, False) is None
    assert agent_count_warning("f.yaml", exp(n={"grid_search": [3, 6]}), override, False) is None
    assert agent_count_warning("f.yaml", exp(), {"env_config": {"max_cycles": 50}}, False) is None


def test_a_missing_logger_package_names_its_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)
    monkeypatch.setitem(sys.modules, "mlflow", None)
    path = write(tmp_path, TINY)
    code, err = run_main(capsys, "train", "file", path, "--wandb-project", "p",
                         "--storage-path", str(tmp_path / "out"))
    assert code == 2 and "rllib-mappg[wandb]" in err
    code, err = run_main(capsys, "train", "file", path, "--mlflow-uri", str(tmp_path / "mlruns"),
                         "--storage-path", str(tmp_path / "out"))
    assert code == 2 and "rllib-mappg[mlflow]" in err
    assert not (tmp_path / "out" / "tiny-spread").exists()


def test_version_and_help_load_neither_torch_nor_rllib():
    from importlib import metadata

    import rllib_mappg

    probe = ("import sys, contextlib, io\n"
             "from rllib_mappg.cli import build_parser\n"
             "out = io.StringIO()\n"
             "with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):\n"
             "    build_parser().parse_args(['--version'])\n"
             "print(out.getvalue().strip())\n"
             "print('torch' in sys.modules, 'ray.rllib' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    version, loaded = proc.stdout.strip().splitlines()
    assert version.startswith(f"rllib-mappg {rllib_mappg.__version__} (ray ")
    assert metadata.version("rllib-mappg") == rllib_mappg.__version__
    assert loaded == "False False"


def test_train_file_end_to_end_writes_a_checkpoint(tmp_path):
    exe = Path(sys.executable).with_name("rllib")
    cmd = [str(exe) if exe.exists() else sys.executable, *([] if exe.exists() else ["-m", "rllib_mappg.cli"]),
           "train", "file", write(tmp_path, TINY), "--storage-path", str(tmp_path / "out"),
           "--stop", json.dumps({"training_iteration": 2}), "--name", "renamed"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = [l for l in proc.stdout.splitlines() if l.startswith("iter ")]
    assert len(lines) == 2
    assert "md_beta" in lines[1] and "aux_value_loss" in lines[1]
    assert "100.0% of 2 iterations | elapsed" in lines[1] and "50.0% of 2 iterations" in lines[0]
    assert (tmp_path / "out" / "renamed").is_dir() and not (tmp_path / "out" / "tiny-spread").exists()
    ckpt = [l.split(": ", 1)[1] for l in proc.stdout.splitlines() if l.startswith("Final checkpoint: ")]
    assert len(ckpt) == 1 and Path(ckpt[0]).is_dir()
    trial_dir = Path(ckpt[0]).parent
    for name in ("progress.csv", "result.json", "params.json"):
        assert (trial_dir / name).is_file()


def test_grid_sweep_runs_two_trials_with_tune_outputs(tmp_path):
    sweep = TINY.replace("aux_interval: 2", "aux_interval: {grid_search: [1, 2]}").replace(
        "training_iteration: 2", "training_iteration: 1")
    exe = Path(sys.executable).with_name("rllib")
    proc = subprocess.run(
        [str(exe), "train", "file", write(tmp_path, sweep), "--storage-path", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    trials = sorted(p for p in (tmp_path / "out" / "tiny-spread").iterdir() if p.is_dir())
    assert len(trials) == 2
    intervals = set()
    for trial in trials:
        for name in ("progress.csv", "result.json", "params.json"):
            assert (trial / name).is_file(), name
        assert list(trial.glob("events.out.tfevents*")), "no TensorBoard events"
        assert list(trial.glob("checkpoint_*")), "no checkpoint"
        intervals.add(json.loads((trial / "params.json").read_text())["aux_interval"])
    assert intervals == {1, 2}
    # One line per trial iteration, labelled with the trial's searched value.
    labelled = [l for l in proc.stdout.splitlines() if "] iter " in l]
    assert sorted(l.split("]")[0] for l in labelled) == ["[aux_interval=1", "[aux_interval=2"]
    # rllib report reads the sweep's folder: one column per searched value.
    assert main(["report", str(tmp_path / "out"), "--metric", "train"]) == 0
    table = (tmp_path / "out" / "tiny-spread_table.md").read_text()
    assert "| task | MAPPG aux_interval=1 | MAPPG aux_interval=2 |" in table
    assert (tmp_path / "out" / "tiny-spread_curves.png").stat().st_size > 0


def test_samplers_in_yaml_become_tune_domains():
    from ray.tune.search.sample import Domain

    from rllib_mappg.cli import resolve_search_spaces

    out = resolve_search_spaces({"lr": {"loguniform": [1e-4, 1e-3]}, "a": {"choice": [1, 2]},
                                 "env_config": {"N": {"grid_search": [3, 6]}}, "b": 3})
    assert isinstance(out["lr"], Domain) and isinstance(out["a"], Domain)
    assert out["env_config"] == {"N": {"grid_search": [3, 6]}} and out["b"] == 3


def test_interrupted_run_exits_130_and_resumes_from_its_checkpoint(tmp_path):
    import signal

    exp = write(tmp_path, TINY.replace("training_iteration: 2", "training_iteration: 4"))
    cmd = [str(Path(sys.executable).with_name("rllib")), "train", "file", exp,
           "--storage-path", str(tmp_path / "out"), "--checkpoint-freq", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stdout:
        if line.startswith("iter    2"):
            proc.send_signal(signal.SIGINT)
            break
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err
    resumed = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600, env=env)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    iters = [int(l.split()[1]) for l in resumed.stdout.splitlines() if l.startswith("iter ")]
    # Continued after its last checkpoint (iteration 1 or 2) instead of starting over.
    assert iters and iters[0] >= 2 and iters[-1] == 4


@pytest.mark.parametrize("override,match", [
    ('{"lr": -1}', "lr must be a finite number >= 0.*got -1"),
    ('{"gamma": 1.5}', r"gamma must be a finite number in \(0, 1\], got 1.5"),
    ('{"num_epochs": 0}', "num_epochs must be an int >= 1, got 0"),
    ('{"minibatch_size": 0}', "minibatch_size must be an int >= 1 \\(or None\\), got 0"),
    ('{"minibatch_size": -1}', "minibatch_size must be an int >= 1"),
    ('{"train_batch_size_per_learner": 0}', "train_batch_size_per_learner must be an int >= 1"),
    ('{"train_batch_size_per_learner": -5}', "train_batch_size_per_learner must be an int >= 1"),
    ('{"entropy_coeff": "high"}', "entropy_coeff must be a finite number >= 0, got 'high'"),
    ('{"aux_interval": "four"}', "aux_interval must be an int >= 1, got 'four'"),
    ('{"lr": {"grid_search": [0.001, -0.5]}}', r"search space lr = -0.5.*lr must be"),
    ('{"env_config": {"N": 100}, "train_batch_size_per_learner": 3200}', "needs at least [0-9.]+ GiB .*100 agents.*Lower the number of agents"),
    ('{"num_envs_per_env_runner": 100000}', "100000 sub-envs .* samples 100 env steps"),
    # numpy's np.random.seed takes seeds < 2**32; RLlib adds the env runner's index.
    ('{"seed": 4294967296}', r"seed must be an int in \[0, 4294967296\) \(or None\), got 4294967296\."),
    ('{"seed": 4294967295, "num_env_runners": 2}',
     r"seed must be <= 4294967293 with this config, got 4294967295: RLlib seeds numpy with seed \+ 2"),
    ('{"seed": 4294000000, "evaluation_interval": 1}',
     r"seed must be <= 4293967295 .* seed \+ 1000000 in its last evaluation env runner"),
    ('{"model_config": {"hidden": [Infinity, 16]}}',
     r"config\.model_config\.hidden\[0\] is inf; every number in a config must be finite"),
    ('{"env_config": {"max_cycles": NaN}}', r"config\.env_config\.max_cycles is nan;"),
    ('{"lr": -Infinity}', r"config\.lr is -inf;"),
    ('{"aux_interval": {"grid_search": [2, 1e999]}}', r"config\.aux_interval\.grid_search\[1\] is inf;"),
])
def test_bad_values_exit_2_naming_the_key_before_anything_is_written(tmp_path, capsys, override, match):
    import re

    storage = tmp_path / "runs"
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--storage-path",
                         str(storage), "--config", override)
    assert code == 2
    lines = [line for line in err.splitlines() if line.startswith("rllib: error:")]
    assert len(lines) == 1 and re.search(match, lines[0]), err
    assert "Traceback" not in err
    assert not storage.exists()


@pytest.mark.parametrize("stop,match", [
    ('{"foo_bar": 1}', "no result holds the key 'foo_bar'"),
    ('{"training_iteration": -1}', "training_iteration must be > 0"),
    ('{"training_iteration": 0}', "training_iteration must be > 0"),
    ('{"env_runners/episode_reward_mean": -50}', "Did you mean 'env_runners/episode_return_mean'"),
    ('{"training_iteration": "ten"}', "training_iteration must be a finite number"),
])
def test_bad_stop_criteria_exit_2(tmp_path, capsys, stop, match):
    storage = tmp_path / "runs"
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--storage-path",
                         str(storage), "--stop", stop)
    assert code == 2 and match in err, err
    assert not storage.exists()


def test_nested_stop_criteria_are_flattened_for_tune():
    from rllib_mappg.stop_criteria import check_stop

    assert check_stop({"env_runners": {"team_episode_return_mean": -120}, "training_iteration": 5}) \
        == {"env_runners/team_episode_return_mean": -120, "training_iteration": 5}
    assert check_stop({"learners/shared_policy/entropy": 0.1}) == {"learners/shared_policy/entropy": 0.1}


def test_storage_path_below_a_file_fails_before_ray_starts(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for storage in (blocker / "runs", blocker):
        code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--storage-path",
                             str(storage))
        assert code == 2 and f"{blocker} is a file, not a directory" in err, err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("old,new,match", [
    ("num_epochs: 1", "num_epochs: 1\n    seed: 4294967296", r"seed must be an int in \[0, 4294967296\)"),
    ("hidden: [16, 16]", "hidden: [16, .inf]", r"config\.model_config\.hidden\[1\] is inf;"),
    ("N: 3}", "N: 3, max_cycles: .nan}", r"config\.env_config\.max_cycles is nan;"),
    ("num_epochs: 1", "num_epochs: 1\n    lr: 0.001\n    num_epochs: 2",
     r"key 'num_epochs' appears twice in one mapping \(lines 9 and 11\); only the last would count"),
    ("N: 3}", "N: 3, N: 6}", r"key 'N' appears twice in one mapping \(line 7, columns 46 and 52\)"),
])
def test_bad_values_in_the_yaml_file_exit_2_before_anything_is_written(tmp_path, capsys, old, new, match):
    import re

    storage = tmp_path / "runs"
    assert old in TINY
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY.replace(old, new, 1)),
                         "--storage-path", str(storage))
    lines = [line for line in err.splitlines() if line.startswith("rllib: error:")]
    assert code == 2 and len(lines) == 1 and re.search(match, lines[0]), err
    assert not storage.exists()


def test_hundred_thousand_wide_hidden_layers_exit_2_before_ray_starts(tmp_path, capsys, monkeypatch):
    import ray

    import rllib_mappg.multi_agent_config as mac

    def no_ray(*args, **kwargs):
        raise AssertionError("ray.init called: the memory check should have refused the trial")

    monkeypatch.setattr(ray, "init", no_ray)
    # Pinned, so that a machine with more than the trial's ~260 GiB still refuses it.
    monkeypatch.setattr(mac, "available_bytes", lambda: 64 * 2**30)
    storage = tmp_path / "runs"
    wide = TINY.replace("hidden: [16, 16]", "hidden: [100000, 100000]")
    code, err = run_main(capsys, "train", "file", write(tmp_path, wide), "--storage-path", str(storage))
    lines = [line for line in err.splitlines() if line.startswith("rllib: error:")]
    assert code == 2 and len(lines) == 1, err
    # 16 x 100000 + 100000 x 100000 weights, 2 x 100000 biases: 37.3 GiB of float32,
    # x6 on the learner (two Adams' moments, gradients) and once on the local env runner.
    assert ("the largest part is the actor's hidden layers [100000, 100000]: about 260.8 GiB "
            "(10,001,800,000 parameters, 37.3 GiB of float32 weights; x6 on the learner") in lines[0]
    assert lines[0].endswith("; x1 on the env runner). Lower model_config hidden.")
    assert "Traceback" not in err and not storage.exists()


def test_a_duplicate_experiment_name_exits_2_naming_both_lines(tmp_path, capsys):
    storage = tmp_path / "runs"
    two = TINY + TINY.replace("training_iteration: 2", "training_iteration: 3")
    code, err = run_main(capsys, "train", "file", write(tmp_path, two), "--storage-path", str(storage))
    assert code == 2, err
    assert "experiment name 'tiny-spread' is used twice (lines 1 and 16); only the last would run" in err
    assert not storage.exists()


def test_a_negative_checkpoint_freq_exits_2_before_anything_is_written(tmp_path, capsys):
    storage = tmp_path / "runs"
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY), "--storage-path",
                         str(storage), "--checkpoint-freq", "-1")
    assert code == 2
    assert err.strip() == ("rllib: error: --checkpoint-freq must be >= 0 (0: checkpoint only at "
                           "the end), got -1.")
    assert not storage.exists()


def test_resume_of_a_run_written_by_a_newer_version_exits_2_saying_to_upgrade(tmp_path, capsys,
                                                                              monkeypatch):
    from pathlib import Path as P

    from ray import tune

    import rllib_mappg.cli as cli
    from rllib_mappg.checkpoint_manifest import CheckpointFormatError

    (tmp_path / "runs" / "tiny-spread").mkdir(parents=True)
    checkpoint = P(tmp_path / "runs" / "tiny-spread" / "trial" / "checkpoint_000000")

    def newer(experiment_dir):
        raise CheckpointFormatError(checkpoint, 2, "9.0.0")

    # What restore_points raises for such a checkpoint (tests/test_checkpoint_manifest.py),
    # without a Tune experiment to read it from.
    monkeypatch.setattr(tune.Tuner, "can_restore", staticmethod(lambda path: True))
    monkeypatch.setattr(cli, "trim_logs_to_restore_points", newer)
    code, err = run_main(capsys, "train", "file", write(tmp_path, TINY),
                         "--storage-path", str(tmp_path / "runs"), "--resume")
    assert code == 2 and "Traceback" not in err
    assert f"Checkpoint {checkpoint} was written by rllib-mappg 9.0.0" in err
    assert "Upgrade rllib-mappg" in err and err.rstrip().endswith("Nothing was changed.")


def test_reproduce_over_cells_written_by_a_newer_version_exits_2_saying_to_upgrade(
        tmp_path, capsys, monkeypatch):
    import rllib_mappg.experiments.runner as runner
    from rllib_mappg.checkpoint_manifest import CheckpointFormatError

    def newer(*args, **kwargs):
        raise CheckpointFormatError(tmp_path / "checkpoint_000000", 2, None)

    monkeypatch.setattr(runner, "run_studies", newer)
    code, err = run_main(capsys, "reproduce", "--tasks", "spread_3", "--algos", "MAPPO",
                         "--storage-path", str(tmp_path))
    assert code == 2 and "Invalid reproduction config" not in err
    assert "written by a newer rllib-mappg" in err and "Upgrade rllib-mappg" in err
