"""Allowed values of every numeric and switch option, checked before anything is built.

RLlib's ``AlgorithmConfig.validate()`` lets ``lr: -1``, ``gamma: 1.5``,
``num_epochs: 0`` or ``train_batch_size_per_learner: 0`` through (the last one trains
on empty batches forever, checkpointing as it goes), and a wrong type such as
``entropy_coeff: "high"`` fails only inside a trial, after Tune has written the
experiment directory. Each algorithm config lists its options here as
``{name: Range}`` and ``check_ranges`` raises one ``ValueError`` naming the key, the
value and what is allowed.

Pure Python (no torch, no RLlib), so the CLI and docs can read the tables cheaply.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

#: numpy's ``np.random.seed`` takes seeds in [0, 2**32); RLlib hands it ``seed`` (the
#: algorithm, each learner) and ``seed`` plus an offset (each env runner).
SEED_LIMIT = 2**32
#: What RLlib adds to the seed of an evaluation env runner, besides its index.
EVALUATION_SEED_OFFSET = 1_000_000


@dataclass(frozen=True)
class Range:
    """What one option may hold.

    kind: "int", "float" (any real number, ints included), "bool", or "lr" (a float,
        or RLlib's piecewise schedule ``[[timestep, value], ...]``).
    low, high: bounds (None: unbounded); ``low_open`` / ``high_open`` exclude them.
    none_ok: None is allowed (RLlib's "not set", e.g. ``minibatch_size: None``).
    also: other literal values allowed besides the kind (e.g. ``"auto"``).
    """

    kind: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    none_ok: bool = False
    also: Sequence[Any] = ()

    def describe(self) -> str:
        """The allowed values in words, e.g. "an int >= 1 or None"."""
        noun = {"int": "an int", "float": "a finite number", "bool": "true or false",
                "lr": "a finite number"}[self.kind]
        low, high = _bound_text(self.low), _bound_text(self.high)
        bounds = []
        if self.low is not None:
            bounds.append(f"{'>' if self.low_open else '>='} {low}")
        if self.high is not None:
            bounds.append(f"{'<' if self.high_open else '<='} {high}")
        if self.low is not None and self.high is not None:
            noun += f" in {'(' if self.low_open else '['}{low}, {high}" \
                    f"{')' if self.high_open else ']'}"
        elif bounds:
            noun += " " + bounds[0]
        if self.kind == "lr":
            noun += (", or a schedule [[0, value], [timestep, value], ...] of such "
                     "numbers (timesteps increasing)")
        extras = [repr(v) for v in self.also] + (["None"] if self.none_ok else [])
        return noun + (f" (or {' or '.join(extras)})" if extras else "")

    def allows(self, value: Any) -> bool:
        if value is None:
            return self.none_ok
        if any(value == v and type(value) is type(v) for v in self.also):
            return True
        if self.kind == "bool":
            return isinstance(value, bool)
        if self.kind == "lr" and isinstance(value, (list, tuple)):
            return _is_schedule(value, self)
        return self._number_ok(value)

    def _number_ok(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        if self.kind == "int" and not isinstance(value, numbers.Integral):
            return False
        value = float(value)
        if not math.isfinite(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            return False
        return True


def _bound_text(bound: Optional[float]) -> str:
    # :g would print 2**32 as 4.29497e+09, which reads as a different limit.
    if bound is None:
        return ""
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


def _is_schedule(value: Sequence[Any], rng: Range) -> bool:
    # RLlib's Scheduler: [[0, v0], [t1, v1], ...], timesteps from 0 upwards.
    if not value:
        return False
    last_t = -1.0
    for i, pair in enumerate(value):
        if not (isinstance(pair, (list, tuple)) and len(pair) == 2):
            return False
        t, v = pair
        if not Range("int", low=0)._number_ok(t) or t < last_t or (i == 0 and t != 0):
            return False
        if not Range("float", low=rng.low, low_open=rng.low_open)._number_ok(v):
            return False
        last_t = t
    return True


#: Options every algorithm config of this package inherits from RLlib's
#: AlgorithmConfig (training, sampling and resources), with what is allowed.
COMMON_RANGES: Dict[str, Range] = {
    "lr": Range("lr", low=0),
    "gamma": Range("float", low=0, high=1, low_open=True),
    "grad_clip": Range("float", low=0, low_open=True, none_ok=True),
    "train_batch_size_per_learner": Range("int", low=1),
    "num_epochs": Range("int", low=1),
    "minibatch_size": Range("int", low=1, none_ok=True),
    "shuffle_batch_per_epoch": Range("bool"),
    "num_env_runners": Range("int", low=0),
    "num_envs_per_env_runner": Range("int", low=1),
    "num_cpus_per_env_runner": Range("float", low=0),
    "num_gpus_per_env_runner": Range("float", low=0),
    "num_learners": Range("int", low=0),
    "num_cpus_for_main_process": Range("float", low=0),
    "num_cpus_per_learner": Range("float", low=0, also=("auto",)),
    "num_gpus_per_learner": Range("float", low=0),
    "rollout_fragment_length": Range("int", low=1, also=("auto",)),
    "sample_timeout_s": Range("float", low=0, low_open=True, none_ok=True),
    "seed": Range("int", low=0, high=SEED_LIMIT, high_open=True, none_ok=True),
    "evaluation_interval": Range("int", low=1, none_ok=True),
    "evaluation_duration": Range("int", low=1, also=("auto",)),
    "evaluation_num_env_runners": Range("int", low=0),
    "min_time_s_per_iteration": Range("float", low=0, none_ok=True),
    "min_env_steps_per_iteration": Range("int", low=0, none_ok=True),
    "torch_threads_per_learner": Range("int", low=1, none_ok=True, also=("auto",)),
    "use_lean_env_runner": Range("bool"),
    "share_policy": Range("bool"),
}


def check_ranges(config: Any, ranges: Mapping[str, Range], name: str) -> None:
    """Raises ValueError for the first option of ``config`` outside its range.

    The message names the option, its value and the allowed values, e.g.
    ``Invalid MAPPGConfig: gamma must be a finite number in (0, 1], got 1.5.``
    Options the config does not have are skipped.
    """
    for key, rng in ranges.items():
        if not hasattr(config, key):
            continue
        value = getattr(config, key)
        if not rng.allows(value):
            hint = ""
            if isinstance(value, str) and rng.kind in ("int", "float", "lr"):
                try:
                    float(value)
                    # PyYAML reads 7e-4 (no dot) as text.
                    hint = f" Write it as a number, e.g. {float(value)!r} (YAML reads {value} as text)."
                except ValueError:
                    pass
            raise ValueError(
                f"Invalid {name}: {key} must be {rng.describe()}, got {value!r}.{hint}")


def check_seed(config: Any, name: str) -> None:
    """Raises ValueError where RLlib would hand numpy a seed of 2**32 or more.

    RLlib seeds env runner k with ``seed + k`` and, when the config evaluates
    (``evaluation_interval`` set), evaluation env runner k with
    ``seed + 1_000_000 + k``; numpy refuses those inside a started trial, so a seed
    just below 2**32 passes the range check and fails only after Ray has started.
    A seed that is not an int is left to ``check_ranges``.
    """
    seed = getattr(config, "seed", None)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        return
    offsets = [("env runner", int(getattr(config, "num_env_runners", 0) or 0))]
    if getattr(config, "evaluation_interval", None):
        eval_runners = int(getattr(config, "evaluation_num_env_runners", 0) or 0)
        offsets.append(("evaluation env runner", EVALUATION_SEED_OFFSET + eval_runners))
    what, offset = max(offsets, key=lambda item: item[1])
    if seed + offset >= SEED_LIMIT:
        raise ValueError(
            f"Invalid {name}: seed must be <= {SEED_LIMIT - 1 - offset} with this config, got "
            f"{seed}: RLlib seeds numpy with seed + {offset} in its last {what}, and numpy "
            f"takes seeds < 2**32.")


def first_non_finite(value: Any, path: str) -> Optional[Tuple[str, float]]:
    """(key path, value) of the first inf or nan in ``value``, or None.

    Dicts, lists and tuples are walked in order; ``path`` names ``value`` itself and
    grows by ``.key`` and ``[index]``, e.g. ``config.model_config.hidden[0]``.
    """
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        return None if math.isfinite(value) else (path, float(value))
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if isinstance(k, str) else f"{path}[{k!r}]", v)
                 for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for child_path, child in items:
        found = first_non_finite(child, child_path)
        if found is not None:
            return found
    return None


def options_table(ranges: Mapping[str, Range]) -> Dict[str, str]:
    """{option: allowed values in words}, for docs and error hints."""
    return {key: rng.describe() for key, rng in ranges.items()}
