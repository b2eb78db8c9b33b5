"""Reads tuned-example YAML files: ``{name: {base?, run, env, stop, config, num_samples?}}``.

A file may name another as its ``base:`` (a path relative to the file itself), so a
MAPPO, quick or sweep file states only what it changes: the experiment is the base
file's one experiment with this file's keys laid over it. ``config`` is merged key
by key, nested mappings too (``env_config``, ``model_config``), except that a search
space (``{grid_search: [...]}``, ``{choice: [...]}``, ...) replaces whatever was there;
``run``, ``env``, ``stop`` and ``num_samples`` replace the base's whole. Bases may
chain. Torch-free and RLlib-free: the CLI's ``--help`` and the reproduction spec read
files through here.
"""

from __future__ import annotations

import posixpath
from pathlib import Path
from typing import Any, Dict, Tuple, Union

import yaml

#: Keys of one experiment in a tuned-example file.
EXPERIMENT_KEYS = ("base", "run", "env", "stop", "config", "num_samples")
#: YAML forms of Tune's search spaces, each a one-key mapping: ``{grid_search: [a, b]}``,
#: ``{choice: [a, b]}``, ``{uniform: [low, high]}``, ``{loguniform: [low, high]}``,
#: ``{randint: [low, high]}``.
SEARCH_SPACE_KEYS = ("grid_search", "choice", "uniform", "loguniform", "randint")


class ExperimentFileError(ValueError):
    """A tuned-example file that cannot be read: says which file and what to change."""


class _DuplicateKey(Exception):
    def __init__(self, key: Any, first: Any, second: Any, top_level: bool) -> None:
        super().__init__(key)
        self.key, self.top_level = key, top_level
        if first.line == second.line:
            # A flow mapping, {N: 3, N: 4}: the line alone would not tell them apart.
            self.where = f"line {first.line + 1}, columns {first.column + 1} and {second.column + 1}"
        else:
            self.where = f"lines {first.line + 1} and {second.line + 1}"


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key repeated in one mapping: PyYAML keeps the last
    one, so a second ``lr`` or a second experiment of the same name silently wins."""

    def construct_document(self, node):
        self._document_root = node
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first: Dict[Any, Any] = {}
            for key_node, _ in node.value:
                # `<<: *anchor` merges keys on purpose; the mapping's own keys override them.
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    earlier = first.setdefault(key, key_node)
                except TypeError:
                    continue  # an unhashable key: SafeLoader's own error names it
                if earlier is not key_node:
                    raise _DuplicateKey(key, earlier.start_mark, key_node.start_mark,
                                        node is getattr(self, "_document_root", None))
        return super().construct_mapping(node, deep=deep)


def is_search_space(value: Any) -> bool:
    """Whether ``value`` is one of the YAML search-space forms (one-key mappings)."""
    return isinstance(value, dict) and len(value) == 1 and next(iter(value)) in SEARCH_SPACE_KEYS


def deep_update(base: Dict[str, Any], update: Dict[str, Any]) -> Dict[str, Any]:
    """``base`` with ``update`` merged in key by key (nested mappings merged, search
    spaces and everything else replaced); ``base`` itself is not changed."""
    merged = dict(base)
    for key, value in update.items():
        if (isinstance(value, dict) and isinstance(merged.get(key), dict)
                and not is_search_space(value) and not is_search_space(merged[key])):
            merged[key] = deep_update(merged[key], value)
        else:
            merged[key] = value
    return merged


# A file is addressed as (root, posix path under root): a filesystem file as ("/", its
# absolute path), a packaged tuned example as (importlib.resources root, its name), so
# that `base:` resolves the same way inside a wheel, where files need not be Paths.
_Root = Union[Path, Any]


def _open(root: _Root, rel: str):
    node = root
    for part in rel.split("/"):
        if part:
            node = node / part
    return node


def _read(root: _Root, rel: str, shown: str) -> Dict[str, Any]:
    node = _open(root, rel)
    if not node.is_file():
        raise ExperimentFileError(f"No such file: {shown}")
    try:
        data = yaml.load(node.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise ExperimentFileError(f"{shown} is not valid YAML: {e}")
    except _DuplicateKey as e:
        if e.top_level:
            raise ExperimentFileError(
                f"{shown}: experiment name {e.key!r} is used twice ({e.where}); only the last "
                "would run. Give each experiment its own name.")
        raise ExperimentFileError(
            f"{shown}: key {e.key!r} appears twice in one mapping ({e.where}); only the last "
            "would count. Remove one of them.")
    if not isinstance(data, dict) or not data:
        raise ExperimentFileError(
            f"{shown} must map an experiment name to {{run, env, stop, config}}, e.g.\n"
            "  my-run:\n    run: MAPPG\n    env: mpe\n    stop: {training_iteration: 10}\n"
            "    config: {env_config: {scenario: simple_spread_v3}}\n"
            "or name a base file and state what differs:\n"
            "  my-run:\n    base: mappg_spread.yaml\n    config: {lr: 0.0003}"
        )
    for name, exp in data.items():
        if not isinstance(exp, dict):
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} must be a mapping, got {type(exp).__name__}.")
        unknown = set(exp) - set(EXPERIMENT_KEYS)
        if unknown:
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} has unknown key(s) {sorted(unknown)}; valid: "
                f"{', '.join(EXPERIMENT_KEYS)}."
            )
        if "config" in exp and not isinstance(exp["config"] or {}, dict):
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} has config of type "
                f"{type(exp['config']).__name__}; it must be a mapping of option: value.")
    return data


def _resolve(root: _Root, rel: str, shown: str, chain: Tuple[str, ...]) -> Dict[str, Dict[str, Any]]:
    data = _read(root, rel, shown)
    resolved = {}
    for name, exp in data.items():
        if "base" not in exp:
            resolved[name] = exp
            continue
        base = exp["base"]
        if not isinstance(base, str) or not base.strip():
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} has base: {base!r}; give the base file's path "
                "relative to this file, e.g. base: mappg_spread.yaml")
        base_rel = posixpath.normpath(posixpath.join(posixpath.dirname(rel), base))
        base_shown = posixpath.normpath(posixpath.join(posixpath.dirname(shown), base))
        if base_rel.startswith("..") or posixpath.isabs(base):
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} has base: {base!r}, outside the folder the "
                "tuned examples are read from; name a file beside this one or below it.")
        if base_rel in chain:
            raise ExperimentFileError(
                f"{shown}: base files form a loop ({' -> '.join(chain + (base_rel,))}); "
                "one of them must state its experiment without a base.")
        try:
            parents = _resolve(root, base_rel, base_shown, chain + (base_rel,))
        except ExperimentFileError as e:
            raise ExperimentFileError(f"{e} (the base of experiment {name!r} in {shown})") from None
        if len(parents) != 1:
            raise ExperimentFileError(
                f"{shown}: experiment {name!r} has base {base!r}, which holds "
                f"{len(parents)} experiments ({', '.join(parents)}); a base file must hold one.")
        (parent,) = parents.values()
        merged = {key: value for key, value in parent.items() if key != "config"}
        merged.update({key: value for key, value in exp.items() if key not in ("base", "config")})
        merged["config"] = deep_update(parent.get("config") or {}, exp.get("config") or {})
        resolved[name] = merged
    return resolved


def load_experiment_file(path: Union[str, Path]) -> Dict[str, Dict[str, Any]]:
    """The experiments of a tuned-example file on disk, bases resolved.

    Raises:
        ExperimentFileError: a missing or malformed file (or base), an unknown key, a
            base loop; the message names the file and what to change.
    """
    absolute = Path(path).expanduser().absolute()
    rel = absolute.as_posix().lstrip("/")
    return _resolve(Path(absolute.anchor), rel, str(path), (rel,))


def load_packaged_experiment(root: Any, name: str) -> Dict[str, Any]:
    """The one experiment of a packaged tuned example ``name`` (a posix path under the
    importlib.resources folder ``root``), bases resolved."""
    experiments = _resolve(root, name, f"tuned_examples/{name}", (name,))
    if len(experiments) != 1:
        raise ExperimentFileError(
            f"tuned_examples/{name} holds {len(experiments)} experiments; expected one.")
    (experiment,) = experiments.values()
    return experiment

