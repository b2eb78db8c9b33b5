r"""Per-seed scores (mean of each seed's last 10 training iterations, or greedy evaluations)
of `rllib reproduce` studies, means around given env steps, and Welch's test between two.

Usage (repository root):
    python analysis/seed_scores.py results/parity/study_sepadam:MAPPG results/parity/study_rcritic:MAPPO
    python analysis/seed_scores.py --at 100000 250000 500000 \
        results/maddpg/walker_parity:MADDPG:walker2d_2x3 results/parity/study:MAPPO:walker2d_2x3
    python analysis/seed_scores.py --csv results/parity/aux2/spread3_team_return_by_iteration.csv \
        results/parity/study_aux2:MAPPG
    python analysis/seed_scores.py --metric eval --window 10 --at 2000000 end \
        results/table1/eval:MAPPO:spread_8 results/table1/eval:MAPPG:spread_8
Each argument is <study root>:<algorithm>[:<task>] (task default spread_3); finished
trials only. A study root is a `--storage-path` or an earlier `rllib report` output.
Options, before the studies and in this order:
  --csv FILE     also write the first study's per-iteration team returns (env steps, one
                 column per seed; the seeds must have sampled the same env steps per
                 iteration, as with MPE's fixed batch)
  --metric M     train (default: training team return) or eval (greedy evaluations)
  --window N     iterations (or evaluations) in each --at mean, default 9; an even N
                 takes N+1 around a point
  --at P ...     means around these env steps; `end` is the last N. Each study's scores
                 are then its means at the last point (for runs longer than the
                 comparison), and the change from the first point to the last is printed.
"""

import math
import statistics
import sys
from pathlib import Path

from scipy import stats as sps

from rllib_mappg.experiments.report import collect
from rllib_mappg.experiments.stats import format_mean_std, last_k_mean, window_mean


def histories_of(spec: str, metric: str = "train"):
    """seed -> (env steps, team returns or greedy evaluations) of
    <study root>:<algorithm>[:<task>]."""
    parts = spec.split(":")
    if len(parts) not in (2, 3) or not all(parts):
        raise SystemExit(f"{spec!r}: expected <study root>:<algorithm>[:<task>], "
                         "e.g. results/parity/study:MAPPO:spread_3")
    root, algo = parts[:2]
    task = parts[2] if len(parts) == 3 else "spread_3"
    if not Path(root).is_dir():
        raise SystemExit(f"{spec!r}: no folder {root!r} (a study's --storage-path or a report folder)")
    # A study root can hold several studies (e.g. parity_mpe and parity_mamujoco).
    studies = collect(Path(root), metric=metric, finished_only=True).values()
    for tasks in studies:
        if algo in tasks.get(task, {}):
            return tasks[task][algo]
    found = {(t, a) for tasks in studies for t, algos in tasks.items() for a in algos}
    raise SystemExit(f"{spec!r}: no finished {algo} trials on {task!r} under {root}; it holds "
                     + (", ".join(f"{a}:{t}" for t, a in sorted(found)) or "no finished trials"))


def point_mean(steps, values, point, window: int) -> float:
    """Mean of ``window`` iterations around ``point`` env steps, or of the last ``window``
    where ``point`` is "end"."""
    if point == "end":
        return last_k_mean(values, window)
    return window_mean(steps, values, point, k=window // 2)


def scores(spec: str, at=None, metric: str = "train", window: int = 9, changes=None):
    """seed -> score of one study: its last 10 iterations, or with ``at`` its means at
    the last point; each seed's change from the first point to the last goes into
    ``changes`` (a dict) where given."""
    histories = histories_of(spec, metric)
    if at:
        means = {p: {seed: point_mean(*h, p, window) for seed, h in sorted(histories.items())}
                 for p in at}
        for seed, (steps, _) in sorted(histories.items()):
            short = [p for p in at if math.isnan(means[p][seed])]
            if short:
                raise SystemExit(f"{spec}: seed {seed} ends at {steps[-1]:,.0f} env steps, before "
                                 f"--at {max(short)}; ask only for points its runs reach")
        for p, by_seed in means.items():
            vals = list(by_seed.values())
            where = f"last {window}" if p == "end" else f"around {p}"
            print(f"{spec} {where}: {statistics.mean(vals):.1f} ({', '.join(f'{v:.1f}' for v in vals)})")
        if len(at) > 1:
            change = {seed: means[at[-1]][seed] - means[at[0]][seed] for seed in histories}
            print(f"{spec} change {at[0]} -> {at[-1]}: {statistics.mean(change.values()):+.1f} "
                  f"({', '.join(f'{v:+.1f}' for v in change.values())})")
            if changes is not None:
                changes.update(change)
        return means[at[-1]]
    return {seed: last_k_mean(h[1]) for seed, h in sorted(histories.items())}


def write_csv(path: str, spec: str) -> None:
    histories = histories_of(spec)
    seeds = sorted(histories)
    steps = histories[seeds[0]][0]
    for s in seeds[1:]:
        n = min(len(steps), len(histories[s][0]))
        if list(histories[s][0][:n]) != list(steps[:n]):
            raise SystemExit(f"--csv: seed {s} sampled other env steps per iteration than seed "
                             f"{seeds[0]} (one shared env-step column cannot hold them)")
    rows = zip(histories[seeds[0]][0], *(histories[s][1] for s in seeds))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        f.write(",".join(["env_steps"] + [f"seed_{s}" for s in seeds]) + "\n")
        f.writelines(",".join(str(v) for v in row) + "\n" for row in rows)


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    at, metric, window = None, "train", 9
    if argv and argv[0] == "--csv":
        write_csv(argv[1], argv[2])
        argv = argv[2:]
    if argv and argv[0] == "--metric":
        metric = argv[1] if len(argv) > 1 else ""
        if metric not in ("train", "eval"):
            raise SystemExit(f"--metric {metric!r}: use train (training team return) or eval "
                             "(greedy evaluations)")
        argv = argv[2:]
    if argv and argv[0] == "--window":
        if len(argv) < 2 or not argv[1].isdigit() or int(argv[1]) < 1:
            raise SystemExit(f"--window {argv[1] if len(argv) > 1 else ''!r}: give a whole "
                             "number of iterations >= 1, e.g. --window 31")
        window = int(argv[1])
        argv = argv[2:]
    if argv and argv[0] == "--at":
        argv = argv[1:]
        at = []
        while argv and (argv[0].isdigit() or argv[0] == "end"):
            p = argv.pop(0)
            at.append(p if p == "end" else int(p))
    changes = [{} for _ in argv]
    groups = [(spec, scores(spec, at, metric, window, c)) for spec, c in zip(argv, changes)]
    for spec, s in groups:
        vals = list(s.values())
        per_seed = ", ".join(f"seed {k}: {v:.1f}" for k, v in s.items())
        print(f"{spec}: {format_mean_std(vals)} (n={len(vals)}; {per_seed})")
    if len(groups) == 2 and min(len(s) for _, s in groups) > 1:
        a, b = (list(s.values()) for _, s in groups)
        print(f"Welch p = {sps.ttest_ind(a, b, equal_var=False).pvalue:.2f}")
        if all(len(c) > 1 for c in changes):
            a, b = (list(c.values()) for c in changes)
            print(f"Welch p on the change = {sps.ttest_ind(a, b, equal_var=False).pvalue:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
