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
