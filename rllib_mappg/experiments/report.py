"""Tables and figures from saved histories, without re-running anything.

Reads any folder of Tune trials: ``rllib reproduce``'s layout
``<root>/<study>/<task>/<algo>/<trial>/`` (task and algorithm from the path), and
``rllib train file`` or sweep folders ``<root>/<experiment>/<trial>/`` (task from the
trial's env and env_config, algorithm from its trainable, and for a sweep the
searched values from what differs between its trials' configs). Without trial
folders it reads the ``<study>_<metric>_histories.csv`` that an earlier report
wrote, so committed results regenerate on a fresh clone.

Writes, per study: ``<study>_table.md`` / ``.csv`` (the paper's protocol: mean and
std over seeds of the last 10 evaluations; best in bold, ``*`` where Welch's t-test
at 5% cannot tell it from the best; plus the interquartile mean over seeds with a
95% stratified-bootstrap interval), ``<study>_curves.png`` (mean with a 95%
confidence band per task, env steps on the x axis), ``<study>_<metric>_histories.csv``
(every point of every trial), and ``report.md`` tying them together; on request
marl-eval's JSON (``write_marl_eval_json``), which BenchMARL and EPyMARL results
also come in.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from rllib_mappg.names import TEAM_RETURN_KEY
from rllib_mappg.experiments.spec import ALGOS, TASKS
from rllib_mappg.registry import ALGORITHMS
from rllib_mappg.experiments.stats import (
    LAST_K,
    align,
    compare,
    confidence_band,
    format_mean_std,
    iqm,
    last_k_mean,
    stratified_bootstrap_ci,
)

History = Tuple[List[float], List[float]]  # (env steps, team returns)

#: Report metric -> (where in a result dict, what the tables and axes call it).
METRICS = {
    "eval": (("evaluation", "env_runners", TEAM_RETURN_KEY), "greedy team return",
             "greedy evaluations"),
    "train": (("env_runners", TEAM_RETURN_KEY), "training team return",
              "training iterations"),
}


#: Which training iteration's weights a result's evaluation ran with.
EVAL_WEIGHTS_SEQ_NO = ("evaluation", "env_runners", "weights_seq_no")


def _lookup(result: dict, path) -> Optional[float]:
    for key in path:
        if not isinstance(result, dict) or key not in result:
            return None
        result = result[key]
    return result


def _trial_seed(trial_dir: Path) -> int:
    """The seed in a trial's params.json (0 without one)."""
    params_file = trial_dir / "params.json"
    params = json.loads(params_file.read_text()) if params_file.is_file() else {}
    return int(params.get("seed") or 0)


def read_trial(trial_dir: Path, metric: str = "eval") -> Optional[Tuple[int, History]]:
    """(seed, history of ``metric``) of one Tune trial directory, or None if it has none.

    ``metric``: "eval" (greedy evaluation team return) or "train" (the team return of
    the training iterations' episodes, as the official MAPPO code logs it).
    """
    result_file = trial_dir / "result.json"
    if not result_file.is_file():
        return None
    seed = _trial_seed(trial_dir)
    # A trial restored from a checkpoint may log an iteration twice (the one it
    # reached before the interruption and its rerun): the later record wins.
    by_iteration: Dict[int, Tuple[float, float, Optional[float]]] = {}
    for n, line in enumerate(result_file.read_text().splitlines()):
        if not line.strip():
            continue
        result = json.loads(line)
        value = _lookup(result, METRICS[metric][0])
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        iteration = int(result.get("training_iteration", n + 1))
        weights = _lookup(result, EVAL_WEIGHTS_SEQ_NO) if metric == "eval" else None
        by_iteration[iteration] = (float(result["num_env_steps_sampled_lifetime"]), float(value),
                                   weights)
    steps: List[float] = []
    returns: List[float] = []
    for i in sorted(by_iteration):
        step, value, weights = by_iteration[i]
        # RLlib's result of the iteration after an evaluation repeats that evaluation's
        # metrics (same value, same weights): counting it would score each evaluation
        # twice, so "the last 10 evaluations" would be the last 5.
        if weights is not None and by_iteration.get(i - 1, (None,))[1:] == (value, weights):
            continue
        steps.append(step)
        returns.append(value)
    return seed, (steps, returns)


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


def task_name(env: object, env_config: Optional[dict]) -> str:
    """The reproduction's task name of an env and env_config where there is one
    (``spread_3``, ``speaker_listener``, ``walker2d_2x3``), else a readable label."""
    cfg = env_config or {}
    if env == "mpe":
        scenario = cfg.get("scenario", "simple_spread_v3")
        if scenario == "simple_spread_v3":
            return f"spread_{cfg.get('N') or 3}"
        return {"simple_speaker_listener_v4": "speaker_listener",
                "simple_reference_v3": "reference"}.get(scenario, str(scenario))
    if env == "mamujoco":
        return f"{str(cfg.get('scenario', 'Walker2d')).lower()}_{cfg.get('agent_conf', '2x3')}"
    return str(env)


def _flat(config: dict, prefix: str = "") -> Dict[str, object]:
    out: Dict[str, object] = {}
    for key, value in config.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = json.dumps(value, sort_keys=True, default=str)
    return out


#: Config keys that differ between a sweep's trials without being what was searched.
_NOT_SEARCHED = {"seed"}


def _trial_dirs(root: Path) -> List[Path]:
    """Every folder under ``root`` that holds a Tune trial's ``result.json``."""
    return sorted(p.parent for p in root.rglob("result.json"))


def _trainable_of(trial_dir: Path, params: dict) -> str:
    prefix = trial_dir.name.split("_", 1)[0]
    if prefix in ALGORITHMS:
        return "MAPPO" if prefix == "MAPPG" and params.get("use_aux_phase") is False else prefix
    if "replay_buffer_capacity" in params:
        return "MADDPG"
    return "MAPPO" if params.get("use_aux_phase") is False else "MAPPG"


def describe_trials(root: Path) -> List[Tuple[Path, str, str, str, str]]:
    """(trial dir, study, env, task, algo) of every trial under ``root``, in either
    layout (see the module docstring)."""
    trials = _trial_dirs(root)
    described: List[Tuple[Path, str, str, str, str]] = []
    loose: Dict[Path, List[Tuple[Path, dict]]] = {}
    for trial_dir in trials:
        rel = trial_dir.relative_to(root).parts
        if len(rel) == 4 and rel[1] in TASKS and rel[2] in ALGOS:
            described.append((trial_dir, rel[0], TASKS[rel[1]]["env"], rel[1], rel[2]))
            continue
        params_file = trial_dir / "params.json"
        params = json.loads(params_file.read_text()) if params_file.is_file() else {}
        loose.setdefault(trial_dir.parent, []).append((trial_dir, params))
    for experiment_dir, members in loose.items():
        study = (experiment_dir.relative_to(root).as_posix() if experiment_dir != root
                 else root.name)
        flats = [_flat(params) for _, params in members]
        keys = sorted({k for f in flats for k in f})
        searched = [k for k in keys if k not in _NOT_SEARCHED
                    and len({f.get(k) for f in flats}) > 1]
        for (trial_dir, params), flat in zip(members, flats):
            algo = _trainable_of(trial_dir, params)
            if searched:
                algo += " " + " ".join(f"{k}={json.loads(flat[k]) if k in flat else '-'}"
                                       for k in searched)
            env = params.get("env", "?")
            described.append((trial_dir, study, str(env), task_name(env, params.get("env_config")),
                              algo))
    return described


def _read_history_file(path: Path, study: str,
                       out: Dict[str, Dict[str, Dict[str, Dict[int, History]]]]) -> None:
    try:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                cell = (out.setdefault(study, {}).setdefault(row["task"], {})
                        .setdefault(row["algo"], {}))
                steps, values = cell.setdefault(int(row["seed"]), ([], []))
                steps.append(float(row["env_steps"]))
                values.append(float(row["value"]))
    except (KeyError, ValueError) as e:
        raise ValueError(f"{path} is not a report's histories CSV (columns task, algo, seed, "
                         f"env_steps, value): {e!r}") from None


def _history_file_study(path: Path, metric: str) -> str:
    suffix = f"_{metric}_histories.csv"
    if not path.name.endswith(suffix):
        raise ValueError(f"{path} is not a {metric} histories CSV: its name should end in "
                         f"{suffix} (an earlier `rllib report --metric {metric}`'s output).")
    return path.name[: -len(suffix)]


def _read_history_files(root: Path, metric: str
                        ) -> Dict[str, Dict[str, Dict[str, Dict[int, History]]]]:
    out: Dict[str, Dict[str, Dict[str, Dict[int, History]]]] = {}
    for path in sorted(root.glob(f"*_{metric}_histories.csv")):
        _read_history_file(path, _history_file_study(path, metric), out)
    return out


def collect(root: Path, metric: str = "eval", finished_only: bool = False,
            add_histories: Sequence[Path] = ()
            ) -> Dict[str, Dict[str, Dict[str, Dict[int, History]]]]:
    """{study: {task: {algo: {seed: history}}}} for every trial under ``root`` (any
    layout), or from the histories CSVs of an earlier report where ``root`` holds
    no trials.

    ``finished_only``: leave out trials still running or interrupted (their last
    iterations are not the budget's last), naming each on stderr.
    ``add_histories``: histories CSVs of earlier reports (a study run in parts, on
    several machines), whose seeds are added where no trial under ``root`` (finished
    or not) has that study, task, algorithm and seed.
    """
    out: Dict[str, Dict[str, Dict[str, Dict[int, History]]]] = {}
    described = describe_trials(root)
    if not described:
        out = _read_history_files(root, metric)
    taken = set()
    for trial_dir, study, _env, task, algo in described:
        taken.add((study, task, algo, _trial_seed(trial_dir)))
        if finished_only and not trial_finished(trial_dir):
            print(f"report: left out unfinished trial {trial_dir}", file=sys.stderr)
            continue
        trial = read_trial(trial_dir, metric)
        if trial and trial[1][0]:
            seed, history = trial
            cell = out.setdefault(study, {}).setdefault(task, {}).setdefault(algo, {})
            while seed in cell:  # repeated samples of one config share a seed
                seed += 1_000_000
            cell[seed] = history
    for path in map(Path, add_histories):
        if not path.is_file():
            raise FileNotFoundError(f"No histories CSV {path} (--add-histories takes the "
                                    "*_histories.csv an earlier report wrote).")
        earlier: Dict[str, Dict[str, Dict[str, Dict[int, History]]]] = {}
        _read_history_file(path, _history_file_study(path, metric), earlier)
        for study, tasks in earlier.items():
            for task, algos in tasks.items():
                for algo, seeds in algos.items():
                    cell = out.setdefault(study, {}).setdefault(task, {}).setdefault(algo, {})
                    for seed, history in seeds.items():
                        if (study, task, algo, seed) not in taken and seed not in cell:
                            cell[seed] = history
    return out


def _algo_order(algos) -> List[str]:
    """The reproduction's variants in their usual order, then any others (sweep
    labels) sorted."""
    return [a for a in ALGOS if a in algos] + sorted(a for a in algos if a not in ALGOS)


def study_table(tasks: Dict[str, Dict[str, Dict[int, History]]]) -> Tuple[str, List[dict]]:
    """Markdown table and CSV rows of one study."""
    algos = _algo_order({a for cells in tasks.values() for a in cells})
    lines = ["| task | " + " | ".join(algos) + " |", "|---" * (len(algos) + 1) + "|"]
    iqm_lines = ["| task (IQM [95% CI]) | " + " | ".join(algos) + " |",
                 "|---" * (len(algos) + 1) + "|"]
    rows = []
    for task, cells in tasks.items():
        scores = {a: [last_k_mean(h[1]) for _, h in sorted(cells[a].items())] for a in algos if a in cells}
        marks = compare(scores)
        entries, iqm_entries = [], []
        for algo in algos:
            if algo not in marks:
                entries.append("-")
                iqm_entries.append("-")
                continue
            cell = marks[algo]
            middle = iqm(cell.scores)
            low, high = stratified_bootstrap_ci(np.asarray(cell.scores)[:, None])
            iqm_entries.append(f"{middle:.1f} [{low:.1f}, {high:.1f}]")
            text = format_mean_std(cell.scores)
            if cell.best:
                text = f"**{text}**"
            elif cell.tied_with_best:
                text += "*"
            entries.append(f"{text} (n={len(cell.scores)})")
            rows.append({"task": task, "algo": algo, "mean": cell.mean, "std": cell.std,
                         "seeds": len(cell.scores), "best": cell.best,
                         "tied_with_best": cell.tied_with_best, "welch_p_vs_best": cell.p_value,
                         "iqm": middle, "iqm_ci_low": low, "iqm_ci_high": high,
                         "scores": " ".join(f"{s:.2f}" for s in cell.scores)})
        lines.append(f"| {task} | " + " | ".join(entries) + " |")
        iqm_lines.append(f"| {task} | " + " | ".join(iqm_entries) + " |")
    return "\n".join(lines) + "\n\n" + "\n".join(iqm_lines), rows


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


def write_histories(tasks: Dict[str, Dict[str, Dict[int, History]]], path: Path) -> None:
    """Every point of every trial of one study, long format (task, algo, seed,
    env_steps, value): what ``collect`` reads back where the trials are gone."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "algo", "seed", "env_steps", "value"])
        for task, cells in tasks.items():
            for algo in _algo_order(cells):
                for seed, (steps, values) in sorted(cells[algo].items()):
                    writer.writerows([task, algo, seed, int(x), f"{y:.6g}"] for x, y in zip(steps, values))


def write_marl_eval_json(data: Dict[str, Dict[str, Dict[str, Dict[int, History]]]], path: Path,
                         env_of_task: Dict[str, str], metric_name: str = "episode_return") -> None:
    """marl-eval's raw-data JSON (instadeepai/marl-eval, as BenchMARL and EPyMARL
    export): ``{env: {task: {algo: {"run_<seed>": {"step_<i>": {"step_count",
    metric_name: [value]}, "absolute_metrics": {metric_name: [last 10 values]}}}}}}``.
    Each point holds the logged mean over that evaluation's episodes (one value:
    Tune keeps no per-episode returns). Studies of one root are merged; a task
    evaluated in two studies keeps the later study's runs."""
    out: Dict[str, dict] = {}
    for tasks in data.values():
        for task, cells in tasks.items():
            env = env_of_task.get(task) or TASKS.get(task, {}).get("env", "env")
            for algo, runs in cells.items():
                target = out.setdefault(env, {}).setdefault(task, {}).setdefault(algo, {})
                for seed, (steps, values) in sorted(runs.items()):
                    run = {f"step_{i}": {"step_count": int(x), metric_name: [float(y)]}
                           for i, (x, y) in enumerate(zip(steps, values))}
                    run["absolute_metrics"] = {metric_name: [float(y) for y in values[-LAST_K:]]}
                    target[f"run_{seed}"] = run
    path.write_text(json.dumps(out, indent=1) + "\n")


def write_report(root: Path, output: Optional[Path] = None, metric: str = "eval",
                 finished_only: bool = False, marl_eval: Optional[Path] = None,
                 add_histories: Sequence[Path] = ()) -> Path:
    """Writes every study's table, figure and histories and ``report.md``; returns
    its path. ``root``: any folder of Tune trials (see the module docstring), or an
    earlier report's folder.

    ``metric``: "eval" or "train", see :func:`read_trial`. ``marl_eval``: also write
    marl-eval's JSON there. ``add_histories``: earlier reports' histories CSVs whose
    seeds the trials under ``root`` lack (see :func:`collect`).
    """
    if metric not in METRICS:
        raise ValueError(f"Unknown report metric {metric!r}; choose one of {sorted(METRICS)}.")
    _, label, source = METRICS[metric]
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"No results directory {root}: give the --storage-path of "
                                "`rllib train file` or `rllib reproduce` (or a folder of "
                                "an earlier report).")
    output = Path(output or root)
    output.mkdir(parents=True, exist_ok=True)
    data = collect(root, metric, finished_only=finished_only, add_histories=add_histories)
    if not data:
        hint = (" (these are training runs: try --metric train)"
                if metric == "eval" and collect(root, "train") else "")
        raise ValueError(f"No {label} histories under {root}{hint}: expected Tune trial "
                         "folders (result.json) below it, or an earlier report's "
                         f"*_{metric}_histories.csv.")
    parts = [f"# Results from `{root}`", "",
             f"Mean ± std over seeds of each seed's last {LAST_K} {source} ({label}; see "
             "docs/results.md, 'Return conventions'). **Bold**: best mean; `*`: Welch's "
             "t-test at 5% cannot tell it from the best. Second table: interquartile mean "
             "over seeds of the same scores with a 95% stratified-bootstrap interval "
             "(Agarwal et al., 2021). Curves: mean with a 95% t-interval across seeds.", ""]
    for study, tasks in data.items():
        table, rows = study_table(tasks)
        (output / f"{study}_table.md").write_text(table + "\n")
        with open(output / f"{study}_table.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["task"])
            writer.writeheader()
            writer.writerows(rows)
        write_histories(tasks, output / f"{study}_{metric}_histories.csv")
        figure = output / f"{study}_curves.png"
        study_figure(tasks, figure, study, ylabel=label)
        parts += [f"## {study}", "", table, "", f"![{study}]({figure.name})", ""]
    report = output / "report.md"
    report.write_text("\n".join(parts))
    if marl_eval is not None:
        envs = {task: env for _, _, env, task, _ in describe_trials(root)}
        write_marl_eval_json(data, Path(marl_eval), envs)
    return report
