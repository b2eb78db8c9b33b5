"""Scores of a peer's MAPPO runs (the official code's Spread-3, HARL's MaMuJoCo), in this
package's convention.

Reads the stdout logs of marlbenchmark/on-policy's ``train_mpe.py`` run with
``--log_interval 1`` (one "total num timesteps" line and one "average episode rewards"
line per update; that figure is the mean team return of the update's 128 episodes,
the package's ``env_runners/team_episode_return_mean``), or of PKU-MARL/HARL's
``examples/train.py`` with ``--log_interval 1`` (its "average episode reward" line: the
mean return of the episodes the update finished; its "Evaluation average episode
reward" lines go to ``--eval-csv``). The official code's separated-policy runner (its
Speaker-Listener script passes ``--share_policy``, which turns sharing off) prints no
returns: give that run's ``logs/summary.json`` instead (tensorboardX's export, written
when the run ends; agent 0's ``average_episode_rewards`` is the team return, the reward
being shared, and its ``eval_average_episode_rewards`` the greedy evaluations).

It writes them as one CSV (env steps, one column per seed) and prints, per seed and as
mean over seeds, the 9-update means around given env steps and the mean of the last 10
updates (the score ``rllib report`` gives this package's runs), the mean of the last 10
evaluations where every run has some, then Welch's test against a study of this package.

Usage (repository root):
    python analysis/official_scores.py results/parity/official_log1/seed_*.log \
        --csv results/parity/official_log1/spread3_team_return_by_update.csv \
        --against results/parity/study_rcritic:MAPPO
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import statistics
import sys
from pathlib import Path
from typing import Dict, List, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
from seed_scores import histories_of  # noqa: E402  (this folder's scorer of our runs)

from rllib_mappg.experiments.stats import format_cell, format_mean_std, last_k_mean, window_mean  # noqa: E402

STEPS = re.compile(r"total num timesteps (\d+)/")
# The official code's "average episode rewards is", HARL's "average episode reward is".
REWARD = re.compile(r"average episode rewards? is (-?\d+(?:\.\d+)?(?:e-?\d+)?)")


def _is_eval(line: str) -> bool:
    # The official code's "eval average episode rewards", HARL's "Evaluation average ...".
    return line.lower().startswith("eval")


def read_eval(path: Path) -> Tuple[List[int], List[float]]:
    """(env steps, evaluation return) per evaluation in a HARL or official log."""
    if path.suffix == ".json":
        return read_summary(path, "eval_average_episode_rewards")
    steps, rets, last = [], [], 0
    for line in path.read_text().splitlines():
        m = STEPS.search(line)
        if m:
            last = int(m.group(1))
        elif _is_eval(line) and REWARD.search(line):
            steps.append(last)
            rets.append(float(REWARD.search(line).group(1)))
    return steps, rets


def read_summary(path: Path, name: str) -> Tuple[List[int], List[float]]:
    """(env steps, value) of scalar ``name`` in an official run's ``summary.json``."""
    # Keys are tensorboardX's "<logdir>/<tag>/<tag>"; tags are "<name>" (shared runner)
    # or "agent<i>/<name>" (separated runner, where agent 0 stands for the team).
    series = {k: v for k, v in json.loads(path.read_text()).items()
              if k.endswith("/" + name) and ("/agent" not in k or "/agent0/" in k)}
    if not series:
        raise SystemExit(f"{path}: no {name!r} scalars (is it the official run's logs/summary.json?)")
    points = sorted((int(step), float(value)) for _, step, value in next(iter(series.values())))
    return [s for s, _ in points], [v for _, v in points]


def read_log(path: Path) -> Tuple[List[int], List[float]]:
    """(env steps, team return) per update, in the order logged."""
    if path.suffix == ".json":
        return read_summary(path, "average_episode_rewards")
    steps, rets, pending = [], [], None
    for line in path.read_text().splitlines():
        m = STEPS.search(line)
        if m:
            pending = int(m.group(1))
            continue
        m = REWARD.search(line)
        if m and pending is not None and not _is_eval(line):
            steps.append(pending)
            rets.append(float(m.group(1)))
            pending = None
    if not steps:
        raise SystemExit(f"{path}: no 'total num timesteps' / 'average episode rewards' lines "
                         "(run train_mpe.py with --log_interval 1 and keep its stdout).")
    return steps, rets


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("logs", nargs="+", type=Path,
                        help="train_mpe.py stdout logs (or its logs/summary.json), one per seed")
    parser.add_argument("--at", type=int, nargs="*", default=[100_000, 250_000, 500_000, 750_000])
    parser.add_argument("--csv", type=Path, help="write the per-update returns here")
    parser.add_argument("--eval-csv", type=Path,
                        help="write the logs' evaluation returns here (env_steps, run, return)")
    parser.add_argument("--against", help="<study root>:<algorithm>[:<task>] of this package "
                                          "(analysis/seed_scores.py's form) for Welch's test")
    args = parser.parse_args(argv)
    runs: Dict[str, Tuple[List[int], List[float]]] = {p.stem: read_log(p) for p in args.logs}
    lengths = {len(s) for s, _ in runs.values()}
    if len(lengths) != 1:
        print(f"warning: runs of different lengths {sorted(lengths)} (unfinished run?)", file=sys.stderr)
    if args.csv:
        with args.csv.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["env_steps", *runs])
            first = next(iter(runs.values()))[0]
            for i, s in enumerate(first):
                w.writerow([s, *(r[1][i] if i < len(r[1]) else "" for r in runs.values())])
    evals = {p.stem: read_eval(p) for p in args.logs}
    if args.eval_csv:
        with args.eval_csv.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["env_steps", "run", "eval_return"])
            for name, (steps, rets) in evals.items():
                for s, r in zip(steps, rets):
                    w.writerow([s, name, r])
    scores = {name: last_k_mean(r, 10) for name, (_, r) in runs.items()}
    print("| run | " + " | ".join(f"{p:,}" for p in args.at) + " | last 10 updates |")
    print("|---|" + "---:|" * (len(args.at) + 1))
    for name, (steps, rets) in runs.items():
        print(f"| {name} (to {steps[-1]:,}) | " + " | ".join(
            format_cell(window_mean(steps, rets, p)) for p in args.at) + f" | {scores[name]:.1f} |")
    mean_at = [statistics.mean(window_mean(*run, p) for run in runs.values()) for p in args.at]
    vals = list(scores.values())
    # "-" in the mean row too where any run stops short of the point.
    print(f"| mean over {len(runs)} | " + " | ".join(format_cell(m) for m in mean_at)
          + f" | {format_mean_std(vals)} |")
    if all(rets for _, rets in evals.values()):
        # The paper's protocol (and rllib report's default): each run's last 10 greedy evaluations.
        eval_scores = [last_k_mean(rets, 10) for _, rets in evals.values()]
        print("\n| run | evaluations | last 10 evaluations |\n|---|---:|---:|")
        for (name, (_, rets)), score in zip(evals.items(), eval_scores):
            print(f"| {name} | {len(rets)} | {score:.1f} |")
        print(f"| mean over {len(evals)} | | {format_mean_std(eval_scores)} |")
    if args.against:
        from scipy import stats as sps

        ours = [last_k_mean(rets, 10) for _, rets in histories_of(args.against).values()]
        # Welch's test needs two runs on each side (one run has no variance).
        p = (f"Welch p = {sps.ttest_ind(vals, ours, equal_var=False).pvalue:.2f}"
             if min(len(vals), len(ours)) > 1 else "no Welch test (needs >= 2 runs on each side)")
        print(f"\n{args.against}: {format_mean_std(ours)} (n={len(ours)}); "
              f"official {format_mean_std(vals)} (n={len(vals)}); {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
