"""The YAML forms of Tune's search spaces, read in one place.

A tuned-example ``config`` may hold, at any depth, ``{grid_search: [a, b]}`` (Tune's
own form) or one of ``{choice: [a, b]}``, ``{uniform: [low, high]}``,
``{loguniform: [low, high]}``, ``{randint: [low, high]}`` (``randint``'s high is
exclusive, as in Tune). :func:`find_search_spaces` walks a config once; the CLI
turns what it finds into Tune domains, into the variants it validates before Ray
starts, and into the trial count that decides how progress lines are labelled.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Dict, List, Tuple

from rllib_mappg.cli_common import CLIError

#: The YAML sampler forms besides ``grid_search``.
SAMPLERS = ("choice", "uniform", "loguniform", "randint")

#: Keys from the config's top to a value.
KeyPath = Tuple[str, ...]


@dataclass(frozen=True)
class SearchSpace:
    """One search space of a config: where it sits, its form and its arguments."""

    path: KeyPath
    kind: str
    args: List[Any]

    def first(self) -> Any:
        """The value validated first: the first grid value or choice, the low bound."""
        if self.kind == "randint":
            return int(self.args[0])
        return self.args[0]

    def others(self) -> List[Any]:
        """The further values validated one at a time: the other grid values or
        choices, the samplers' upper bound (randint's highest integer)."""
        if self.kind in ("grid_search", "choice"):
            return list(self.args[1:])
        return [int(self.args[1]) - 1 if self.kind == "randint" else self.args[1]]

    def domain(self) -> Any:
        """What Tune's param_space takes: the grid as written, else a Tune domain."""
        if self.kind == "grid_search":
            return {"grid_search": list(self.args)}
        from ray import tune

        if self.kind == "choice":
            return tune.choice(list(self.args))
        return getattr(tune, self.kind)(*self.args)

    def trials(self) -> int:
        """Trials per sample it makes: the grid's size; 2 for any sampler ("many")."""
        return len(self.args) if self.kind == "grid_search" else 2


def _space_of(value: Any, path: KeyPath):
    if not isinstance(value, dict):
        return None
    if "grid_search" in value:
        return SearchSpace(path, "grid_search", list(value["grid_search"]))
    if len(value) == 1:
        (kind,) = value
        if kind in SAMPLERS:
            args = value[kind]
            if kind == "choice":
                return SearchSpace(path, kind, list(args))
            if not (isinstance(args, list) and len(args) == 2):
                raise CLIError(f"config.{'.'.join(path)}: {{{kind}: [low, high]}} needs two "
                               f"numbers, got {args!r}.")
            return SearchSpace(path, kind, list(args))
    return None


def find_search_spaces(config: Dict[str, Any], prefix: KeyPath = ()) -> List[SearchSpace]:
    """Every search space in ``config``, depth first in key order.

    Raises:
        CLIError: a sampler without its two bounds; the message names the key.
    """
    found: List[SearchSpace] = []
    for key, value in config.items():
        path = prefix + (key,)
        space = _space_of(value, path)
        if space is not None:
            found.append(space)
        elif isinstance(value, dict):
            found.extend(find_search_spaces(value, path))
    return found


def set_path(config: Dict[str, Any], path: KeyPath, value: Any) -> Dict[str, Any]:
    """A copy of ``config`` with the value at ``path`` replaced (dicts copied on the way)."""
    out = dict(config)
    if len(path) == 1:
        out[path[0]] = value
    else:
        out[path[0]] = set_path(dict(out.get(path[0]) or {}), path[1:], value)
    return out


def get_path(config: Dict[str, Any], path: KeyPath) -> Any:
    for key in path:
        config = config[key]
    return config


def resolve_search_spaces(config: Dict[str, Any]) -> Dict[str, Any]:
    """``config`` as Tune's param_space: the sampler forms as Tune domains (a new
    dict throughout: ``config`` is left as it is)."""
    config = copy.deepcopy(config)
    for space in find_search_spaces(config):
        config = set_path(config, space.path, space.domain())
    return config


def first_variant(config: Dict[str, Any]) -> Dict[str, Any]:
    """``config`` with every search space at its first value (a new dict throughout)."""
    config = copy.deepcopy(config)
    for space in find_search_spaces(config):
        config = set_path(config, space.path, space.first())
    return config


def variants_to_validate(config: Dict[str, Any]) -> List[Tuple[KeyPath, Dict[str, Any]]]:
    """The first variant (path ``()``), then, for each other value a search space
    may take, the first variant with that one value changed (its path)."""
    spaces = find_search_spaces(config)
    first = first_variant(config)
    return [((), first)] + [(space.path, set_path(first, space.path, value))
                            for space in spaces for value in space.others()]


def count_trials(config: Dict[str, Any]) -> int:
    """Trials per sample: the product of the grids' sizes (2 for any sampler)."""
    n = 1
    for space in find_search_spaces(config):
        n *= space.trials()
    return n
