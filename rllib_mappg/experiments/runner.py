"""Runs a profile's studies under Ray Tune: algorithms x tasks x seeds.

Layout: ``<root>/<study>/<task>/<algo>/<trial>/result.json`` (Tune's own files),
each trial evaluating greedily every ``eval_interval`` iterations on its own
evaluation env runner. A study cell whose trials all finished is left alone; an
interrupted one is resumed from its trials' checkpoints; seeds a cell lacks (more
``--seeds`` than its first run) are added beside the trials it has.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

from rllib_mappg.experiments.spec import Study, trainable_name, trial_config
from rllib_mappg.experiments.tune_logs import realign_progress_csv, trim_logs_to_restore_points

CHECKPOINT_FREQ = 10
#: Checkpoints each trial keeps (its newest ones; 0 keeps every one). Three, not one, so
#: that a damaged newest checkpoint still has intact ones beside it to resume from; all of
#: them would be ~0.9 GB per 10M-step MaMuJoCo trial at one every 10 iterations.
KEEP_CHECKPOINTS = 3


def _run_info(studies: List[Study]) -> Dict[str, Any]:
    import ray
    import torch

    return {
        "command": " ".join(["rllib", *sys.argv[1:]]) if sys.argv else "",
        "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
        "versions": {"ray": ray.__version__, "torch": torch.__version__},
        "studies": [s.__dict__ for s in studies],
    }


def _seeds_in(experiment_dir: Path) -> set:
    """Seeds of the trials already in a cell's directory (any of its Tune experiments)."""
    seeds = set()
    if experiment_dir.is_dir():
        for params in experiment_dir.glob("*/params.json"):
            seeds.add(int(json.loads(params.read_text()).get("seed") or 0))
    return seeds


def earlier_seeds_note(experiment_dir: Path, requested: List[int]) -> Optional[str]:
    """A line naming the seeds outside ``requested`` that a cell's folder already holds,
    or None. Such an earlier trial left unfinished resumes before the requested seeds
    run, so ``--first-seed 2`` after an interrupted run of seeds 0-1 trains all three:
    the user is told instead of finding out from the trial names."""
    others = sorted(_seeds_in(experiment_dir) - set(requested))
    if not others:
        return None
    named = ("seed " if len(others) == 1 else "seeds ") + ", ".join(map(str, others))
    return (f"   {experiment_dir} also holds {named} of an "
            "earlier run: any of them left unfinished resumes first (another "
            "--storage-path runs only the seeds asked for)")


class StudyInterrupted(Exception):
    """Ctrl+C (or SIGTERM) stopped a cell's trials before their budget: the study
    stops there instead of going on to the next cell. ``failed``: trials that
    failed before it."""

    def __init__(self, failed: int):
        super().__init__("interrupted")
        self.failed = failed


def _tally(results) -> int:
    """Failed trials of a Tune ResultGrid; raises StudyInterrupted where a trial
    neither failed nor reached its stop criterion (Tune returns so on Ctrl+C)."""
    failed = sum(1 for r in results if r.error is not None)
    if any(r.error is None and not (r.metrics or {}).get("done") for r in results):
        raise StudyInterrupted(failed)
    return failed


def run_cell(study: Study, task: str, algo: str, root: Path, printer=None,
             keep_checkpoints: int = KEEP_CHECKPOINTS) -> int:
    """Trains one (task, algo) cell over the study's seeds; returns failed trials.

    An interrupted cell is resumed first; seeds the cell still lacks (a rerun with
    more ``--seeds`` than before) then run as a further Tune experiment in the
    same directory, so finished trials are never trained again. Each new trial keeps
    its ``keep_checkpoints`` newest checkpoints (0: all); a resumed one keeps what its
    first run was told.
    """
    from ray import tune
    from ray.tune.registry import get_trainable_cls

    trainable = get_trainable_cls(trainable_name(algo))
    storage = (root / study.name / task).resolve()
    experiment_dir = storage / algo
    failed = 0
    note = earlier_seeds_note(experiment_dir, study.seed_list(algo))
    if note:
        print(note, flush=True)
    if tune.Tuner.can_restore(str(experiment_dir)):
        restored = trim_logs_to_restore_points(str(experiment_dir))
        tuner = tune.Tuner.restore(str(experiment_dir), trainable=trainable,
                                   resume_unfinished=True, resume_errored=True)
        results = tuner.fit()
        realign_progress_csv(restored)
        failed += _tally(results)
    missing = sorted(set(study.seed_list(algo)) - _seeds_in(experiment_dir))
    if not missing:
        return failed
    param_space = trial_config(study, task, algo)
    param_space["seed"] = tune.grid_search(missing)
    tuner = tune.Tuner(
        trainable,
        param_space=param_space,
        run_config=tune.RunConfig(
            name=algo,
            storage_path=str(storage),
            stop={"num_env_steps_sampled_lifetime": study.timesteps_of(algo, task)},
            checkpoint_config=tune.CheckpointConfig(
                checkpoint_frequency=CHECKPOINT_FREQ, checkpoint_at_end=True,
                num_to_keep=keep_checkpoints or None),
            callbacks=[printer] if printer else None,
            verbose=0,
        ),
    )
    return failed + _tally(tuner.fit())


def validate_studies(studies: List[Study]) -> None:
    """Validates every cell's config in this process before any trial starts."""
    from ray.tune.registry import get_trainable_cls

    from rllib_mappg import register_algorithms

    register_algorithms()

    for study in studies:
        for task in study.tasks:
            for algo in study.algos:
                config_cls = type(get_trainable_cls(trainable_name(algo)).get_default_config())
                config_cls().update_from_dict(trial_config(study, task, algo)).validate()


def run_studies(studies: List[Study], root: Path, *, printer=None, on_ray_started=None,
                keep_checkpoints: int = KEEP_CHECKPOINTS) -> int:
    """Runs every cell of every study; returns the number of failed trials.

    ``keep_checkpoints``: checkpoints each new trial keeps, its newest (0: all).

    Raises:
        StudyInterrupted: Ctrl+C / SIGTERM stopped a cell; later cells did not start.
    """
    import ray

    validate_studies(studies)
    root.mkdir(parents=True, exist_ok=True)
    info_path = root / "run_info.json"
    runs = json.loads(info_path.read_text()) if info_path.is_file() else []
    runs.append(_run_info(studies))
    info_path.write_text(json.dumps(runs, indent=2, default=str))
    ray.init(ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
    if on_ray_started is not None:
        on_ray_started()
    failed = 0
    for study in studies:
        for task in study.tasks:
            for algo in study.algos:
                seeds = study.seed_list(algo)
                print(f"== {study.name}: {task} / {algo} (seeds {seeds[0]}-{seeds[-1]}, "
                      f"{study.timesteps_of(algo, task)} env steps)", flush=True)
                failed += run_cell(study, task, algo, root, printer=printer,
                                   keep_checkpoints=keep_checkpoints)
    return failed
