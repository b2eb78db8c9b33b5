"""Rewrites a report's greedy-evaluation histories CSV without RLlib's repeated rows.

RLlib's result of the iteration after an evaluation repeats that evaluation's metrics,
and reports written before the reader skipped such repeats hold every evaluation
twice: the second copy one iteration later, with the same value. Their "last 10
evaluations" were the last 5. The trial folders of some of those runs are gone, so
the histories CSV is the record to fix: a point of a (task, algo, seed) whose value
equals the point before it is that copy (two greedy evaluations of different weights
never average to the same float over their episodes).

Usage (repository root), then `rllib report` on the folder to rebuild its tables:
    python analysis/drop_repeated_evaluations.py results/table1/eval/table1_eval_histories.csv
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import List


def drop_repeats(rows: List[dict]) -> List[dict]:
    """``rows`` (task, algo, seed, env_steps, value) without each point whose value
    repeats the previous point of the same (task, algo, seed); order kept."""
    kept, last = [], {}
    for row in rows:
        key = (row["task"], row["algo"], row["seed"])
        if last.get(key) != row["value"]:
            kept.append(row)
        last[key] = row["value"]
    return kept


def main(paths: List[str]) -> int:
    for name in paths:
        path = Path(name)
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames, list(reader)
        if fields is None or "value" not in fields or "seed" not in fields:
            print(f"{path}: not a report's histories CSV (no seed/value columns)", file=sys.stderr)
            return 2
        kept = drop_repeats(rows)
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(kept)
        print(f"{path}: {len(rows) - len(kept)} of {len(rows)} points were repeats; dropped")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
