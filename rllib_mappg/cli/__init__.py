"""The ``rllib`` command: ``rllib train file FILE.yaml`` for classic tuned-example YAML.

Ray 2.61 ships no ``rllib`` console script; this one runs the classic
``{name: {run, env, stop, config}}`` experiment format under Ray Tune, prints one
line per training iteration, and leaves Tune's usual outputs (progress.csv,
result.json, TensorBoard events, checkpoints) under ``--storage-path``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from rllib_mappg.cli_common import CLIError, importable, parse_json_object  # noqa: F401  (CLIError re-exported)
from rllib_mappg.checkpoint_manifest import CheckpointDamagedError, CheckpointFormatError
from rllib_mappg.config_ranges import first_non_finite
from rllib_mappg.experiment_files import ExperimentFileError, deep_update, load_experiment_file
from rllib_mappg.experiments.tune_logs import realign_progress_csv, trim_logs_to_restore_points
from rllib_mappg.cli.progress import (  # noqa: F401 (public: iteration_line, progress_text)
    iteration_line,
    make_printer,
    progress_text,
    trial_label,
)
from rllib_mappg.cli.search_space import (  # noqa: F401 (resolve_search_spaces: public)
    count_trials,
    first_variant,
    get_path,
    resolve_search_spaces,
    variants_to_validate,
)
from rllib_mappg.registry import ALGORITHMS, algorithm_class

#: Algorithms ``run:`` may name.
RUNNABLE = tuple(ALGORITHMS)
DEFAULT_STORAGE = "~/ray_results"
DEFAULT_CHECKPOINT_FREQ = 10


def _algo_classes() -> Dict[str, type]:
    return {name: algorithm_class(name) for name in ALGORITHMS}


def load_experiments(path: str) -> Dict[str, Dict[str, Any]]:
    """Reads a tuned-example YAML file, ``{name: {base?, run, env, stop, config}}``,
    with its ``base:`` files resolved (``rllib_mappg.experiment_files``)."""
    try:
        data = load_experiment_file(path)
    except ExperimentFileError as e:
        raise CLIError(str(e))
    for name, exp in data.items():
        if exp.get("run") not in RUNNABLE:
            raise CLIError(
                f"{path}: experiment {name!r} has run: {exp.get('run')!r}; this package "
                f"runs {', '.join(RUNNABLE)}."
            )
    return data


def validate_experiment(exp: Dict[str, Any]) -> None:
    """Builds and validates the algorithm config in this process, before Tune starts
    any worker, so that typos and bad values fail fast with a clear message: the
    first variant of a search space, then each other value a search space may take
    (one at a time, the rest at their first value). Also checks the stop criteria
    and puts them in Tune's flat form."""
    from rllib_mappg.stop_criteria import check_stop

    try:
        exp["stop"] = check_stop(dict(exp.get("stop") or {}))
    except ValueError as e:
        raise CLIError(str(e))
    # Before the search spaces resolve, so the path names what the file or --config says.
    found = first_non_finite(exp.get("config") or {}, "config")
    if found is not None:
        raise CLIError(f"Invalid config for {exp['run']}: {found[0]} is {found[1]!r}; every "
                       "number in a config must be finite.")
    algo_cls = _algo_classes()[exp["run"]]
    for path, config_dict in variants_to_validate(dict(exp.get("config") or {})):
        if exp.get("env") is not None:
            config_dict = {**config_dict, "env": exp["env"]}
        try:
            config = algo_cls.get_default_config().update_from_dict(config_dict)
            config.validate()
        except (ValueError, TypeError, KeyError) as e:
            where = (f" (search space {'.'.join(path)} = {get_path(config_dict, path)!r})"
                     if path else "")
            raise CLIError(f"Invalid config for {exp['run']}{where}: {e}")


def logger_callbacks(name: str, wandb_project: Optional[str] = None,
                     mlflow_uri: Optional[str] = None) -> List[Any]:
    """Tune's own Weights & Biases / MLflow loggers for the flags given (none by
    default). Checked before Ray starts: a missing package is a CLIError that names
    the extra to install."""
    callbacks: List[Any] = []
    if wandb_project:
        if not importable("wandb"):
            raise CLIError("--wandb-project needs Weights & Biases: pip install "
                           "'rllib-mappg[wandb]' (then `wandb login`), or drop the flag.")
        from ray.air.integrations.wandb import WandbLoggerCallback

        callbacks.append(WandbLoggerCallback(project=wandb_project, group=name))
    if mlflow_uri:
        if not importable("mlflow"):
            raise CLIError("--mlflow-uri needs MLflow: pip install 'rllib-mappg[mlflow]', "
                           "or drop the flag.")
        from ray.air.integrations.mlflow import MLflowLoggerCallback

        callbacks.append(MLflowLoggerCallback(tracking_uri=mlflow_uri, experiment_name=name))
    return callbacks


def run_experiment(name: str, exp: Dict[str, Any], *, storage_path: str,
                   checkpoint_freq: int, resume: bool = False,
                   loggers: Optional[List[Any]] = None) -> Tuple[int, List[str]]:
    """Runs one experiment under Tune. Returns (exit status, final checkpoint paths)."""
    import ray
    from ray import tune

    algo_cls = _algo_classes()[exp["run"]]
    param_space = resolve_search_spaces(dict(exp.get("config") or {}))
    if exp.get("env") is not None:
        param_space["env"] = exp["env"]
    stop = dict(exp.get("stop") or {})
    storage = os.path.abspath(os.path.expanduser(storage_path))
    experiment_dir = os.path.join(storage, name)
    lock_experiment(storage, name)
    if os.path.exists(experiment_dir) and not resume:
        # Tune would mix a new run into the old one's directory; keep what is saved.
        raise CLIError(
            f"{experiment_dir} already exists. Pass --resume to continue it, or choose "
            "another --storage-path or experiment name; nothing there was touched."
        )
    ray.init(ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
    # After ray.init, whose driver setup installs its own SIGTERM handling.
    _stop_on_sigterm()
    _check_trial_fits(algo_cls, exp)
    num_samples = int(exp.get("num_samples", 1))
    printer = make_printer()(
        many_trials=count_trials(dict(exp.get("config") or {})) * num_samples > 1, stop=stop,
    )
    run_config = tune.RunConfig(
        name=name,
        storage_path=storage,
        stop=stop,
        checkpoint_config=tune.CheckpointConfig(
            checkpoint_frequency=checkpoint_freq, checkpoint_at_end=True
        ),
        callbacks=[printer, *(loggers or [])],
        verbose=0,
    )
    restored: Dict[Path, Tuple[int, str]] = {}
    if resume and tune.Tuner.can_restore(experiment_dir):
        try:
            restored = trim_logs_to_restore_points(experiment_dir)
        except CheckpointDamagedError as e:
            raise CLIError(
                f"{e} Nothing was changed. Start a new run (without --resume, or in "
                "another --storage-path), or restore the damaged file from a backup.")
        except CheckpointFormatError as e:
            raise CLIError(f"{e} Nothing was changed.")
        for trial_dir, (_, note) in restored.items():
            print(f"{trial_dir.name}: resuming {note}", flush=True)
        tuner = tune.Tuner.restore(experiment_dir, trainable=algo_cls, resume_errored=True)
    else:
        tuner = tune.Tuner(
            algo_cls,
            param_space=param_space,
            tune_config=tune.TuneConfig(num_samples=num_samples),
            run_config=run_config,
        )
    results = tuner.fit()
    realign_progress_csv(restored)
    paths, status = [], 0
    # A trial that neither failed nor reported done=True was interrupted (Ctrl+C).
    unfinished = [r for r in results if r.error is None and not (r.metrics or {}).get("done")]
    if unfinished:
        print(
            f"{name}: interrupted with {len(unfinished)} unfinished trial(s); "
            f"continue with the same command plus --resume (trials restart from their last "
            f"checkpoint, every --checkpoint-freq iterations).",
            file=sys.stderr,
        )
        status = 143 if _SIGTERM_RECEIVED else 130
    for result in results:
        if result.error is not None:
            status = 1
            print(f"{name}: trial failed: {_first_line(result.error)}", file=sys.stderr)
        if result.checkpoint is not None:
            paths.append(result.checkpoint.path)
    return status, paths


def check_storage_path(storage: str) -> None:
    """CLIError unless ``storage`` is a writable directory or can be made one; checked
    before validation and Ray's start, so a typo costs a second, not a traceback
    after Ray has started. Creates nothing."""
    path = Path(storage)
    for parent in [path, *path.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise CLIError(
                    f"--storage-path {storage}: {parent} is a file, not a directory. "
                    "Choose a directory (it is created if missing).")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise CLIError(f"--storage-path {storage}: {parent} is not writable by "
                               "this user. Choose another directory.")
            return


#: Open lock files of this process's experiments (closing one releases its lock).
_LOCKS: Dict[str, Any] = {}


def lock_experiment(storage: str, name: str) -> None:
    """Holds an exclusive lock on experiment ``name`` under ``storage`` until this
    process exits, or raises CLIError when another process holds it: two writers
    would interleave their trials and overwrite each other's Tune state."""
    import fcntl

    lock_path = os.path.join(storage, f".{name}.lock")
    if lock_path in _LOCKS:
        return
    try:
        os.makedirs(storage, exist_ok=True)
    except OSError as e:
        raise CLIError(f"--storage-path {storage} cannot be created: {e.strerror or e}.")
    handle = open(lock_path, "a+")
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        owner = handle.read().strip() or "another process"
        handle.close()
        raise CLIError(
            f"{os.path.join(storage, name)} is in use by {owner} (lock {lock_path}); "
            "one experiment directory takes one writer. Wait for it to end, or choose "
            "another --storage-path or experiment name.")
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()}\n")
    handle.flush()
    _LOCKS[lock_path] = handle


_SIGTERM_RECEIVED = False


def _stop_on_sigterm() -> None:
    """SIGTERM stops the run as Ctrl+C does (Tune saves the experiment state and the
    trials' last checkpoints stay registered), then exits 143; by default Ray's
    driver aborted with a C++ stack dump (exit 134)."""
    import signal

    def handler(signum, frame):
        global _SIGTERM_RECEIVED
        _SIGTERM_RECEIVED = True
        signal.raise_signal(signal.SIGINT)

    signal.signal(signal.SIGTERM, handler)


def _check_trial_fits(algo_cls, exp: Dict[str, Any]) -> None:
    """Fails before Tune starts if one trial asks for more CPUs/GPUs than this Ray
    instance has: Tune would wait for them forever, printing a warning a minute.
    On a cluster named by RAY_ADDRESS (which may autoscale) it only warns."""
    import ray

    config_dict = first_variant(dict(exp.get("config") or {}))
    if exp.get("env") is not None:
        config_dict["env"] = exp["env"]
    config = algo_cls.get_default_config().update_from_dict(config_dict)
    wanted = algo_cls.default_resource_request(config).required_resources
    have = ray.cluster_resources()
    short = {k: (float(wanted[k]), float(have.get(k, 0.0))) for k in ("CPU", "GPU")
             if float(wanted.get(k, 0.0)) > float(have.get(k, 0.0)) + 1e-9}
    if not short:
        return
    what = "; ".join(f"{v[0]:g} {k}s wanted, {v[1]:g} available" for k, v in short.items())
    message = (
        f"One trial asks for more than this Ray instance has ({what}): the trial's "
        f"driver {config.num_cpus_for_main_process:g} CPU, {config.num_env_runners} env "
        f"runner(s) x {config.num_cpus_per_env_runner:g} CPU, "
        f"{config.num_learners} learner(s) x {config.num_cpus_per_learner} CPU. Lower "
        "num_cpus_per_env_runner / num_cpus_per_learner (fractions are fine), "
        "num_env_runners or num_learners, or start Ray with more (logical) CPUs: "
        "`ray start --head --num-cpus N` and RAY_ADDRESS=127.0.0.1:6379."
    )
    if os.environ.get("RAY_ADDRESS", "local") in ("", "local"):
        raise CLIError(message)
    print(f"warning: {message} Waiting in case the cluster scales up.", file=sys.stderr)


def _first_line(error: BaseException) -> str:
    # Tune wraps the trial's exception; its last line names the real cause.
    lines = [line for line in str(error).strip().splitlines() if line.strip()]
    return lines[-1] if lines else repr(error)


def agent_count_warning(label: str, exp: Dict[str, Any], config_override: Dict[str, Any],
                        stop_overridden: bool) -> Optional[str]:
    """One warning line when ``--config`` gives an MPE file's experiment another agent
    count ``N`` than the file's, else None. A warning, not an error: other counts are a
    legitimate use, but budget, batch and annealing were chosen for the file's N and
    nothing rescales them, which a user would not otherwise notice."""
    if exp.get("env") != "mpe":
        return None
    file_env = (exp.get("config") or {}).get("env_config")
    new_env = config_override.get("env_config")
    if not isinstance(file_env, dict) or not isinstance(new_env, dict) or "N" not in new_env:
        return None
    file_n, new_n = file_env.get("N"), new_env["N"]
    if isinstance(file_n, bool) or not isinstance(file_n, int) or new_n == file_n:
        return None
    shown = json.dumps(new_n)
    if stop_overridden:
        return (f"warning: the settings of {label} were tuned for N={file_n} and stay as they "
                f"are for --config's N={shown}.")
    stop = dict(exp.get("stop") or {})
    steps = stop.get("num_env_steps_sampled_lifetime")
    budget = (f"{steps:,} env steps" if len(stop) == 1 and isinstance(steps, int)
              else json.dumps(stop, sort_keys=True))
    return (f"warning: the budget ({budget}) and settings of {label} were tuned for "
            f"N={file_n} and stay as they are for --config's N={shown} (--stop-timesteps "
            "sets another budget).")


def train_file_experiments(args: argparse.Namespace) -> Dict[str, Dict[str, Any]]:
    """The experiments `rllib train file` runs: the file's, with --stop and --config
    applied (--config merged key by key into nested dicts such as env_config), each
    validated."""
    experiments = load_experiments(args.file)
    name = getattr(args, "name", None)
    if name is not None:
        if len(experiments) != 1:
            raise CLIError(f"--name renames a file's one experiment; {args.file} holds "
                           f"{len(experiments)} ({', '.join(experiments)}). Drop --name, or "
                           "split the file.")
        if not name or name.strip() != name or "/" in name or name in (".", ".."):
            raise CLIError(f"--name {name!r} is not a usable folder name; give e.g. "
                           "--name spread-lr3e-4.")
        experiments = {name: next(iter(experiments.values()))}
    stop_override = parse_json_object(args.stop, "--stop", '{"num_env_steps_sampled_lifetime": 40000}')
    timesteps = getattr(args, "stop_timesteps", None)
    if timesteps is not None:
        if timesteps < 1:
            raise CLIError(f"--stop-timesteps must be a positive number of env steps, got {timesteps}.")
        stop_override = {**stop_override, "num_env_steps_sampled_lifetime": timesteps}
    config_override = parse_json_object(args.config, "--config", '{"seed": 1}')
    for exp_name, exp in experiments.items():
        label = args.file if len(experiments) == 1 else f"{exp_name} in {args.file}"
        warning = agent_count_warning(label, exp, config_override, bool(stop_override))
        if warning:
            print(warning, file=sys.stderr, flush=True)
        if stop_override:
            exp["stop"] = stop_override
        if config_override:
            exp["config"] = deep_update(exp.get("config") or {}, config_override)
        validate_experiment(exp)
    return experiments


def cmd_train_file(args: argparse.Namespace) -> int:
    """``rllib train file``: checks every flag and experiment, then runs each one.
    Returns the worst exit status of the experiments."""
    if args.checkpoint_freq < 0:
        # Tune refuses it only inside tuner.fit(), after Ray has started.
        raise CLIError(f"--checkpoint-freq must be >= 0 (0: checkpoint only at the end), "
                       f"got {args.checkpoint_freq}.")
    check_storage_path(os.path.abspath(os.path.expanduser(args.storage_path)))
    experiments = train_file_experiments(args)
    status = 0
    for name, exp in experiments.items():
        loggers = logger_callbacks(name, args.wandb_project, args.mlflow_uri)
        exp_status, paths = run_experiment(
            name, exp, storage_path=args.storage_path,
            checkpoint_freq=args.checkpoint_freq, resume=args.resume, loggers=loggers,
        )
        status = max(status, exp_status)
        for path in paths:
            print(f"Final checkpoint: {path}", flush=True)
    return status


def cmd_reproduce(args: argparse.Namespace) -> int:
    from rllib_mappg.experiments.report import write_report
    from rllib_mappg.experiments.runner import CHECKPOINT_FREQ, StudyInterrupted, run_studies
    from rllib_mappg.experiments.spec import select

    try:
        studies = select(args.profile, tasks=args.tasks, algos=args.algos,
                         seeds=args.seeds, timesteps=args.timesteps,
                         first_seed=args.first_seed, studies=args.studies)
    except ValueError as e:
        raise CLIError(str(e))
    if args.keep_checkpoints < 0:
        raise CLIError(f"--keep-checkpoints must be >= 0 (0 keeps every checkpoint), got "
                       f"{args.keep_checkpoints}.")
    root = Path(args.storage_path or f"./results/{args.profile}")
    try:
        failed = run_studies(studies, root, printer=make_printer()(many_trials=True),
                             on_ray_started=_stop_on_sigterm,
                             keep_checkpoints=args.keep_checkpoints)
    except StudyInterrupted:
        print(f"rllib reproduce: interrupted; cells not yet started were left alone. Run "
              f"the same command again to resume (finished cells are kept, unfinished "
              f"trials continue from their last checkpoint, every "
              f"{CHECKPOINT_FREQ} iterations).", file=sys.stderr)
        return 143 if _SIGTERM_RECEIVED else 130
    except CheckpointDamagedError as e:
        raise CLIError(f"{e} Nothing was changed; move that cell's folder aside to run it again.")
    except CheckpointFormatError as e:
        # A ValueError too, but no fault of the reproduction config.
        raise CLIError(f"{e} Nothing was changed.")
    except ValueError as e:
        raise CLIError(f"Invalid reproduction config: {e}")
    metrics = {study.metric for study in studies}
    report = write_report(root, metric=metrics.pop() if len(metrics) == 1 else "eval")
    print(f"Report: {report}", flush=True)
    if failed:
        print(f"{failed} trial(s) failed; see their error.txt under {root}", file=sys.stderr)
        return 1
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from rllib_mappg.experiments.report import write_report

    try:
        report = write_report(Path(args.results), Path(args.output) if args.output else None,
                              metric=args.metric, finished_only=args.finished_only,
                              marl_eval=Path(args.marl_eval) if args.marl_eval else None,
                              add_histories=[Path(p) for p in args.add_histories or ()])
    except (FileNotFoundError, ValueError) as e:
        raise CLIError(str(e))
    print(f"Report: {report}")
    return 0


def version_text() -> str:
    """``rllib-mappg 0.2.0 (ray 2.61.0, torch 2.13.0, python 3.11.9)``, read from the
    installed distributions' metadata so that nothing heavy is imported."""
    from importlib import metadata

    import rllib_mappg

    def installed(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    return (f"rllib-mappg {rllib_mappg.__version__} (ray {installed('ray')}, "
            f"torch {installed('torch')}, python {sys.version.split()[0]})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rllib", description="MAPPG / MAPPO on Ray RLlib.")
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="Train an algorithm.")
    train_sub = train.add_subparsers(dest="train_command", required=True)
    file_p = train_sub.add_parser("file", help="Train from a tuned-example YAML file.")
    file_p.add_argument("file", help="YAML file: {name: {run, env, stop, config}}")
    file_p.add_argument("--stop", help="JSON stop criteria replacing the file's, e.g. "
                        "'{\"num_env_steps_sampled_lifetime\": 40000}'")
    file_p.add_argument("--stop-timesteps", type=int, metavar="N",
                        help="Stop after N env steps (replaces the file's stop criteria; "
                        "added to --stop's)")
    file_p.add_argument("--config", help="JSON config merged over the file's config")
    file_p.add_argument("--name", help="Experiment name, the folder under --storage-path "
                        "(default: the file's; for a file with one experiment)")
    file_p.add_argument("--storage-path", default=DEFAULT_STORAGE,
                        help=f"Where Tune writes results (default {DEFAULT_STORAGE})")
    file_p.add_argument("--checkpoint-freq", type=int, default=DEFAULT_CHECKPOINT_FREQ,
                        help="Checkpoint every N iterations, and always at the end (0: only "
                        f"at the end). Default {DEFAULT_CHECKPOINT_FREQ}; --resume continues "
                        "from the last one")
    file_p.add_argument("--resume", action="store_true",
                        help="Continue an interrupted experiment in --storage-path")
    file_p.add_argument("--wandb-project", metavar="PROJECT",
                        help="Also log to Weights & Biases (pip install 'rllib-mappg[wandb]')")
    file_p.add_argument("--mlflow-uri", metavar="URI",
                        help="Also log to MLflow at this tracking URI, e.g. ./mlruns "
                        "(pip install 'rllib-mappg[mlflow]')")
    file_p.set_defaults(func=cmd_train_file)

    from rllib_mappg.cli.evaluate import add_evaluate_arguments, cmd_evaluate

    evaluate = sub.add_parser("evaluate", help="Evaluate a checkpoint in one process.")
    add_evaluate_arguments(evaluate)
    evaluate.set_defaults(func=cmd_evaluate)

    from rllib_mappg.experiments.runner import CHECKPOINT_FREQ, KEEP_CHECKPOINTS
    from rllib_mappg.experiments.spec import ALGOS, PROFILES, TASKS

    rep = sub.add_parser("reproduce", help="Run a multi-seed comparison and write its report.")
    rep.add_argument("--profile", default="laptop", choices=sorted(PROFILES),
                     help="Budget profile (default laptop: about 1 h on 2 cores, results/laptop/)")
    rep.add_argument("--studies", nargs="+", metavar="STUDY",
                     help="Only these studies of the profile (paper: mpe, mamujoco, "
                     "ablation; its ablation repeats the mamujoco study's Walker2d MAPPG cell)")
    rep.add_argument("--tasks", nargs="+", metavar="TASK",
                     help=f"Only these tasks, from: {', '.join(TASKS)}")
    rep.add_argument("--algos", nargs="+", metavar="ALGO",
                     help=f"Only these algorithms, from: {', '.join(ALGOS)}")
    rep.add_argument("--seeds", type=int, help="Seeds per cell (default: the profile's)")
    rep.add_argument("--first-seed", type=int, default=0,
                     help="Lowest seed of every cell (default 0): with --seeds N a cell "
                     "runs seeds FIRST .. FIRST+N-1, e.g. the seeds an earlier part of a "
                     "study, whose trial folders are elsewhere, did not run")
    rep.add_argument("--timesteps", type=int, help="Env steps per trial (default: the profile's)")
    rep.add_argument("--storage-path", help="Results root (default ./results/<profile>); "
                     "running again resumes unfinished cells")
    rep.add_argument("--keep-checkpoints", type=int, default=KEEP_CHECKPOINTS, metavar="N",
                     help=f"Checkpoints each trial keeps, its newest (default "
                     f"{KEEP_CHECKPOINTS}; 0 keeps every one, written every "
                     f"{CHECKPOINT_FREQ} iterations)")
    rep.set_defaults(func=cmd_reproduce)

    report = sub.add_parser("report", help="Regenerate tables and figures from saved results.")
    report.add_argument("results", help="A folder of Tune trials: the --storage-path of `rllib "
                        "reproduce` or `rllib train file` (runs and sweeps), or an earlier "
                        "report's folder")
    report.add_argument("--output", help="Where to write the report (default: the results root)")
    report.add_argument("--finished-only", action="store_true",
                        help="Score only trials that reached their stop criterion (others "
                             "are named on stderr and left out)")
    report.add_argument("--metric", default="eval", choices=["eval", "train"],
                        help="Score greedy evaluations (eval, default) or the training "
                        "iterations' team return (train, the official MAPPO code's logged "
                        "convention)")
    report.add_argument("--marl-eval", metavar="FILE.json",
                        help="Also write the histories as marl-eval's raw-data JSON (the "
                        "format BenchMARL and EPyMARL results come in)")
    report.add_argument("--add-histories", nargs="+", metavar="FILE.csv",
                        help="Earlier reports' <study>_<metric>_histories.csv: their seeds "
                        "are added where the trials under the results folder lack them (a "
                        "study run in parts, on several machines)")
    report.set_defaults(func=cmd_report)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CLIError as e:
        print(f"rllib: error: {e}", file=sys.stderr)
        return 2

