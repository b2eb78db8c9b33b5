"""Greedy against sampled scores of trial checkpoints, beside the training return.

Usage (repository root):
    python analysis/greedy_vs_sampled.py TRIAL_DIR ... --at 1000000 2000000 [--episodes 10]
        [--seed 0] [--json FILE] [--markdown FILE]
    python analysis/greedy_vs_sampled.py --merge SCORES.json ... --markdown FILE

For each Tune trial folder (``progress.csv`` and ``checkpoint_*`` with their
``rllib_mappg_manifest.json``) and each ``--at`` budget, takes the checkpoint nearest to
that many env steps (a run stopped at a budget saves its last one just past it) and evaluates it as ``rllib evaluate`` does (episodes one after
another in this process, episode i reset with seed + i), greedy and with ``--explore``;
beside them the training team return that the run logged (``env_runners/
team_episode_return_mean``, a mean over the last episodes) averaged over the 10
iterations up to the checkpoint. A trial's label is its folder's experiment name (the
parent folder), e.g. ``gru_mappo_s0``, or the folder itself where it holds
``progress.csv.gz`` (a trial a study kept under ``results/<study>/kept/<label>``).
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import os
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

STEPS = "num_env_steps_sampled_lifetime"
TRAIN_RETURN = "env_runners/team_episode_return_mean"


def progress_rows(trial: Path) -> List[Dict[str, str]]:
    """The rows of a trial's ``progress.csv`` (or of the ``progress.csv.gz`` a study kept)."""
    plain = trial / "progress.csv"
    if plain.is_file():
        with open(plain, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    with gzip.open(trial / "progress.csv.gz", "rt", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def checkpoint_steps(trial: Path) -> List[tuple]:
    """[(env steps, training iteration, checkpoint dir)] of a trial, by iteration."""
    rows = progress_rows(trial)
    steps_at = {int(float(r["training_iteration"])): int(float(r[STEPS])) for r in rows}
    out = []
    for ck in sorted(trial.glob("checkpoint_*")):
        manifest = ck / "rllib_mappg_manifest.json"
        if not manifest.is_file():
            continue
        it = int(json.loads(manifest.read_text())["training_iteration"])
        if it in steps_at:
            out.append((steps_at[it], it, ck))
    return sorted(out)


def training_return(trial: Path, iteration: int, window: int = 10) -> float:
    rows = [r for r in progress_rows(trial) if int(float(r["training_iteration"])) <= iteration]
    values = [float(r[TRAIN_RETURN]) for r in rows[-window:] if r.get(TRAIN_RETURN)]
    return float(np.mean(values)) if values else float("nan")


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("trials", nargs="*", help="Tune trial folders")
    p.add_argument("--at", type=int, nargs="+", help="Env-step budgets to score")
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="Instead of evaluating, table the rows of earlier --json outputs")
    p.add_argument("--episodes", type=int, default=10, help="Episodes per score (default 10)")
    p.add_argument("--seed", type=int, default=0, help="Episode i resets the env with seed + i")
    p.add_argument("--json", help="Write every figure (per-episode returns too) here")
    p.add_argument("--markdown", help="Write the table as markdown here")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    if args.merge:
        if args.trials:
            p.error("give trial folders or --merge, not both")
        rows = [r for path in args.merge for r in json.loads(Path(path).read_text())["rows"]]
        write_outputs(args, sorted(rows, key=lambda r: (r["trial"], r["env_steps"])))
        return 0
    if not args.trials or not args.at:
        p.error("give trial folders and --at (or --merge)")
    trials = [Path(t) for t in args.trials]
    for t in trials:
        if not ((t / "progress.csv").is_file() or (t / "progress.csv.gz").is_file()):
            p.error(f"{t} holds no progress.csv: pass Tune trial folders")

    from rllib_mappg.evaluation import evaluate_checkpoint

    rows: List[Dict[str, Any]] = []
    for trial in trials:
        points = checkpoint_steps(trial)
        for budget in args.at:
            if not points:
                print(f"{trial}: no checkpoint with a manifest", file=sys.stderr)
                break
            steps, it, ck = min(points, key=lambda pt: abs(pt[0] - budget))
            scores = {mode: evaluate_checkpoint(ck, episodes=args.episodes, explore=mode == "sampled",
                                                seed=args.seed)
                      for mode in ("greedy", "sampled")}
            label = trial.name if (trial / "progress.csv.gz").is_file() else trial.parent.name
            rows.append({"trial": label, "budget": budget, "env_steps": steps,
                         "checkpoint": os.path.relpath(ck), "training": training_return(trial, it),
                         **{m: {"mean": s["team_return"]["mean"], "returns": s["returns"],
                                "lengths": s["lengths"]} for m, s in scores.items()}})
            r = rows[-1]
            print(f"{r['trial']:>16} {steps:>9} | training {r['training']:8.1f} | greedy "
                  f"{r['greedy']['mean']:8.1f} (lengths {min(r['greedy']['lengths'])}-"
                  f"{max(r['greedy']['lengths'])}) | sampled {r['sampled']['mean']:8.1f} (lengths "
                  f"{min(r['sampled']['lengths'])}-{max(r['sampled']['lengths'])})", flush=True)
    write_outputs(args, rows)
    return 0


def write_outputs(args: argparse.Namespace, rows: List[Dict[str, Any]]) -> None:
    if args.json:
        Path(args.json).write_text(json.dumps({"episodes": args.episodes, "seed": args.seed,
                                               "rows": rows}, indent=1))
    if args.markdown:
        lines = ["| trial | env steps | training (last 10 iterations) | greedy | greedy lengths | "
                 "sampled | sampled lengths |", "|---|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            lines.append(
                f"| {r['trial']} | {r['env_steps']:,} | {r['training']:,.1f} | {r['greedy']['mean']:,.1f} | "
                f"{min(r['greedy']['lengths'])}-{max(r['greedy']['lengths'])} | {r['sampled']['mean']:,.1f} | "
                f"{min(r['sampled']['lengths'])}-{max(r['sampled']['lengths'])} |")
        Path(args.markdown).write_text("\n".join(lines) + "\n")

if __name__ == "__main__":
    sys.exit(main())
