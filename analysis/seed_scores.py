"""Per-seed scores (mean of each seed's last 10 training iterations) of `rllib reproduce`
studies, the 9-iteration means around given env steps, and Welch's test between two.

Usage (repository root):
    python analysis/seed_scores.py results/parity/study_sepadam:MAPPG results/parity/study_rcritic:MAPPO
    python analysis/seed_scores.py --at 100000 250000 500000 \
        results/maddpg/walker_parity:MADDPG:walker2d_2x3 results/parity/study:MAPPO:walker2d_2x3
    python analysis/seed_scores.py --csv results/parity/aux2/spread3_team_return_by_iteration.csv \
        results/parity/study_aux2:MAPPG
Each argument is <study root>:<algorithm>[:<task>] (task default spread_3); finished
trials only. --csv FILE (first, before --at) also writes the first study's
per-iteration team returns (env steps, one column per seed; the seeds must have sampled
the same env steps per iteration, as with MPE's fixed batch). With --at, each study's
scores are its means around the last of those points (for runs longer than the
comparison).
"""

import math
import statistics
import sys
from pathlib import Path

from scipy import stats as sps

from rllib_mappg.experiments.report import collect
from rllib_mappg.experiments.stats import format_mean_std, last_k_mean, window_mean


def histories_of(spec: str):
    """seed -> (env steps, team returns) of <study root>:<algorithm>[:<task>]."""
    parts = spec.split(":")
    if len(parts) not in (2, 3) or not all(parts):
        raise SystemExit(f"{spec!r}: expected <study root>:<algorithm>[:<task>], "
                         "e.g. results/parity/study:MAPPO:spread_3")
    root, algo = parts[:2]
    task = parts[2] if len(parts) == 3 else "spread_3"
    if not Path(root).is_dir():
        raise SystemExit(f"{spec!r}: no folder {root!r} (a study's --storage-path or a report folder)")
    # A study root can hold several studies (e.g. parity_mpe and parity_mamujoco).
    studies = collect(Path(root), metric="train", finished_only=True).values()
    for tasks in studies:
        if algo in tasks.get(task, {}):
            return tasks[task][algo]
    found = {(t, a) for tasks in studies for t, algos in tasks.items() for a in algos}
    raise SystemExit(f"{spec!r}: no finished {algo} trials on {task!r} under {root}; it holds "
                     + (", ".join(f"{a}:{t}" for t, a in sorted(found)) or "no finished trials"))


def scores(spec: str, at=None):
    histories = histories_of(spec)
    if at:
        means = {p: {seed: window_mean(*h, p) for seed, h in sorted(histories.items())} for p in at}
        for seed, (steps, _) in sorted(histories.items()):
            short = [p for p in at if math.isnan(means[p][seed])]
            if short:
                raise SystemExit(f"{spec}: seed {seed} ends at {steps[-1]:,.0f} env steps, before "
                                 f"--at {max(short)}; ask only for points its runs reach")
        for p, by_seed in means.items():
            vals = list(by_seed.values())
            print(f"{spec} around {p}: {statistics.mean(vals):.1f} ({', '.join(f'{v:.1f}' for v in vals)})")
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
    at = None
    if argv and argv[0] == "--csv":
        write_csv(argv[1], argv[2])
        argv = argv[2:]
    if argv and argv[0] == "--at":
        argv = argv[1:]
        at = []
        while argv and argv[0].isdigit():
            at.append(int(argv.pop(0)))
    groups = [(spec, scores(spec, at)) for spec in argv]
    for spec, s in groups:
        vals = list(s.values())
        per_seed = ", ".join(f"seed {k}: {v:.1f}" for k, v in s.items())
        print(f"{spec}: {format_mean_std(vals)} (n={len(vals)}; {per_seed})")
    if len(groups) == 2 and min(len(s) for _, s in groups) > 1:
        a, b = (list(s.values()) for _, s in groups)
        print(f"Welch p = {sps.ttest_ind(a, b, equal_var=False).pvalue:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
