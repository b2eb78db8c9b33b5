"""The progress line ``rllib train`` prints per iteration and trial.

The common fields (iteration, env steps, share of the stop budget with an ETA, team
return) are here; each algorithm class supplies its own (``progress_parts``).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Dict, Optional


def fmt(value: Any, spec: str = ".1f") -> str:
    """``value`` formatted with ``spec``; "-" for a missing or NaN figure."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return "-"
    return "-" if math.isnan(value) else format(value, spec)


#: Stop criteria that count up from 0, so the share reached says how far a run is.
PROGRESS_COUNTERS = {"num_env_steps_sampled_lifetime": "env steps", "training_iteration": "iterations",
                     "time_total_s": "s"}


def _clock(seconds: float) -> str:
    seconds = int(round(max(seconds, 0.0)))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"


def _count(value: float) -> str:
    for size, suffix in ((1e6, "M"), (1e3, "k")):
        if value >= size:
            return f"{value / size:g}{suffix}"
    return f"{value:g}"


def progress_text(result: Dict[str, Any], stop: Optional[Dict[str, Any]]) -> str:
    """How far a trial is towards its stop criteria: "12.5% of 2M env steps |
    elapsed 0:01:05, ETA 0:07:35", from the counter criterion closest to its limit
    (Tune stops at the first one reached; thresholds on returns have no share).
    "elapsed 0:01:05" alone where no counter criterion is set."""
    elapsed = float(result.get("time_total_s") or 0.0)
    best = None
    for key, label in PROGRESS_COUNTERS.items():
        limit = (stop or {}).get(key)
        if isinstance(limit, (int, float)) and not isinstance(limit, bool) and limit > 0:
            share = min(float(result.get(key) or 0.0) / limit, 1.0)
            if best is None or share > best[0]:
                best = (share, limit, label)
    if best is None:
        return f"elapsed {_clock(elapsed)}"
    share, limit, label = best
    eta = f", ETA {_clock(elapsed * (1 - share) / share)}" if share > 0 else ""
    return f"{100 * share:.1f}% of {_count(limit)} {label} | elapsed {_clock(elapsed)}{eta}"


def iteration_line(result: Dict[str, Any], stop: Optional[Dict[str, Any]] = None,
                   algorithm: Optional[str] = None) -> str:
    """One human-readable line per training iteration (with the share of ``stop``
    reached, the time elapsed and an ETA when the stop criteria are given); the
    algorithm's own fields come from its class's ``progress_parts`` (``algorithm``:
    its trainable name; None or another name: told by its result key)."""
    from rllib_mappg.names import MADDPG_RESULTS, TEAM_RETURN_KEY
    from rllib_mappg.registry import ALGORITHMS, algorithm_class

    env = result.get("env_runners", {})
    parts = [
        f"iter {result.get('training_iteration', '?'):>4}",
        f"env steps {int(result.get('num_env_steps_sampled_lifetime', 0)):>9}",
    ]
    if stop is not None:
        parts.append(progress_text(result, stop))
    parts += [
        f"team return {fmt(env.get(TEAM_RETURN_KEY)):>8}",
        f"(sum over agents {fmt(env.get('episode_return_mean'))})",
        f"ep len {fmt(env.get('episode_len_mean'), '.0f')}",
    ]
    if algorithm not in ALGORITHMS:
        # Not one of the package's trainables (or not given): told by the result.
        algorithm = "MADDPG" if result.get(MADDPG_RESULTS) is not None else "MAPPG"
    return " | ".join(parts + algorithm_class(algorithm).progress_parts(result))


def make_printer():
    """Tune's callback class that prints ``iteration_line`` per trial result (built on
    first use: importing Tune is slow)."""
    from ray.tune import Callback

    class IterationPrinter(Callback):
        """Prints ``iteration_line`` per result; with many trials, each line starts
        with the trial's searched values (``[aux_interval=2 seed=0]``)."""

        def __init__(self, many_trials: bool, stop: Optional[Dict[str, Any]] = None):
            self.many_trials = many_trials
            self.stop = stop

        def on_trial_result(self, iteration, trials, trial, result, **info):
            prefix = f"[{trial_label(trial)}] " if self.many_trials else ""
            # A dict stop reaches each trial as its stopping_criterion (a reproduction's
            # cells differ in budget); the run's own stop where Tune keeps none.
            stop = getattr(trial, "stopping_criterion", None) or self.stop
            print(prefix + iteration_line(result, stop, getattr(trial, "trainable_name", None)),
                  flush=True)

        def on_trial_error(self, iteration, trials, trial, **info):
            print(f"[{trial.trial_id}] trial failed: see {trial.local_path}/error.txt",
                  file=sys.stderr, flush=True)

    return IterationPrinter


def trial_label(trial: Any) -> str:
    """A trial's searched values, ``aux_interval=2 env_config.N=6``, or its id where
    nothing was searched (repeated samples)."""
    params = getattr(trial, "evaluated_params", None) or {}
    values = " ".join(f"{key.replace('/', '.')}={value:g}" if isinstance(value, float)
                      else f"{key.replace('/', '.')}={value}" for key, value in params.items())
    return values or trial.trial_id
