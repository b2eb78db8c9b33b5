"""1 learner vs 2 learners, MAPPG Spread-3, seed 0, 300k env steps (commands in cmd_nl*.txt).

Usage (repository root): python analysis/multi_learner_compare.py
"""

import csv
import statistics
from pathlib import Path

from rllib_mappg.experiments.stats import window_mean

# The data: results/multi_learner/ of the repository.
HERE = Path(__file__).resolve().parent.parent / "results" / "multi_learner"
KEY = "env_runners/team_episode_return_mean"


def curve(run: str):
    (progress,) = HERE.glob(f"{run}/*/*/progress.csv")
    rows = list(csv.DictReader(progress.open()))
    return ([float(r["num_env_steps_sampled_lifetime"]) for r in rows],
            [float(r[KEY]) for r in rows], rows)


runs = {"1 learner": curve("nl0"), "2 learners": curve("nl2")}
points = [50_000, 100_000, 200_000, 300_000]
print("| run | " + " | ".join(f"{p // 1000}k" for p in points) + " | last 10 | aux phases |")
print("|---|" + "---:|" * (len(points) + 2))
for name, (steps, rets, rows) in runs.items():
    aux = sum(float(r["mappg/aux_phase_ran"]) for r in rows)
    print(f"| {name} | " + " | ".join(f"{window_mean(steps, rets, p):.1f}" for p in points)
          + f" | {statistics.mean(rets[-10:]):.1f} | {aux:.0f} |")
