"""Reports from saved histories: synthetic trials with known answers, and a real tiny run."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from rllib_mappg.cli import main
from rllib_mappg.experiments.report import collect, write_report
from rllib_mappg.experiments.spec import select, trial_config


def fake_trial(root, study, task, algo, seed, returns, done=True):
    trial = root / study / task / algo / f"MAPPG_trial_{seed}"
    trial.mkdir(parents=True)
    (trial / "params.json").write_text(json.dumps({"seed": seed}))
    lines = []
    for i, value in enumerate(returns):
        result = {"num_env_steps_sampled_lifetime": (i + 1) * 100, "training_iteration": i + 1,
                  "done": done and i == len(returns) - 1}
        if value is not None:
            result["evaluation"] = {"env_runners": {"team_episode_return_mean": value}}
        lines.append(json.dumps(result))
    (trial / "result.json").write_text("\n".join(lines) + "\n")


def test_report_from_synthetic_histories(tmp_path):
    # 12 evaluations; the first two differ and must be ignored by the last-10 mean.
    for seed, offset in enumerate([0.0, 1.0, 2.0]):
        fake_trial(tmp_path, "mpe", "spread_3", "MAPPG", seed, [-500, -500] + [-100 + offset] * 10)
        fake_trial(tmp_path, "mpe", "spread_3", "MAPPO", seed, [0, 0] + [-200 + 10 * offset] * 10)
    # Iterations without an evaluation are skipped.
    fake_trial(tmp_path, "ablation", "walker2d_2x3", "MAPPG-NV", 0, [None, 5.0, None, 7.0])
    data = collect(tmp_path)
    assert data["ablation"]["walker2d_2x3"]["MAPPG-NV"][0] == ([200.0, 400.0], [5.0, 7.0])
    report = write_report(tmp_path, tmp_path / "out")
    table = (tmp_path / "out" / "mpe_table.md").read_text()
    assert "**-99.0 ± 1.0** (n=3)" in table         # MAPPG: mean of -100, -99, -98
    assert "-190.0 ± 10.0 (n=3)" in table           # MAPPO, clearly worse: no asterisk
    assert "-190.0 ± 10.0* " not in table
    csv_text = (tmp_path / "out" / "mpe_table.csv").read_text()
    assert "spread_3,MAPPG,-99.0,1.0,3,True,False" in csv_text
    for name in ("mpe_curves.png", "ablation_curves.png", "report.md"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    assert "mpe_curves.png" in report.read_text()


def test_an_evaluation_repeated_in_the_next_iterations_result_counts_once(tmp_path):
    # As RLlib logs it: an evaluation after every 3rd iteration (with that iteration's
    # weights), repeated by the next iteration's result, NaN in the one after.
    trial = tmp_path / "mpe" / "spread_3" / "MAPPO" / "MAPPO_trial_0"
    trial.mkdir(parents=True)
    (trial / "params.json").write_text(json.dumps({"seed": 0}))
    lines, last = [], (float("nan"), float("nan"))
    for it in range(1, 34):
        if it % 3 == 0:
            last = (float(-it), float(it))
        value, weights = last if it % 3 != 2 else (float("nan"), float("nan"))
        lines.append(json.dumps({
            "num_env_steps_sampled_lifetime": it * 100, "training_iteration": it,
            "evaluation": {"env_runners": {"team_episode_return_mean": value,
                                           "weights_seq_no": weights}}}))
    (trial / "result.json").write_text("\n".join(lines) + "\n")
    steps, returns = collect(tmp_path)["mpe"]["spread_3"]["MAPPO"][0]
    assert steps == [it * 100.0 for it in range(3, 34, 3)]
    assert returns == [float(-it) for it in range(3, 34, 3)]
    # The last 10 of the 11 evaluations: after iterations 6, 9, ..., 33.
    write_report(tmp_path, tmp_path / "out")
    assert "**-19.5** (n=1)" in (tmp_path / "out" / "mpe_table.md").read_text()


def test_finished_only_leaves_out_trials_that_did_not_reach_their_budget(tmp_path, capsys):
    fake_trial(tmp_path, "mpe", "spread_3", "MAPPO", 0, [-150.0] * 12)
    fake_trial(tmp_path, "mpe", "spread_3", "MAPPO", 1, [-140.0] * 12)
    fake_trial(tmp_path, "mpe", "spread_3", "MAPPO", 2, [-210.0] * 3, done=False)  # still running
    assert sorted(collect(tmp_path)["mpe"]["spread_3"]["MAPPO"]) == [0, 1, 2]
    assert sorted(collect(tmp_path, finished_only=True)["mpe"]["spread_3"]["MAPPO"]) == [0, 1]
    assert "MAPPG_trial_2" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--finished-only"]) == 0
    assert "**-145.0 ± 7.1** (n=2)" in (tmp_path / "mpe_table.md").read_text()


def test_train_metric_scores_the_training_iterations(tmp_path):
    trial = tmp_path / "parity_mpe" / "spread_3" / "MAPPO" / "MAPPG_trial_0"
    trial.mkdir(parents=True)
    lines = []
    for i in range(12):
        result = {"num_env_steps_sampled_lifetime": (i + 1) * 3200, "training_iteration": i + 1,
                  "env_runners": {"team_episode_return_mean": -200.0 + i}}
        if i % 4 == 3:
            result["evaluation"] = {"env_runners": {"team_episode_return_mean": 0.0}}
        lines.append(json.dumps(result))
    (trial / "result.json").write_text("\n".join(lines) + "\n")
    # A restored trial logs its checkpointed iteration again: the later record counts.
    rerun = json.loads(lines[5])
    rerun["env_runners"]["team_episode_return_mean"] = -300.0
    (trial / "result.json").write_text("\n".join(lines + [json.dumps(rerun)]) + "\n")
    steps, returns = collect(tmp_path, metric="train")["parity_mpe"]["spread_3"]["MAPPO"][0]
    assert len(returns) == 12 and returns[-1] == -189.0 and returns[5] == -300.0
    assert steps == sorted(steps)
    (trial / "result.json").write_text("\n".join(lines) + "\n")
    assert collect(tmp_path)["parity_mpe"]["spread_3"]["MAPPO"][0][1] == [0.0, 0.0, 0.0]
    write_report(tmp_path, tmp_path / "out", metric="train")
    # Mean of the last 10 training iterations: -198 ... -189.
    assert "**-193.5** (n=1)" in (tmp_path / "out" / "parity_mpe_table.md").read_text()
    with pytest.raises(ValueError, match="Unknown report metric"):
        write_report(tmp_path, metric="greedy")


def test_parity_profile_keeps_the_tuned_mpe_env_options():
    mpe, walker = select("parity")
    assert mpe.metric == walker.metric == "train" and mpe.timesteps == 1_000_000
    cfg = trial_config(mpe, "spread_3", "MAPPO")
    assert cfg["env_config"]["time_in_state"] is True and cfg["env_config"]["N"] == 3
    (six,) = select("paper", tasks=["spread_6"], algos=["MAPPO"])
    assert trial_config(six, "spread_6", "MAPPO")["env_config"]["N"] == 6


def test_report_command_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "rllib reproduce" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "No greedy team return histories" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--metric", "train"]) == 2
    assert "No training team return histories" in capsys.readouterr().err


def test_profiles_and_choices_are_validated(capsys):
    assert main(["reproduce", "--tasks", "spread_33"]) == 2
    assert "spread_33" in capsys.readouterr().err
    assert main(["reproduce", "--algos", "QMIX"]) == 2
    assert "QMIX" in capsys.readouterr().err
    # A known algorithm that the profile does not run: an error, not an empty run.
    assert main(["reproduce", "--algos", "MADDPG"]) == 2
    assert "'laptop' profile runs none of ['MADDPG']" in capsys.readouterr().err
    (mpe,) = select("laptop", tasks=["spread_3"], algos=["MAPPO"], seeds=4)
    assert mpe.tasks == ["spread_3"] and mpe.algos == ["MAPPO"] and mpe.seeds == 4
    assert mpe.seed_list("MAPPO") == [0, 1, 2, 3]
    (part,) = select("table1", tasks=["spread_3"], seeds=2, first_seed=1)
    assert part.seed_list("MAPPG") == [1, 2] and part.seed_list("MADDPG") == [1, 2]
    (table,) = select("table1", tasks=["spread_3"], first_seed=3)
    assert table.seed_list("MAPPO") == [3, 4, 5] and table.seed_list("MADDPG") == [3, 4]
    assert main(["reproduce", "--first-seed", "-1"]) == 2
    assert "--first-seed must be >= 0, got -1" in capsys.readouterr().err
    assert main(["reproduce", "--keep-checkpoints", "-2"]) == 2
    assert "--keep-checkpoints must be >= 0 (0 keeps every checkpoint), got -2" in capsys.readouterr().err
    cfg = trial_config(mpe, "spread_3", "MAPPO")
    assert cfg["use_aux_phase"] is False and cfg["evaluation_config"]["explore"] is False
    (abl,) = select("paper", tasks=["walker2d_2x3"], algos=["MAPPG-NA"])
    cfg = trial_config(abl, "walker2d_2x3", "MAPPG-NA")
    assert cfg["aux_critic_epochs"] == 0 and cfg["aux_kl"] == "ppg" and cfg["share_policy"] is False


def test_maddpg_cells_use_its_own_tuned_example_and_the_off_policy_budget():
    from rllib_mappg.experiments.runner import validate_studies

    (walker,) = select("parity", tasks=["walker2d_2x3"], algos=["MADDPG", "MAPPG"])
    assert walker.timesteps_of("MADDPG") == 500_000 and walker.timesteps_of("MAPPG") == 1_000_000
    cfg = trial_config(walker, "walker2d_2x3", "MADDPG")
    assert cfg["tau"] == 0.01 and "md_anneal_timesteps" not in cfg and cfg["share_policy"] is False
    (paper,) = select("paper", tasks=["ant_4x2"], algos=["MADDPG"])
    assert paper.timesteps_of("MADDPG") == 2_000_000  # paper V.C: 2M against 10M
    (laptop,) = select("laptop", tasks=["spread_3"])
    cfg = trial_config(replace(laptop, algos=["MADDPG"]), "spread_3", "MADDPG")
    assert cfg["env_steps_per_iteration"] == 1600 and cfg["env_config"]["agent_id_in_obs"] is True
    validate_studies(select("paper"))


def test_smoke_reproduction_end_to_end_then_report_regenerates(tmp_path):
    exe = Path(sys.executable).with_name("rllib")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    root = tmp_path / "res"
    proc = subprocess.run([str(exe), "reproduce", "--profile", "smoke", "--storage-path", str(root)],
                          capture_output=True, text=True, timeout=900, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = (root / "mpe_table.md").read_text()
    assert "MAPPG" in table and "MAPPO" in table and "MADDPG" in table and "(n=2)" in table
    histories = collect(root)["mpe"]["spread_3"]
    assert set(histories) == {"MAPPG", "MAPPO", "MADDPG"}
    assert all(len(h) == 2 for h in histories.values())
    assert json.loads((root / "run_info.json").read_text())[0]["machine"]["cpus"]
    (root / "mpe_table.md").unlink()
    again = subprocess.run([str(exe), "report", str(root)], capture_output=True, text=True,
                           timeout=300, env=env)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (root / "mpe_table.md").read_text() == table
    # A rerun with more seeds trains only the missing seed, beside the finished trials.
    mappo_dir = root / "mpe" / "spread_3" / "MAPPO"
    before = {d.name: (d / "result.json").read_text() for d in mappo_dir.iterdir() if d.is_dir()}
    more = subprocess.run([str(exe), "reproduce", "--profile", "smoke", "--tasks", "spread_3",
                           "--algos", "MAPPO", "--seeds", "3", "--storage-path", str(root)],
                          capture_output=True, text=True, timeout=900, env=env)
    assert more.returncode == 0, more.stdout[-3000:] + more.stderr[-3000:]
    mappo = collect(root)["mpe"]["spread_3"]["MAPPO"]
    assert sorted(mappo) == [0, 1, 2] and len(mappo[2][0]) == len(mappo[0][0])
    for name, text in before.items():
        assert (mappo_dir / name / "result.json").read_text() == text
    # A later part of a study names the seeds it lacks: only seed 5 trains, and the
    # report takes it beside seeds 0-2. Its 3000 env steps take over 20 iterations, so
    # it writes 3 checkpoints (10, 20, the end), of which it keeps the newest.
    part = subprocess.run([str(exe), "reproduce", "--profile", "smoke", "--tasks", "spread_3",
                           "--algos", "MAPPO", "--seeds", "1", "--first-seed", "5",
                           "--timesteps", "3000", "--keep-checkpoints", "1",
                           "--storage-path", str(root)],
                          capture_output=True, text=True, timeout=900, env=env)
    assert part.returncode == 0, part.stdout[-3000:] + part.stderr[-3000:]
    assert "seeds 5-5" in part.stdout
    assert sorted(collect(root)["mpe"]["spread_3"]["MAPPO"]) == [0, 1, 2, 5]
    (seed5,) = [d for d in mappo_dir.iterdir() if d.is_dir() and "seed=5" in d.name]
    kept = sorted(seed5.glob("checkpoint_*"))
    assert len(kept) == 1, kept
    final = json.loads((seed5 / "result.json").read_text().splitlines()[-1])["training_iteration"]
    assert final > 20
    assert json.loads((kept[0] / "rllib_mappg_manifest.json").read_text())["training_iteration"] == final


def test_two_trials_fit_on_two_cores():
    from rllib_mappg import MAPPG

    (study,) = select("laptop", tasks=["spread_3"])
    pgf = MAPPG.default_resource_request(trial_config(study, "spread_3", "MAPPG"))
    assert sum(b.get("CPU", 0) for b in pgf.bundles) <= 1.0


def fake_tune_trial(experiment_dir, name, params, returns, key=("env_runners",)):
    trial = experiment_dir / name
    trial.mkdir(parents=True)
    (trial / "params.json").write_text(json.dumps(params))
    lines = []
    for i, value in enumerate(returns):
        result = {"num_env_steps_sampled_lifetime": (i + 1) * 100, "training_iteration": i + 1}
        node = result
        for part in key:
            node = node.setdefault(part, {})
        node["team_episode_return_mean"] = value
        lines.append(json.dumps(result))
    (trial / "result.json").write_text("\n".join(lines) + "\n")


def test_a_sweep_folder_is_read_with_its_searched_values_as_columns(tmp_path):
    """`rllib train file` layout: <storage>/<experiment>/<trial>/; the task from the
    trial's env_config, the columns from what differs between the trials."""
    exp = tmp_path / "runs" / "spread-aux-sweep"
    base = {"env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 3}, "lr": 7e-4}
    for i, (interval, seed) in enumerate([(2, 0), (2, 1), (4, 0), (4, 1)]):
        params = {**base, "aux_interval": interval, "seed": seed}
        fake_tune_trial(exp, f"MAPPG_mpe_ab12c_0000{i}_{i}_aux_interval={interval}", params,
                        [-150.0 - interval - seed] * 12)
    # A second experiment in the same storage: MAPPO, no search.
    fake_tune_trial(tmp_path / "runs" / "mappo-spread-3", "MAPPO_mpe_cd34e_00000_0",
                    {**base, "use_aux_phase": False, "seed": 0}, [-160.0] * 12)
    data = collect(tmp_path / "runs", metric="train")
    assert set(data) == {"spread-aux-sweep", "mappo-spread-3"}
    sweep = data["spread-aux-sweep"]["spread_3"]
    assert sorted(sweep) == ["MAPPG aux_interval=2", "MAPPG aux_interval=4"]
    assert sorted(sweep["MAPPG aux_interval=4"]) == [0, 1]
    assert list(data["mappo-spread-3"]["spread_3"]) == ["MAPPO"]
    assert main(["report", str(tmp_path / "runs"), "--metric", "train",
                 "--output", str(tmp_path / "out")]) == 0
    table = (tmp_path / "out" / "spread-aux-sweep_table.md").read_text()
    assert "| task | MAPPG aux_interval=2 | MAPPG aux_interval=4 |" in table
    assert "**-152.5 ± 0.7** (n=2)" in table
    # The same scores' interquartile mean and its bootstrap interval.
    assert "| spread_3 | -152.5 [-153.0, -152.0] | -154.5 [-155.0, -154.0] |" in table
    assert (tmp_path / "out" / "spread-aux-sweep_curves.png").stat().st_size > 0


def test_a_report_regenerates_from_its_histories_alone(tmp_path, capsys):
    for seed in range(2):
        fake_trial(tmp_path / "res", "mpe", "spread_3", "MAPPG", seed, [-120.0 - seed] * 12)
        fake_trial(tmp_path / "res", "mpe", "spread_3", "MAPPO", seed, [-130.0 - 3 * seed] * 12)
    write_report(tmp_path / "res", tmp_path / "committed")
    first = (tmp_path / "committed" / "mpe_table.md").read_text()
    # A fresh clone holds the report's files but no trial folders.
    for name in ("mpe_table.md", "mpe_table.csv", "mpe_curves.png", "report.md"):
        (tmp_path / "committed" / name).unlink()
    assert main(["report", str(tmp_path / "committed")]) == 0
    assert (tmp_path / "committed" / "mpe_table.md").read_text() == first
    # Without histories of the metric asked for, the message says what it looked for.
    assert main(["report", str(tmp_path / "committed"), "--metric", "train"]) == 2
    assert "*_train_histories.csv" in capsys.readouterr().err


def test_a_study_run_in_parts_adds_an_earlier_parts_histories(tmp_path, capsys):
    # Part one (another machine): seeds 0 and 1 of MAPPG, seed 0 of MAPPO; its report
    # is all that is left of it.
    fake_trial(tmp_path / "one", "mpe", "spread_3", "MAPPG", 0, [-120.0] * 12)
    fake_trial(tmp_path / "one", "mpe", "spread_3", "MAPPG", 1, [-122.0] * 12)
    fake_trial(tmp_path / "one", "mpe", "spread_3", "MAPPO", 0, [-500.0] * 12)
    write_report(tmp_path / "one", tmp_path / "committed")
    earlier = tmp_path / "committed" / "mpe_eval_histories.csv"
    # Part two: seed 2 of MAPPG; MAPPO's seed 0 rerun (the trial here wins over the
    # earlier history), and a MAPPO seed 1 still running, whose seed the earlier part
    # does not hold.
    fake_trial(tmp_path / "two", "mpe", "spread_3", "MAPPG", 2, [-124.0] * 12)
    fake_trial(tmp_path / "two", "mpe", "spread_3", "MAPPO", 0, [-130.0] * 12)
    fake_trial(tmp_path / "two", "mpe", "spread_3", "MAPPO", 1, [-140.0] * 3, done=False)
    assert main(["report", str(tmp_path / "two"), "--finished-only", "--add-histories",
                 str(earlier), "--output", str(tmp_path / "merged")]) == 0
    table = (tmp_path / "merged" / "mpe_table.md").read_text()
    assert "**-122.0 ± 2.0** (n=3)" in table      # MAPPG: -120, -122, -124
    assert "-130.0 (n=1)" in table                # MAPPO: the rerun seed 0 alone
    data = collect(tmp_path / "two", add_histories=[earlier])
    assert sorted(data["mpe"]["spread_3"]["MAPPG"]) == [0, 1, 2]
    assert data["mpe"]["spread_3"]["MAPPO"][0][1] == [-130.0] * 12
    # A file that is not a histories CSV, or is missing, is refused with what to pass.
    assert main(["report", str(tmp_path / "two"), "--add-histories",
                 str(tmp_path / "committed" / "mpe_table.csv")]) == 2
    assert "_eval_histories.csv" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "two"), "--add-histories", str(tmp_path / "no.csv")]) == 2
    assert "No histories CSV" in capsys.readouterr().err


def test_marl_eval_json_has_marl_evals_layout(tmp_path):
    for seed in range(2):
        fake_trial(tmp_path, "mpe", "spread_3", "MAPPG", seed, [-200.0 + i for i in range(12)])
    out = tmp_path / "marl_eval.json"
    assert main(["report", str(tmp_path), "--marl-eval", str(out)]) == 0
    data = json.loads(out.read_text())
    runs = data["mpe"]["spread_3"]["MAPPG"]
    assert sorted(runs) == ["run_0", "run_1"]
    run = runs["run_1"]
    assert run["step_0"] == {"step_count": 100, "episode_return": [-200.0]}
    assert run["step_11"] == {"step_count": 1200, "episode_return": [-189.0]}
    assert run["absolute_metrics"]["episode_return"] == [-200.0 + i for i in range(2, 12)]


def test_ctrl_c_stops_a_reproduction_and_the_same_command_resumes_it(tmp_path):
    """Ctrl+C ends the study in the cell it stopped (exit 130), later cells never
    start, and running the command again finishes everything."""
    import signal

    exe = Path(sys.executable).with_name("rllib")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    root = tmp_path / "res"
    cmd = [str(exe), "reproduce", "--profile", "smoke", "--algos", "MAPPG", "MAPPO",
           "--seeds", "1", "--timesteps", "2000", "--storage-path", str(root)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stdout:
        if "] iter    2 " in line:
            proc.send_signal(signal.SIGINT)
            break
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, out[-2000:] + err[-3000:]
    assert "interrupted; cells not yet started were left alone" in err
    assert (root / "mpe" / "spread_3" / "MAPPG").is_dir()
    assert not (root / "mpe" / "spread_3" / "MAPPO").exists()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    done = collect(root, finished_only=True)["mpe"]["spread_3"]
    assert set(done) == {"MAPPG", "MAPPO"} and all(len(h) == 1 for h in done.values())


def test_select_studies_keeps_only_the_named_ones(capsys):
    # The paper profile's ablation holds the mamujoco study's Walker2d MAPPG cell too.
    both = select("paper", tasks=["walker2d_2x3"], algos=["MAPPG"])
    assert [s.name for s in both] == ["mamujoco", "ablation"]
    (only,) = select("paper", tasks=["walker2d_2x3"], algos=["MAPPG"], studies=["ablation"],
                     timesteps=2_000_000)
    assert (only.name, only.algos, only.timesteps) == ("ablation", ["MAPPG"], 2_000_000)
    assert main(["reproduce", "--profile", "paper", "--studies", "table2"]) == 2
    assert "no study 'table2'; choose from ['mpe', 'mamujoco', 'ablation']" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"studies \['ablation'\] have no cell.*drop --studies"):
        select("paper", tasks=["spread_3"], studies=["ablation"])
