"""The Spread-3 MAPPO parity run (seed 1, mpe2 backend) against the same run with the
numpy MPE backend: per-iteration team return and sampling time.

Usage (repository root): python analysis/numpy_mpe_compare.py
Reads results/parity/study_rcritic/.../MAPPO/*seed=1_*/result.json (mpe2) and
results/parity/numpy_mpe_s1/**/result.json (numpy); writes
results/numpy_mpe/team_return_by_iteration.csv and prints the summary.
"""

import csv
import glob
import json
import os
import statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPE2 = glob.glob(os.path.join(ROOT, "results/parity/study_rcritic/parity_mpe/spread_3/MAPPO/*seed=1_*/result.json"))
NUMPY = glob.glob(os.path.join(ROOT, "results/parity/numpy_mpe_s1/**/result.json"), recursive=True)


def load(path):
    rows = []
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            rows.append({
                "iteration": r["training_iteration"],
                "env_steps": r["env_runners"]["num_env_steps_sampled_lifetime"],
                "team_return": r["env_runners"].get("team_episode_return_mean"),
                "sample_s": r["mappg"]["sample_time_s"],
                "policy_s": r["mappg"]["policy_phase_time_s"],
            })
    return rows


def main():
    (mpe2_path,), (numpy_path,) = MPE2, NUMPY
    a, b = load(mpe2_path), load(numpy_path)
    n = min(len(a), len(b))
    out = os.path.join(ROOT, "results", "numpy_mpe", "team_return_by_iteration.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "env_steps", "team_return_mpe2", "team_return_numpy",
                    "sample_s_mpe2", "sample_s_numpy"])
        for x, y in zip(a[:n], b[:n]):
            w.writerow([x["iteration"], x["env_steps"], x["team_return"], y["team_return"],
                        round(x["sample_s"], 3), round(y["sample_s"], 3)])
    diffs = [abs(x["team_return"] - y["team_return"]) for x, y in zip(a[:n], b[:n])]
    same = sum(d == 0.0 for d in diffs)
    first_diff = next((i + 1 for i, d in enumerate(diffs) if d != 0.0), None)
    print(f"{n} iterations compared ({a[n - 1]['env_steps']} env steps); identical team return in {same}; "
          f"first difference at iteration {first_diff}; max |diff| {max(diffs):.3g}")
    print(f"last 10 iterations: mpe2 {statistics.mean(x['team_return'] for x in a[n - 10:n]):.2f}, "
          f"numpy {statistics.mean(y['team_return'] for y in b[n - 10:n]):.2f}")
    for key in ("sample_s", "policy_s"):
        ma = statistics.median(x[key] for x in a[1:n])
        mb = statistics.median(y[key] for y in b[1:n])
        print(f"median {key}: mpe2 {ma:.2f} s, numpy {mb:.2f} s ({ma / mb:.1f}x)")


if __name__ == "__main__":
    main()
