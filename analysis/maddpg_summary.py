"""Per-iteration CSV and summary of the MADDPG Spread-3 300k runs (results/maddpg/spread3_300k_s*).

Usage: python analysis/maddpg_summary.py   (from the repository root)
Writes results/maddpg/spread3_300k_s<seed>.csv for every run directory it finds and
prints first/last-10 means and the 9-iteration means around 100k..300k env steps.
"""

import csv
import glob
import json
import os
import statistics

from rllib_mappg.experiments.stats import window_mean

# The data: results/maddpg/ of the repository.
HERE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "maddpg")
POINTS = (100_000, 150_000, 200_000, 250_000, 300_000)


def rows_of(run_dir):
    (result,) = glob.glob(os.path.join(run_dir, "*", "*", "result.json"))
    rows = []
    prev = 0.0
    with open(result) as f:
        for line in f:
            r = json.loads(line)
            m, er = r["maddpg"], r["env_runners"]
            lrn = r["learners"]["shared_critic"]
            rows.append({
                "training_iteration": r["training_iteration"],
                "env_steps": float(er["num_env_steps_sampled_lifetime"]),
                "team_return": round(er.get("team_episode_return_mean", float("nan")), 3),
                "updates_per_s": round(m["updates"] / m["update_time_s"], 2) if m["update_time_s"] else 0.0,
                "env_steps_per_s": round((er["num_env_steps_sampled_lifetime"] - prev) / r["time_this_iter_s"], 1),
                "critic_loss": round(lrn.get("critic_loss", float("nan")), 4),
                "actor_loss": round(lrn.get("actor_loss", float("nan")), 4),
            })
            prev = er["num_env_steps_sampled_lifetime"]
    return rows


def main():
    summary = {}
    for run_dir in sorted(glob.glob(os.path.join(HERE, "spread3_300k_s*"))):
        if not os.path.isdir(run_dir):
            continue
        seed = run_dir.rsplit("_s", 1)[1]
        rows = rows_of(run_dir)
        out = os.path.join(HERE, f"spread3_300k_s{seed}.csv")
        with open(out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        rets = [r["team_return"] for r in rows]
        steps = [r["env_steps"] for r in rows]
        summary[seed] = {
            "iterations": len(rows),
            "first10": statistics.mean(rets[:10]),
            "last10": statistics.mean(rets[-10:]),
            "points": {p: window_mean(steps, rets, p) for p in POINTS},
            "median_updates_per_s": statistics.median(r["updates_per_s"] for r in rows[1:]),
        }
    for seed, s in summary.items():
        pts = " / ".join(f"{v:.1f}" for v in s["points"].values())
        print(f"seed {seed}: {s['iterations']} iterations, first 10 {s['first10']:.1f}, last 10 "
              f"{s['last10']:.1f} (+{s['last10'] - s['first10']:.1f}); at 100k..300k: {pts}; "
              f"updates/s {s['median_updates_per_s']:.1f}")
    if len(summary) > 1:
        last = [s["last10"] for s in summary.values()]
        first = [s["first10"] for s in summary.values()]
        print(f"over {len(last)} seeds: first 10 {statistics.mean(first):.1f}, last 10 "
              f"{statistics.mean(last):.1f} +- {statistics.stdev(last):.1f}")
        for p in POINTS:
            vals = [s["points"][p] for s in summary.values()]
            print(f"  {p:>7}: {statistics.mean(vals):.1f} +- {statistics.stdev(vals):.1f}")


if __name__ == "__main__":
    main()
