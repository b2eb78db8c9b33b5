"""Where does an actor's entropy move: across aux phases or across plain policy iterations?

Usage (repository root):
    python analysis/entropy_by_phase.py <trial folder or study root> ...
e.g. python analysis/entropy_by_phase.py <worktree>/results/table2_mappg_s2 <worktree>/results/fig2

For every trial under the folders that logs `mappg/aux_phase_ran` (MAPPG and its
ablations; MAPPO trials, which never run one, are listed with their total change only),
and for each actor, from progress.csv: the change of the logged policy entropy
(`learners/<actor>/entropy`, nats, measured over each iteration's policy phase) from one
iteration to the next, split into the steps that span an aux phase (the aux phase ran at
the first of the two) and the others. Each group's mean change per iteration and its
sum, and Welch's test between the groups: an aux phase that moves the entropy shows as a
mean after-aux step unlike the others.
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path
from typing import Dict, List, Tuple

from scipy import stats as sps

AUX = "mappg/aux_phase_ran"


def entropy_columns(header: List[str]) -> List[str]:
    return [c for c in header if c.startswith("learners/") and c.endswith("/entropy")]


def steps(progress: Path) -> Tuple[Dict[str, Tuple[List[float], List[float]]], bool]:
    """{actor: (changes across aux phases, other changes)}, and whether any aux phase ran."""
    with open(progress, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}, False
    # MAPPO runs as MAPPG with the aux phase off: the column is there, never set.
    aux = [r.get(AUX) not in (None, "", "0", "0.0", "False") for r in rows]
    has_aux = any(aux)
    out = {}
    for col in entropy_columns(list(rows[0])):
        e = [float(r[col]) if r[col] else float("nan") for r in rows]
        across, other = [], []
        for i in range(len(e) - 1):
            d = e[i + 1] - e[i]
            if d == d:  # both iterations logged an entropy
                (across if aux[i] else other).append(d)
        out[col.split("/")[1]] = (across, other)
    return out, has_aux


def describe(values: List[float]) -> str:
    if not values:
        return "n=0"
    return f"n={len(values)} mean {statistics.mean(values):+.5f} sum {sum(values):+.3f}"


def main(argv: List[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    for arg in argv:
        root = Path(arg)
        if not root.is_dir():
            raise SystemExit(f"{arg}: no such folder (give a trial folder or a study's "
                             "--storage-path)")
        files = sorted(root.rglob("progress.csv"))
        if not files:
            raise SystemExit(f"{arg}: no progress.csv under it (no trial has logged yet)")
        for progress in files:
            by_actor, has_aux = steps(progress)
            if not by_actor:
                continue  # no policy entropy logged: not an on-policy trial (e.g. MADDPG)
            name = progress.parent.relative_to(root) if progress.parent != root else root
            for actor, (across, other) in by_actor.items():
                line = f"{name} {actor}: "
                if not has_aux:
                    print(line + f"no aux phase; change per iteration {describe(other)}")
                    continue
                line += f"across an aux phase {describe(across)}; other {describe(other)}"
                if len(across) > 1 and len(other) > 1:
                    line += f"; Welch p = {sps.ttest_ind(across, other, equal_var=False).pvalue:.2f}"
                print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
