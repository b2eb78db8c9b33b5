"""MAPPO on Spread-3 without the time feature in the state (time_in_state false; the
recurrent critic keeps its GRU), against the recurrent-critic study's MAPPO, same seeds.

Usage (repository root): python analysis/parity_notime_summary.py
Reads results/parity/notime/s<seed>/**/result.json and the study's trials of the same
seeds; prints the 9-iteration means around 100k..1M and each seed's last-10 score.
"""

import glob
import os
import statistics
from pathlib import Path

from scipy import stats as sps

from rllib_mappg.experiments.report import collect, read_trial
from rllib_mappg.experiments.stats import last_k_mean, window_mean

ROOT = Path(__file__).resolve().parents[1]
POINTS = (100_000, 250_000, 500_000, 750_000, 1_000_000)


def main():
    runs = {}
    for d in sorted(glob.glob(str(ROOT / "results/parity/notime/s*"))):
        trials = [Path(p).parent for p in glob.glob(os.path.join(d, "**", "result.json"), recursive=True)]
        if trials:
            seed, hist = read_trial(trials[0], metric="train")
            runs[seed] = hist
    study = next(iter(collect(ROOT / "results/parity/study_rcritic", metric="train").values()))
    base = {s: h for s, h in study["spread_3"]["MAPPO"].items() if s in runs}
    for name, group in (("no time feature", runs), ("study (time_in_state)", base)):
        pts = " / ".join(f"{statistics.mean(window_mean(*h, p) for h in group.values()):.1f}" for p in POINTS)
        done = {s: h for s, h in group.items() if h[0][-1] >= 0.99e6}
        scores = {s: round(last_k_mean(h[1]), 1) for s, h in sorted(done.items())}
        mean = statistics.mean(scores.values()) if scores else float("nan")
        print(f"{name}: seeds {sorted(group)}; at 100k..1M {pts}; last 10 at 1M {scores} mean {mean:.1f}")
    a = [last_k_mean(h[1]) for s, h in sorted(runs.items()) if h[0][-1] >= 0.99e6]
    b = [last_k_mean(base[s][1]) for s, h in sorted(runs.items()) if h[0][-1] >= 0.99e6]
    if len(a) >= 2:
        print(f"Welch p = {sps.ttest_ind(a, b, equal_var=False).pvalue:.2f}")


if __name__ == "__main__":
    main()
