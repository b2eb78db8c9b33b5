"""Tune's per-trial logs across a restore: every iteration once, CSV rows under their header.

Tune appends to a trial's ``result.json`` and ``progress.csv`` when it restores the
trial from a checkpoint, so the iterations logged between that checkpoint and the
interruption would appear twice; and its CSV logger writes the new rows in the column
order of the first new result under the old header. ``trim_logs_to_restore_points``
(before ``Tuner.restore``) and ``realign_progress_csv`` (after ``fit``) undo both.
Used by ``rllib train file --resume`` and by ``rllib reproduce`` when it resumes a cell.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Tuple

RESULT_FILE = "result.json"
PROGRESS_FILE = "progress.csv"


def restore_points(experiment_dir: str) -> Dict[Path, Tuple[int, str]]:
    """{trial directory: (iteration it restarts after, note)} for each trial that
    ``Tuner.restore`` runs again, after checking the checkpoint it restores from.

    ``checkpoint_manifest.choose_restore_checkpoint`` picks the checkpoint: the
    registered one, or the newest intact one of the trial where the registered one
    is damaged or older than a complete checkpoint written after Tune last saved its
    state. Where that is not the registered one, a ``RESTORE_MARKER`` file in the
    trial directory names it for ``VerifiedCheckpointMixin.load_checkpoint`` (inside
    the trial); the note says which it is. Writes nothing else.

    Raises:
        CheckpointDamagedError: a trial's checkpoint is damaged and no intact one
            lies beside it (raised before any log or marker is written).
        CheckpointFormatError: a trial's checkpoint was written by a newer
            rllib-mappg (likewise raised before anything is written).
    """
    from ray.tune import ExperimentAnalysis
    from ray.tune.experiment import Trial

    from rllib_mappg.checkpoint_manifest import RESTORE_MARKER, choose_restore_checkpoint

    plans = []
    # The same newest experiment state Tuner.restore reads, so the same checkpoints.
    for trial in ExperimentAnalysis(experiment_dir).trials:
        if trial.status == Trial.TERMINATED:
            continue  # not run again, its files stay as they are
        checkpoint = trial.latest_checkpoint_result
        # Trainable.restore takes its iteration count from these metrics.
        iteration = int(checkpoint.metrics.get("training_iteration", 0)) if checkpoint else 0
        trial_dir = Path(trial.path)
        registered = Path(checkpoint.checkpoint.path) if checkpoint else None
        logged = [r.get("training_iteration", 0) for _, r in _result_rows(
            (trial_dir / RESULT_FILE).read_text())] if (trial_dir / RESULT_FILE).is_file() else []
        chosen, iteration, note = choose_restore_checkpoint(
            trial_dir, registered, iteration, max(logged, default=0))
        plans.append((trial_dir, registered, chosen, iteration, note))
    points: Dict[Path, Tuple[int, str]] = {}
    for trial_dir, registered, chosen, iteration, note in plans:
        marker = trial_dir / RESTORE_MARKER
        if chosen is not None and chosen != registered:
            marker.write_text(chosen.name + "\n")
        elif marker.exists():
            marker.unlink()
        points[trial_dir] = (iteration, note)
    return points


def trim_logs_to_restore_points(experiment_dir: str) -> Dict[Path, Tuple[int, str]]:
    """Before ``Tuner.restore``: cuts the result.json and progress.csv of each trial
    that will run again back to the iteration it restarts after.

    Tune appends to these files on restore, so the iterations logged between a trial's
    last checkpoint and the interruption would appear twice. Rows up to the checkpoint
    are kept. Every trial's checkpoint is checked first (``restore_points``), so a
    damaged one with nothing to fall back to raises before any row is cut. Returns
    ``restore_points``' {trial directory: (iteration restarted after (0: from
    scratch), note saying from which checkpoint)}.
    """
    points = restore_points(experiment_dir)
    for trial_dir, (iteration, _) in points.items():
        trim_trial_logs(trial_dir, iteration)
    return points


def trim_trial_logs(trial_dir: Path, iteration: int) -> None:
    """Cuts one trial's result.json and progress.csv to the rows up to ``iteration``."""
    result_file = trial_dir / RESULT_FILE
    if result_file.is_file():
        text = result_file.read_text()
        kept = [(line, result) for line, result in _result_rows(text)
                if result.get("training_iteration", 0) <= iteration]
        if "".join(line for line, _ in kept) != text:
            _replace_file(result_file, "".join(line for line, _ in kept))
        _rewrite_progress_csv(trial_dir, [result for _, result in kept])


def _result_rows(text: str) -> List[Tuple[str, Dict[str, Any]]]:
    """(line, parsed result) for each complete line of a result.json."""
    rows = []
    for line in text.splitlines(keepends=True):
        try:
            result = json.loads(line)
        except ValueError:
            continue  # torn by the kill while being written or copied
        if isinstance(result, dict):
            rows.append((line if line.endswith("\n") else line + "\n", result))
    return rows


def _rewrite_progress_csv(trial_dir: Path, results: List[Dict[str, Any]]) -> None:
    """progress.csv rendered from result.json as Tune's CSV logger writes it, under
    the header already there (the first result's columns), so that every row lines up."""
    from ray.tune.utils import flatten_dict

    path = trial_dir / PROGRESS_FILE
    if not path.is_file():
        return  # CSV logging was off
    with path.open(newline="") as f:
        header = next(csv.reader(f), None)
    flat = [flatten_dict({k: v for k, v in r.items() if k != "config"}, delimiter="/")
            for r in results]
    out = io.StringIO()
    if flat:
        # An empty file instead makes Tune write a header for its own next rows.
        writer = csv.DictWriter(out, header or list(flat[0]), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(flat)
    _replace_file(path, out.getvalue())


def _replace_file(path: Path, text: str) -> None:
    # A kill while writing must not leave a half-written log.
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as f:
        f.write(text)
    os.replace(tmp, path)


def realign_progress_csv(trial_dirs: Iterable[Path]) -> None:
    """After ``fit()`` on restored trials: progress.csv rebuilt from result.json, so
    every row lines up with the header."""
    for trial_dir in trial_dirs:
        if (trial_dir / RESULT_FILE).is_file():
            rows = _result_rows((trial_dir / RESULT_FILE).read_text())
            _rewrite_progress_csv(trial_dir, [result for _, result in rows])
