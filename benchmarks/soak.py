"""Soak test: does a long MAPPG run keep its memory flat?

Trains MAPPG on Spread-3 with the tuned example's settings (remote env runners, the
aux phase every ``aux_interval`` iterations) for a given wall time, and every
``--interval-s`` seconds prints the resident memory (VmRSS, from /proc) of the driver,
which hosts the learner, and of each env runner. At the end it prints, per process,
the growth from the first sample after ``--warmup-min`` minutes to the last one; the
target is under 5%. Linux only (reads /proc).

    python benchmarks/soak.py                      # 30 minutes
    python benchmarks/soak.py --minutes 12 --warmup-min 2 --json soak.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Dict, List

from rllib_mappg.experiment_files import load_experiment_file

TUNED = Path(__file__).resolve().parents[1] / "tuned_examples" / "mappg_spread.yaml"


def rss_mib(pid: int) -> float:
    """Resident set size of a process in MiB (0.0 if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="Wall time to train (30)")
    parser.add_argument("--warmup-min", type=float, default=5.0,
                        help="Growth is measured from the first sample after this (5)")
    parser.add_argument("--interval-s", type=float, default=60.0, help="Sampling period (60)")
    parser.add_argument("--json", type=Path, default=None, help="Also write every sample here")
    args = parser.parse_args()

    import ray

    from rllib_mappg import MAPPGConfig

    (experiment,) = load_experiment_file(TUNED).values()
    config = MAPPGConfig().update_from_dict(experiment["config"]).environment(experiment["env"])
    ray.init(address="local", include_dashboard=False, log_to_driver=False)
    algo = config.build_algo()
    runner_pids = algo.env_runner_group.foreach_env_runner(
        lambda runner: os.getpid(), local_env_runner=False)
    pids = {"driver (learner)": os.getpid(),
            **{f"env runner {i + 1}": pid for i, pid in enumerate(runner_pids)}}
    samples: List[Dict[str, float]] = []
    start = time.time()
    next_sample = start
    iterations = 0
    print("| minute | iterations | env steps | " + " | ".join(f"{n} MiB" for n in pids) + " |")
    print("|---:|---:|---:|" + "---:|" * len(pids))
    try:
        while True:
            now = time.time()
            if now >= next_sample:
                row = {"minute": (now - start) / 60.0, "iterations": iterations,
                       "env_steps": float(algo.metrics.peek(
                           ("env_runners", "num_env_steps_sampled_lifetime"), default=0)),
                       **{name: rss_mib(pid) for name, pid in pids.items()}}
                samples.append(row)
                print(f"| {row['minute']:.1f} | {iterations} | {row['env_steps']:.0f} | "
                      + " | ".join(f"{row[n]:.0f}" for n in pids) + " |", flush=True)
                next_sample += args.interval_s
                if now - start >= args.minutes * 60.0:
                    break
            algo.train()
            iterations += 1
    finally:
        algo.stop()
        ray.shutdown()

    after = [s for s in samples if s["minute"] >= args.warmup_min]
    growth = {}
    if len(after) >= 2:
        for name in pids:
            first, last = after[0][name], after[-1][name]
            growth[name] = 100.0 * (last - first) / first if first else float("nan")
        print(f"\nGrowth from minute {after[0]['minute']:.1f} to {after[-1]['minute']:.1f}:")
        for name, pct in growth.items():
            verdict = "ok" if pct < 5.0 else "OVER 5%"
            print(f"  {name}: {pct:+.1f}% ({verdict})")
    else:
        print("\nToo few samples after the warm-up to measure growth; run longer.")
    if args.json:
        args.json.write_text(json.dumps({
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
            "minutes": args.minutes, "warmup_min": args.warmup_min,
            "samples": samples, "growth_pct": growth}, indent=2))


if __name__ == "__main__":
    main()
