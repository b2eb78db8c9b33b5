"""analysis/official_scores.py: the official code's summary.json read as its stdout log is."""

import json

import pytest

from tests.analysis import analysis_script

official_scores = analysis_script("official_scores")

LOGDIR = "/x/results/MPE/simple_speaker_listener/rmappo/table1/run1/logs"


def summary(tmp_path, scalars):
    """A tensorboardX export: "<logdir>/<main tag>/<tag>" -> [[wall time, step, value], ...]."""
    path = tmp_path / "seed_1.json"
    path.write_text(json.dumps({f"{LOGDIR}/{tag}/{tag.split('/')[-1]}": rows
                                for tag, rows in scalars.items()}))
    return path


def test_separated_runner_reads_agent0_and_orders_by_step(tmp_path):
    path = summary(tmp_path, {
        "agent0/average_episode_rewards": [[2.0, 6400, -70.0], [1.0, 3200, -80.0]],
        "agent1/average_episode_rewards": [[1.0, 3200, 99.0], [2.0, 6400, 99.0]],
        "agent0/eval_average_episode_rewards": [[3.0, 32000, -40.0]],
    })
    assert official_scores.read_log(path) == ([3200, 6400], [-80.0, -70.0])
    assert official_scores.read_eval(path) == ([32000], [-40.0])


def test_shared_runner_tags_have_no_agent(tmp_path):
    path = summary(tmp_path, {"average_episode_rewards": [[1.0, 3200, -50.0]]})
    assert official_scores.read_log(path) == ([3200], [-50.0])


def test_summary_without_the_scalar_names_what_is_missing(tmp_path):
    path = summary(tmp_path, {"agent0/value_loss": [[1.0, 3200, 0.1]]})
    with pytest.raises(SystemExit, match="average_episode_rewards.*summary.json"):
        official_scores.read_log(path)


def test_main_scores_last_10_evaluations(tmp_path, capsys):
    train = [[1.0, 3200 * (i + 1), -80.0 + i] for i in range(20)]
    evals = [[1.0, 32000 * (i + 1), float(v)] for i, v in enumerate([-90] * 5 + [-40] * 10)]
    path = summary(tmp_path, {"agent0/average_episode_rewards": train,
                              "agent0/eval_average_episode_rewards": evals})
    assert official_scores.main([str(path), "--at", "32000"]) == 0
    out = capsys.readouterr().out
    assert "| seed_1 | 15 | -40.0 |" in out  # the 5 early -90s fall outside the last 10
    assert "| seed_1 (to 64,000) | -71.0 | -65.5 |" in out  # 9 updates around 32k: -75..-67; last 10: -70..-61
    assert "| mean over 1 | | -40.0 |" in out  # one run: its mean alone, no "± nan"


def test_main_prints_a_dash_past_the_runs_end(tmp_path, capsys):
    # A run that stopped at 64k has no value at 1M: "-" in its row and in the mean row.
    train = [[1.0, 3200 * (i + 1), -80.0 + i] for i in range(20)]
    evals = [[1.0, 32000, -40.0]]
    path = summary(tmp_path, {"agent0/average_episode_rewards": train,
                              "agent0/eval_average_episode_rewards": evals})
    assert official_scores.main([str(path), "--at", "32000", "1000000"]) == 0
    out = capsys.readouterr().out
    assert "| seed_1 (to 64,000) | -71.0 | - | -65.5 |" in out
    assert "| mean over 1 | -71.0 | - | -65.5 |" in out
    assert "nan" not in out
