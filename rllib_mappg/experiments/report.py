"""Tables and figures from saved evaluation histories, without re-running anything.

Reads ``<root>/<study>/<task>/<algo>/<trial>/{params.json,result.json}`` and writes,
per study: ``<study>_table.md`` / ``.csv`` (mean and std over seeds of the last 10
evaluations; best in bold, ``*`` where Welch's t-test at 5% cannot tell it from the
best) and ``<study>_curves.png`` (mean with a 95% confidence band per task, env steps
on the x axis), plus ``report.md`` tying them together.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from rllib_mappg.callbacks import TEAM_RETURN_KEY
from rllib_mappg.experiments.spec import ALGOS, TASKS
from rllib_mappg.experiments.stats import LAST_K, align, compare, confidence_band, last_k_mean

History = Tuple[List[float], List[float]]  # (env steps, team returns)

#: Report metric -> (where in a result dict, what the tables and axes call it).
METRICS = {
    "eval": (("evaluation", "env_runners", TEAM_RETURN_KEY), "greedy team return",
             "greedy evaluations"),
    "train": (("env_runners", TEAM_RETURN_KEY), "training team return",
              "training iterations"),
}


def _lookup(result: dict, path) -> Optional[float]:
    for key in path:
        if not isinstance(result, dict) or key not in result:
            return None
        result = result[key]
    return result


def read_trial(trial_dir: Path, metric: str = "eval") -> Optional[Tuple[int, History]]:
    """(seed, history of ``metric``) of one Tune trial directory, or None if it has none.

    ``metric``: "eval" (greedy evaluation team return) or "train" (the team return of
    the training iterations' episodes, as the official MAPPO code logs it).
    """
    result_file = trial_dir / "result.json"
    if not result_file.is_file():
        return None
    params_file = trial_dir / "params.json"
    seed = json.loads(params_file.read_text()).get("seed", 0) if params_file.is_file() else 0
    # A trial restored from a checkpoint may log an iteration twice (the one it
    # reached before the interruption and its rerun): the later record wins.
    by_iteration: Dict[int, Tuple[float, float]] = {}
    for n, line in enumerate(result_file.read_text().splitlines()):
        if not line.strip():
            continue
        result = json.loads(line)
        value = _lookup(result, METRICS[metric][0])
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        iteration = int(result.get("training_iteration", n + 1))
        by_iteration[iteration] = (float(result["num_env_steps_sampled_lifetime"]), float(value))
    steps = [by_iteration[i][0] for i in sorted(by_iteration)]
    returns = [by_iteration[i][1] for i in sorted(by_iteration)]
    return int(seed or 0), (steps, returns)


def trial_finished(trial_dir: Path) -> bool:
    """Whether a trial reached its stop criterion (Tune's ``done`` on its last result)."""
    result_file = trial_dir / "result.json"
    if not result_file.is_file():
        return False
    lines = [line for line in result_file.read_text().splitlines() if line.strip()]
    try:
        return bool(lines) and bool(json.loads(lines[-1]).get("done"))
    except ValueError:
        return False


def collect(root: Path, metric: str = "eval", finished_only: bool = False
            ) -> Dict[str, Dict[str, Dict[str, Dict[int, History]]]]:
    """{study: {task: {algo: {seed: history}}}} for every trial under ``root``.

    ``finished_only``: leave out trials still running or interrupted (their last
    iterations are not the budget's last), naming each on stderr.
    """
    out: Dict[str, Dict[str, Dict[str, Dict[int, History]]]] = {}
    for study_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for task_dir in sorted(p for p in study_dir.iterdir() if p.is_dir() and p.name in TASKS):
            for algo_dir in sorted(p for p in task_dir.iterdir() if p.is_dir() and p.name in ALGOS):
                for trial_dir in sorted(p for p in algo_dir.iterdir() if p.is_dir()):
                    if finished_only and not trial_finished(trial_dir):
                        print(f"report: left out unfinished trial {trial_dir}", file=sys.stderr)
                        continue
                    trial = read_trial(trial_dir, metric)
                    if trial and trial[1][0]:
                        seed, history = trial
                        (out.setdefault(study_dir.name, {}).setdefault(task_dir.name, {})
                         .setdefault(algo_dir.name, {}))[seed] = history
    return out


def _algo_order(algos) -> List[str]:
    return [a for a in ALGOS if a in algos]


def study_table(tasks: Dict[str, Dict[str, Dict[int, History]]]) -> Tuple[str, List[dict]]:
    """Markdown table and CSV rows of one study."""
    algos = _algo_order({a for cells in tasks.values() for a in cells})
    lines = ["| task | " + " | ".join(algos) + " |", "|---" * (len(algos) + 1) + "|"]
    rows = []
    for task, cells in tasks.items():
        scores = {a: [last_k_mean(h[1]) for _, h in sorted(cells[a].items())] for a in algos if a in cells}
        marks = compare(scores)
        entries = []
        for algo in algos:
            if algo not in marks:
                entries.append("-")
                continue
            cell = marks[algo]
            text = f"{cell.mean:.1f} ± {cell.std:.1f}"
            if cell.best:
                text = f"**{text}**"
            elif cell.tied_with_best:
                text += "*"
            entries.append(f"{text} (n={len(cell.scores)})")
            rows.append({"task": task, "algo": algo, "mean": cell.mean, "std": cell.std,
                         "seeds": len(cell.scores), "best": cell.best,
                         "tied_with_best": cell.tied_with_best, "welch_p_vs_best": cell.p_value,
                         "scores": " ".join(f"{s:.2f}" for s in cell.scores)})
        lines.append(f"| {task} | " + " | ".join(entries) + " |")
    return "\n".join(lines), rows


def study_figure(tasks: Dict[str, Dict[str, Dict[int, History]]], path: Path, title: str,
                 ylabel: str = "greedy team return") -> None:
    """One panel per task: mean team return with a 95% confidence band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.8), squeeze=False)
    for ax, (task, cells) in zip(axes[0], tasks.items()):
        for algo in _algo_order(cells):
            steps, curves = align([h for _, h in sorted(cells[algo].items())])
            if not len(steps):
                continue
            mean, low, high = confidence_band(curves)
            ax.plot(steps, mean, label=f"{algo} (n={curves.shape[0]})")
            ax.fill_between(steps, low, high, alpha=0.25)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(root: Path, output: Optional[Path] = None, metric: str = "eval",
                 finished_only: bool = False) -> Path:
    """Writes every study's table and figure and ``report.md``; returns its path.

    ``metric``: "eval" or "train", see :func:`read_trial`.
    """
    if metric not in METRICS:
        raise ValueError(f"Unknown report metric {metric!r}; choose one of {sorted(METRICS)}.")
    _, label, source = METRICS[metric]
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"No results directory {root}: run `rllib reproduce` first.")
    output = Path(output or root)
    output.mkdir(parents=True, exist_ok=True)
    data = collect(root, metric, finished_only=finished_only)
    if not data:
        raise ValueError(f"No {label} histories under {root} (expected "
                         "<study>/<task>/<algo>/<trial>/result.json with such results).")
    parts = [f"# Results from `{root}`", "",
             f"Mean ± std over seeds of each seed's last {LAST_K} {source} ({label}; see "
             "README 'Return conventions'). **Bold**: best mean; `*`: Welch's "
             "t-test at 5% cannot tell it from the best. Curves: mean with a 95% t-interval "
             "across seeds.", ""]
    for study, tasks in data.items():
        table, rows = study_table(tasks)
        (output / f"{study}_table.md").write_text(table + "\n")
        with open(output / f"{study}_table.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["task"])
            writer.writeheader()
            writer.writerows(rows)
        figure = output / f"{study}_curves.png"
        study_figure(tasks, figure, study, ylabel=label)
        parts += [f"## {study}", "", table, "", f"![{study}]({figure.name})", ""]
    report = output / "report.md"
    report.write_text("\n".join(parts))
    return report
