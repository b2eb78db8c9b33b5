"""analysis/seed_scores.py: per-seed scores of a study, and what it says on a wrong spec."""


import pytest

from tests.analysis import analysis_script

seed_scores = analysis_script("seed_scores")


def report_folder(tmp_path, seeds):
    """An earlier report's train histories: seed -> team returns at 1k, 2k, ... env steps."""
    rows = ["task,algo,seed,env_steps,value"]
    for seed, returns in seeds.items():
        rows += [f"walker2d_2x3,MAPPO,{seed},{1000 * (i + 1)},{r}" for i, r in enumerate(returns)]
    (tmp_path / "study_train_histories.csv").write_text("\n".join(rows) + "\n")
    return tmp_path


def test_scores_are_each_seeds_last_10_iterations(tmp_path, capsys):
    root = report_folder(tmp_path, {0: [0.0] * 5 + [10.0] * 10, 1: [14.0] * 12})
    assert seed_scores.main([f"{root}:MAPPO:walker2d_2x3"]) == 0
    # seeds 10 and 14: mean 12, sample std sqrt(8) = 2.83
    assert "12.0 ± 2.8 (n=2; seed 0: 10.0, seed 1: 14.0)" in capsys.readouterr().out


def test_one_seed_prints_its_mean_and_no_test(tmp_path, capsys):
    root = report_folder(tmp_path, {0: [5.0] * 10})
    seed_scores.main([f"{root}:MAPPO:walker2d_2x3", f"{root}:MAPPO:walker2d_2x3"])
    out = capsys.readouterr().out
    assert "5.0 (n=1; seed 0: 5.0)" in out and "Welch" not in out


@pytest.mark.parametrize("spec, message", [
    ("results/parity/study", "expected <study root>:<algorithm>"),
    ("{root}/missing:MAPPO", "no folder"),
    ("{root}:MAPPG:walker2d_2x3", "no finished MAPPG trials on 'walker2d_2x3'.*holds MAPPO:walker2d_2x3"),
    ("{root}:MAPPO", "no finished MAPPO trials on 'spread_3'"),
])
def test_a_wrong_spec_says_what_to_change(tmp_path, spec, message):
    root = report_folder(tmp_path, {0: [1.0] * 10})
    with pytest.raises(SystemExit, match=message):
        seed_scores.main([spec.format(root=root)])


def test_help_prints_the_usage(capsys):
    assert seed_scores.main(["--help"]) == 0
    assert "<study root>:<algorithm>[:<task>]" in capsys.readouterr().out


def test_at_points_are_9_iteration_means_and_a_short_seed_is_named(tmp_path, capsys):
    root = report_folder(tmp_path, {0: [float(i) for i in range(20)], 1: [1.0] * 5})
    with pytest.raises(SystemExit, match="seed 1 ends at 5,000 env steps, before --at 10000"):
        seed_scores.main(["--at", "10000", f"{root}:MAPPO:walker2d_2x3"])
    root = report_folder(tmp_path, {0: [float(i) for i in range(20)]})
    seed_scores.main(["--at", "10000", f"{root}:MAPPO:walker2d_2x3"])
    # iterations 10k (index 9) +- 4: values 5..13, mean 9
    assert "around 10000: 9.0" in capsys.readouterr().out


def test_window_end_and_change_between_points(tmp_path, capsys):
    # seed 0: 1..20, seed 1: 21..40 at 1k, 2k, ... 20k env steps
    root = report_folder(tmp_path, {0: [float(i) for i in range(1, 21)],
                                    1: [float(i) for i in range(21, 41)]})
    seed_scores.main(["--window", "3", "--at", "5000", "end", f"{root}:MAPPO:walker2d_2x3"])
    out = capsys.readouterr().out
    # around 5k: iterations 4k-6k, values 4, 5, 6 and 24, 25, 26; last 3: 18..20 and 38..40
    assert "around 5000: 15.0 (5.0, 25.0)" in out
    assert "last 3: 29.0 (19.0, 39.0)" in out
    assert "change 5000 -> end: +14.0 (+14.0, +14.0)" in out
    assert "29.0 ± 14.1 (n=2; seed 0: 19.0, seed 1: 39.0)" in out


def test_welch_on_the_change_between_two_studies(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    flat = report_folder(tmp_path / "a", {0: [0.0] * 10, 1: [1.0] * 10, 2: [2.0] * 10})
    rising = report_folder(tmp_path / "b", {s: [0.0] * 5 + [10.0 + s] * 5 for s in range(3)})
    seed_scores.main(["--window", "1", "--at", "1000", "end",
                      f"{flat}:MAPPO:walker2d_2x3", f"{rising}:MAPPO:walker2d_2x3"])
    out = capsys.readouterr().out
    # changes: 0, 0, 0 against 10, 11, 12: the flat study's change has no spread
    assert "change 1000 -> end: +0.0" in out and "change 1000 -> end: +11.0 (+10.0, +11.0, +12.0)" in out
    # t = 11 / sqrt(1/3) = 19.1 on 2 degrees of freedom: p = 0.003
    assert "Welch p on the change = 0.00" in out


def test_metric_eval_reads_the_greedy_evaluations(tmp_path, capsys):
    (tmp_path / "study_eval_histories.csv").write_text(
        "task,algo,seed,env_steps,value\n" + "".join(
            f"spread_3,MAPPG,0,{1000 * (i + 1)},{-i}\n" for i in range(12)))
    assert seed_scores.main(["--metric", "eval", f"{tmp_path}:MAPPG"]) == 0
    # last 10 of 0, -1, ..., -11: -2..-11, mean -6.5
    assert "-6.5 (n=1; seed 0: -6.5)" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--metric", "greedy"], "--metric 'greedy': use train"),
    (["--window", "0"], "--window '0': give a whole number"),
    (["--window", "x"], "--window 'x': give a whole number"),
])
def test_a_wrong_option_says_what_to_change(tmp_path, argv, message):
    root = report_folder(tmp_path, {0: [1.0] * 10})
    with pytest.raises(SystemExit, match=message):
        seed_scores.main(argv + [f"{root}:MAPPO:walker2d_2x3"])
