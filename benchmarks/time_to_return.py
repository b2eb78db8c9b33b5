"""Wall time and env steps until a run's training return first reaches a threshold.

Reads Tune trial folders (each with its ``result.json``, as ``rllib train file`` and
``rllib reproduce`` write them) and prints, per trial, the first iteration at which
the mean team return over the last ``--window`` iterations reaches ``--threshold``:
its env steps and its training wall time (Tune's ``time_total_s``: every iteration's
sampling, updates and evaluation, no start-up), then the median over the trials, and
each trial's wall seconds per 1,000 env steps over the whole run.

Usage (repository root, package virtualenv)::

    for seed in 0 1 2; do
      rllib train file tuned_examples/mappo_spread.yaml --name ttr_mappo_s$seed \\
        --stop-timesteps 1000000 --config "{\\"seed\\": $seed, \\"env_config\\": \\
        {\\"N\\": 3, \\"backend\\": \\"numpy\\", \\"time_in_state\\": true}}" \\
        --storage-path ~/ray_results
    done
    python benchmarks/time_to_return.py ~/ray_results/ttr_mappo_s* --threshold -136

The official MAPPO reaches a team return of about -136 at 1M env steps on Spread-3
(results/parity/).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import sys
from typing import Any, Dict, Iterator, List, Optional

RETURN_KEYS = (("env_runners", "team_episode_return_mean"), ("env_runners", "episode_return_mean"))


def trial_dirs(paths: List[str]) -> Iterator[str]:
    """Every folder holding a result.json under (or at) each path."""
    for path in paths:
        if os.path.isfile(os.path.join(path, "result.json")):
            yield path
            continue
        for found in sorted(glob.glob(os.path.join(path, "**", "result.json"), recursive=True)):
            yield os.path.dirname(found)


def read_results(trial: str) -> List[Dict[str, Any]]:
    rows = []
    with open(os.path.join(trial, "result.json")) as f:
        for line in f:
            line = line.strip()
            if line:
                rows.append(json.loads(line))
    return rows


def team_return(row: Dict[str, Any]) -> Optional[float]:
    for outer, inner in RETURN_KEYS:
        value = row.get(outer, {}).get(inner)
        if value is not None:
            return float(value)
    return None


def first_reach(rows: List[Dict[str, Any]], threshold: float, window: int) -> Optional[Dict[str, float]]:
    """The first iteration whose trailing ``window``-iteration mean return reaches
    ``threshold``: its env steps, wall time and that mean; None if never."""
    returns: List[float] = []
    for row in rows:
        value = team_return(row)
        if value is None:
            continue
        returns.append(value)
        if len(returns) >= window:
            mean = sum(returns[-window:]) / window
            if mean >= threshold:
                return {"env_steps": float(row.get("num_env_steps_sampled_lifetime")
                                           or row["env_runners"]["num_env_steps_sampled_lifetime"]),
                        "time_s": float(row["time_total_s"]), "mean": mean,
                        "iteration": float(row["training_iteration"])}
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("paths", nargs="+", help="trial folders, or folders above them")
    parser.add_argument("--threshold", type=float, default=-136.0, help="team return (-136)")
    parser.add_argument("--window", type=int, default=9, help="iterations averaged (9)")
    args = parser.parse_args(argv)
    trials = list(trial_dirs(args.paths))
    if not trials:
        print(f"No result.json under {args.paths}: give the folders rllib train file wrote "
              "(--storage-path/NAME).", file=sys.stderr)
        return 2
    times, steps = [], []
    print(f"| trial | env steps at {args.threshold:g} | training time (s) | "
          f"{args.window}-iteration mean | whole run: s per 1,000 env steps |")
    print("|---|---:|---:|---:|---:|")
    for trial in trials:
        rows = read_results(trial)
        if not rows:
            continue
        hit = first_reach(rows, args.threshold, args.window)
        last = rows[-1]
        last_steps = float(last.get("num_env_steps_sampled_lifetime")
                           or last["env_runners"]["num_env_steps_sampled_lifetime"])
        per_k = 1000.0 * float(last["time_total_s"]) / max(last_steps, 1.0)
        name = os.path.basename(trial.rstrip("/"))
        if hit is None:
            print(f"| {name} | not reached | | | {per_k:.3f} |")
            continue
        times.append(hit["time_s"])
        steps.append(hit["env_steps"])
        print(f"| {name} | {hit['env_steps']:,.0f} | {hit['time_s']:.0f} | {hit['mean']:.1f} | "
              f"{per_k:.3f} |")
    if times:
        print(f"\nmedian over {len(times)} of {len(trials)} trials: {statistics.median(times):.0f} s "
              f"({statistics.median(times) / 60:.1f} min) of training, "
              f"{statistics.median(steps):,.0f} env steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
