"""benchmarks/time_to_return.py: the first iteration whose trailing mean reaches a return."""

import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(REPO, "benchmarks", "time_to_return.py")
sys.path.insert(0, os.path.join(REPO, "benchmarks"))
try:
    import time_to_return
finally:
    sys.path.remove(os.path.join(REPO, "benchmarks"))


def rows(returns, steps_per_iter=1000, seconds_per_iter=2.0):
    return [{"training_iteration": i + 1, "time_total_s": seconds_per_iter * (i + 1),
             "env_runners": {"team_episode_return_mean": r,
                             "num_env_steps_sampled_lifetime": steps_per_iter * (i + 1)}}
            for i, r in enumerate(returns)]


def test_first_reach_uses_the_trailing_window_mean():
    # Window 3: means -150, -140, -130 (reached at iteration 5), though iteration 3
    # alone is already above the threshold.
    hit = time_to_return.first_reach(rows([-160, -160, -130, -130, -130]), -136.0, 3)
    assert hit == {"env_steps": 5000.0, "time_s": 10.0, "mean": pytest.approx(-130.0),
                   "iteration": 5.0}
    assert time_to_return.first_reach(rows([-200] * 20), -136.0, 9) is None


def test_script_prints_each_trial_and_the_median(tmp_path):
    for name, returns in [("a", [-150, -130, -130]), ("b", [-150, -150, -140, -120]),
                          ("c", [-200, -200])]:
        trial = tmp_path / "exp" / name
        trial.mkdir(parents=True)
        (trial / "result.json").write_text("\n".join(json.dumps(r) for r in rows(returns)))
    proc = subprocess.run([sys.executable, SCRIPT, str(tmp_path / "exp"), "--threshold", "-136",
                           "--window", "2"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "| a | 3,000 | 6 |" in proc.stdout and "| c | not reached |" in proc.stdout
    assert "median over 2 of 3 trials: 7 s" in proc.stdout  # a at iteration 3 (6 s), b at 4 (8 s)
    empty = subprocess.run([sys.executable, SCRIPT, str(tmp_path / "nothing")],
                           capture_output=True, text=True, timeout=60)
    assert empty.returncode == 2 and "No result.json" in empty.stderr
