"""analysis/maddpg_q_check.py: a MADDPG critic's logged Q against the most any policy is worth."""

import csv
import json
import pickle

import pytest

from tests.analysis import analysis_script

q_check = analysis_script("maddpg_q_check")

P = "learners/shared_critic/"


def trial(tmp_path, q=30.0, actor_loss=-31.0, reward_stats=None):
    """A trial folder as Tune writes it: progress.csv, params.json and one checkpoint."""
    d = tmp_path / "MADDPG_mpe_0_seed=0"
    learner = d / "checkpoint_000000" / "learner_group" / "learner"
    learner.mkdir(parents=True)
    with open(learner / "state.pkl", "wb") as f:
        pickle.dump({"maddpg_reward_stats": reward_stats
                     if reward_stats is not None else {"mean": -2.0, "var": 4.0, "count": 9.0}}, f)
    (d / "params.json").write_text(json.dumps({"gamma": 0.9}))
    cols = ["num_env_steps_sampled_lifetime", "env_runners/team_episode_return_mean",
            "env_runners/episode_len_mean", P + "q_mean", P + "target_mean", P + "critic_loss",
            P + "actor_loss"]
    with open(d / "progress.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerow([1000, -100.0, 25, 5.0, 5.0, 0.5, -5.5])
        w.writerow([2000, -50.0, 25, q, 29.0, 2.0, actor_loss])
    return d


def test_figures_against_hand_values(tmp_path):
    c = q_check.check(trial(tmp_path))
    # std 2; best standardised reward (0 + 2) / 2 = 1 per step, / (1 - 0.9): 10
    assert c["bound"] == pytest.approx(10.0)
    # actors: -50 / 25 = -2 per step, standardised 0: worth 0
    assert c["at_rate"] == pytest.approx(0.0)
    # gap 31 - 30 = 1; 0.9 / 0.1 x 1 = 9
    assert c["gap"] == pytest.approx(1.0) and c["gap_fixed_point"] == pytest.approx(9.0)
    assert (c["q"], c["env_steps"], c["target"]) == (30.0, 2000.0, 29.0)


def test_the_report_names_q_above_the_bound(tmp_path, capsys):
    root = trial(tmp_path).parent
    assert q_check.main([str(root)]) == 0
    out = capsys.readouterr().out
    assert "Q 30.0" in out and "above the bound 10.0" in out
    # a task paying up to +2 per step: bound (2 + 2) / 2 / 0.1 = 20, still below Q 30
    q_check.main([str(root), "--max-reward", "2"])
    assert "above the bound 20.0" in capsys.readouterr().out
    q_check.main([str(trial(tmp_path / "low", q=5.0, actor_loss=-5.0).parent)])
    assert "within the bound 10.0" in capsys.readouterr().out


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "missing", "no such folder"),
    (lambda p: p, "no trial with progress.csv and a checkpoint"),
    (lambda p: trial(p, reward_stats={}).parent, "no maddpg_reward_stats"),
])
def test_wrong_input_says_what_to_change(tmp_path, make, message):
    with pytest.raises(SystemExit, match=message):
        q_check.main([str(make(tmp_path))])


def test_max_reward_needs_a_number(tmp_path):
    with pytest.raises(SystemExit, match="--max-reward: give the most the task pays"):
        q_check.main([str(trial(tmp_path).parent), "--max-reward", "zero"])
