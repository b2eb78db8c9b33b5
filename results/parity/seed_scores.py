"""Per-seed scores (mean of each seed's last 10 training iterations) of Spread-3 studies,
and Welch's test between two of them.

Usage (repository root):
    python results/parity/seed_scores.py results/parity/study_sepadam:MAPPG results/parity/study_rcritic:MAPPO
Each argument is <study root>:<algorithm>; finished trials only.
"""

import statistics
import sys
from pathlib import Path

from scipy import stats as sps

from rllib_mappg.experiments.report import collect
from rllib_mappg.experiments.stats import last_k_mean


def scores(spec: str):
    root, algo = spec.rsplit(":", 1)
    tasks = collect(Path(root), metric="train", finished_only=True)
    histories = next(iter(tasks.values()))["spread_3"][algo]
    return {seed: last_k_mean(h[1]) for seed, h in sorted(histories.items())}


def main(argv):
    groups = [(spec, scores(spec)) for spec in argv]
    for spec, s in groups:
        vals = list(s.values())
        sd = statistics.stdev(vals) if len(vals) > 1 else float("nan")
        per_seed = ", ".join(f"seed {k}: {v:.1f}" for k, v in s.items())
        print(f"{spec}: {statistics.mean(vals):.1f} +- {sd:.1f} (n={len(vals)}; {per_seed})")
    if len(groups) == 2:
        a, b = (list(s.values()) for _, s in groups)
        print(f"Welch p = {sps.ttest_ind(a, b, equal_var=False).pvalue:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
