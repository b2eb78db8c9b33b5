"""Learning curves of this package's algorithms beside a peer's MAPPO (default: Spread-3
beside the official MAPPO code).

Reads the training team return (``env_runners/team_episode_return_mean``, the
convention of the official code's logged "average episode rewards") of every trial
under ``<results>/<study>/spread_3/<algo>/`` written by ``rllib reproduce --profile
parity`` and plots the mean over seeds (band: min to max) with the official MAPPO
points measured on the same machine (docs/results.md), then prints the table of
means at those points.

    python benchmarks/parity_figure.py results/parity --out results/parity/spread3_vs_official.png

``--take MAPPG=results/parity/study_aux2`` draws that algorithm's curve from another
results root (a later study of one algorithm beside the first root's others).
``--official-csv results/parity/official_log1/spread3_team_return_by_update.csv`` (written
by ``analysis/official_scores.py``) draws the official code's every-update curve
(mean over its seeds, band: min to max) and tables its 9-update means instead of the
single logged updates below. ``--task walker2d_2x3 --peer-label "HARL MAPPO"
--official-csv results/mamujoco/harl_here/walker2d_team_return_by_update.csv`` does the
same for another task and peer (the CSV is then required: the points above are
Spread-3's).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from rllib_mappg.experiments.report import collect
from rllib_mappg.experiments.stats import align, format_cell, window_mean

#: Official MAPPO (marlbenchmark/on-policy, train_mpe_spread.sh settings, unpatched),
#: measured on a 2-core machine: env steps -> (seed 1, seed 2) logged team return.
OFFICIAL = {
    3_200: (-216.6, -215.4),
    100_000: (-176.9, -176.2),
    250_000: (-161.1, -158.0),
    500_000: (-147.2, -146.0),
    750_000: (-137.6, -139.6),
    1_000_000: (-132.6, -130.6),
}


def official_curves(path: Path):
    """(env steps, [seeds x updates] team returns) from official_scores.py's CSV."""
    with path.open(newline="") as f:
        rows = [r for r in csv.reader(f)]
    body = [r for r in rows[1:] if all(v != "" for v in r)]
    steps = np.array([int(r[0]) for r in body])
    return steps, np.array([[float(v) for v in r[1:]] for r in body]).T


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def task_cells(root: Path, study: str, task: str = "spread_3"):
    """algorithm -> seed -> (env steps, training team returns) of ``task`` under ``root``."""
    return collect(root, metric="train", finished_only=True)[study][task]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--study", default="parity_mpe")
    parser.add_argument("--task", default="spread_3")
    parser.add_argument("--peer-label", default="official MAPPO")
    parser.add_argument("--at", type=int, nargs="*", default=None,
                        help="env steps of the table's rows (default: the official Spread-3 points)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--previous", type=Path, default=None,
                        help="Another results root whose MAPPO curve is drawn dashed "
                             "(e.g. the study of an earlier default)")
    parser.add_argument("--previous-label", default="MAPPO, previous default")
    parser.add_argument("--label", default="{algo}, this package",
                        help="Legend of the results root's curves; {algo} is the algorithm "
                             "(e.g. \"{algo}, shared actor\" where --previous is also ours)")
    parser.add_argument("--take", action="append", default=[], metavar="ALGO=ROOT",
                        help="Draw ALGO from the results root ROOT instead (repeatable)")
    parser.add_argument("--official-csv", type=Path, default=None,
                        help="The official code's per-update returns (official_scores.py --csv)")
    args = parser.parse_args()
    if args.task != "spread_3" and args.official_csv is None:
        parser.error(f"--task {args.task} needs --official-csv (the built-in points are Spread-3's)")
    points = args.at or list(OFFICIAL)
    cells = task_cells(args.results, args.study, args.task)
    for spec in args.take:
        algo, _, root = spec.partition("=")
        if not root:
            parser.error(f"--take wants ALGO=ROOT, got {spec!r}")
        cells[algo] = task_cells(Path(root), args.study, args.task)[algo]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    peer = args.peer_label
    official = {p: float(np.mean(v)) for p, v in OFFICIAL.items()}
    official_label = f"{peer} (2 seeds)"
    if args.official_csv is not None:
        o_steps, o_curves = official_curves(args.official_csv)
        o_mean = o_curves.mean(axis=0)
        ax.plot(o_steps, o_mean, color="black", lw=1,
                label=f"{peer}, every update (n={o_curves.shape[0]})")
        ax.fill_between(o_steps, o_curves.min(axis=0), o_curves.max(axis=0), color="black", alpha=0.1)
        official = {point: window_mean(o_steps, o_mean, point) for point in points}
        official_label = f"{peer} ({_seeds(o_curves.shape[0])}, 9 updates)"
    print(f"| env steps | {official_label} | "
          + " | ".join(f"{a} ({_seeds(len(c))})" for a, c in cells.items()) + " |")
    print("|---:|---:|" + "---:|" * len(cells))
    table = {}
    for algo, seeds in cells.items():
        steps, curves = align([h for _, h in sorted(seeds.items())])
        mean = curves.mean(axis=0)
        ax.plot(steps, mean, label=f"{args.label.format(algo=algo)} (n={curves.shape[0]})")
        ax.fill_between(steps, curves.min(axis=0), curves.max(axis=0), alpha=0.2)
        for point in points:
            table.setdefault(point, {})[algo] = window_mean(steps, mean, point)
    if args.previous is not None:
        prev = task_cells(args.previous, args.study, args.task)["MAPPO"]
        steps, curves = align([h for _, h in sorted(prev.items())])
        ax.plot(steps, curves.mean(axis=0), "--", color="grey",
                label=f"{args.previous_label} (n={curves.shape[0]})")
    xs = points
    if args.official_csv is None:
        ax.plot(xs, [official[p] for p in xs], "ko", label=f"{peer} (mean of 2 seeds)")
    # The first built-in point is a single update: plotted only.
    for point in (xs[1:] if args.at is None else xs):
        # "-": a run that stopped before this point (window_mean's NaN).
        row = " | ".join(format_cell(table[point].get(a, float("nan"))) for a in cells)
        print(f"| {point:,} | {official[point]:.1f} | {row} |")
    ax.set_xlabel("env steps")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    ax.set_ylabel(f"training team return ({args.task})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = args.out or args.results / ("spread3_vs_official.png" if args.task == "spread_3"
                                      else f"{args.task}_vs_peer.png")
    fig.savefig(out, dpi=110)
    print(f"Figure: {out}")


if __name__ == "__main__":
    main()
