"""Private RLlib (and Tune) names are used only in ``rllib_mappg/rllib_internals/``.

For every class of the package that subclasses an RLlib class, the private names of
its RLlib bases (their methods and the ``self._x`` attributes their code assigns)
may appear on ``self`` only as the package's own overrides (``def _sample`` and its
``super()._sample(...)``); reading or writing the bases' private state goes through
``rllib_internals``. Private names imported from ``ray`` count too.
"""

import ast
import importlib
import inspect
import textwrap
from pathlib import Path
from typing import Dict, List, Set

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "rllib_mappg"
INTERNALS = PACKAGE / "rllib_internals"


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _private_names_of(base: type, cache: Dict[type, Set[str]]) -> Set[str]:
    """An RLlib class's private methods and the private attributes its code assigns."""
    if base not in cache:
        names = {n for n in vars(base) if _is_private(n)}
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(base)))
        except (OSError, TypeError, SyntaxError):
            tree = None
        for node in ast.walk(tree) if tree is not None else ():
            if (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                    and _is_private(node.attr)):
                names.add(node.attr)
        cache[base] = names
    return cache[base]


def _rllib_private_names(cls: type, cache: Dict[type, Set[str]]) -> Set[str]:
    return set().union(*(_private_names_of(b, cache) for b in cls.__mro__[1:]
                         if b.__module__.startswith("ray.")), set())


def _allowed_names(cls: type) -> Set[str]:
    """Private methods the package's own classes in ``cls``'s MRO define (overrides,
    and calls to them), and RLlib's marked extension points
    (``@OverrideToImplementCustomLogic``: ``RLModule._forward_inference`` and the like)."""
    allowed: Set[str] = set()
    for b in cls.__mro__:
        for name, value in vars(b).items():
            if not _is_private(name):
                continue
            if not b.__module__.startswith("ray.") or hasattr(value, "__is_overridden__"):
                allowed.add(name)
    return allowed


def _is_super_call(node: ast.AST) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id == "super")


def _package_files():
    return [p for p in sorted(PACKAGE.rglob("*.py")) if INTERNALS not in p.parents]


def private_rllib_uses(paths=None, module_of=None) -> List[str]:
    """``file:line name`` for every private RLlib name used in ``paths`` (default: the
    package outside rllib_internals); ``module_of(path)``: the imported module."""
    module_of = module_of or (lambda p: importlib.import_module(_module_name(p)))
    cache: Dict[type, Set[str]] = {}
    found: List[str] = []
    for path in paths or _package_files():
        tree = ast.parse(path.read_text())
        rel = path.name if PACKAGE not in path.parents else path.relative_to(PACKAGE.parent)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ray"):
                found += [f"{rel}:{node.lineno} {a.name}" for a in node.names if _is_private(a.name)]
        classes = [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
        if not classes:
            continue
        module = module_of(path)
        for cls_node in classes:
            cls = getattr(module, cls_node.name, None)
            if not isinstance(cls, type):
                continue
            private = _rllib_private_names(cls, cache) - _allowed_names(cls)
            for node in ast.walk(cls_node):
                if (isinstance(node, ast.Attribute) and node.attr in private
                        and not _is_super_call(node.value)
                        and isinstance(node.value, ast.Name) and node.value.id == "self"):
                    found.append(f"{rel}:{node.lineno} self.{node.attr}")
    return found


def test_private_rllib_names_only_in_rllib_internals():
    uses = private_rllib_uses()
    assert not uses, (
        "Private RLlib attributes used outside rllib_mappg/rllib_internals/ (add a named "
        "function there, with why it is needed, and call it):\n  " + "\n  ".join(uses))


def test_the_check_finds_a_private_use(tmp_path):
    # The check itself: a learner subclass that reads Learner._params is reported,
    # its override of _make_batch_if_necessary (calling super()'s) is not.
    import rllib_mappg.algorithms.mappg.mappg_learner as mod

    probe = tmp_path / "probe.py"
    probe.write_text(Path(mod.__file__).read_text() + (
        "\n\nclass Probe(MAPPGLearner):\n"
        "    def peek(self):\n        return self._params\n"
        "    def _make_batch_if_necessary(self, data):\n"
        "        return super()._make_batch_if_necessary(data)\n"))
    module = type(mod)("probe")
    exec(compile(probe.read_text(), str(probe), "exec"), module.__dict__)
    uses = private_rllib_uses([probe], lambda p: module)
    line = probe.read_text().splitlines().index("        return self._params") + 1
    assert [u for u in uses if "_params" in u] == [f"probe.py:{line} self._params"]
    assert not [u for u in uses if "_make_batch_if_necessary" in u]


@pytest.mark.parametrize("module", ["learner", "env_runner", "connectors", "algorithm", "envs"])
def test_each_internals_module_names_the_checked_release(module):
    import rllib_mappg.rllib_internals as internals

    text = (INTERNALS / f"{module}.py").read_text()
    assert f"checked against RLlib {internals.CHECKED_AGAINST}" in " ".join(text.split())


def _rllib_private_keys() -> Set[str]:
    """Private string keys of RLlib's connector pipelines and learner (the
    ``shared_data`` flags its pieces set for each other, e.g.
    ``"_added_loss_mask_for_valid_episode_ts"``; an f-string's leading text such as
    ``"_zero_padded_for_mid="`` counts as a key prefix)."""
    import re

    import ray.rllib

    root = Path(ray.rllib.__file__).parent
    key = re.compile(r"_[a-z][a-z0-9_]*=?$")
    keys: Set[str] = set()
    for path in [*(root / "connectors").rglob("*.py"), root / "core" / "learner" / "learner.py"]:
        # An f-string's text parts are Constant nodes of their own: walk reaches them.
        keys.update(node.value for node in ast.walk(ast.parse(path.read_text()))
                    if isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and key.match(node.value))
    return keys


def private_rllib_keys_used(paths=None) -> List[str]:
    """``file:line 'key'`` for every string (or f-string start) in ``paths`` (default:
    the package outside rllib_internals) that is one of RLlib's private keys."""
    keys = _rllib_private_keys()
    found: List[str] = []
    for path in paths or _package_files():
        rel = path.name if PACKAGE not in path.parents else path.relative_to(PACKAGE.parent)
        hits = sorted({(node.lineno, node.value) for node in ast.walk(ast.parse(path.read_text()))
                       if isinstance(node, ast.Constant) and isinstance(node.value, str)
                       and node.value in keys})
        found += [f"{rel}:{line} {value!r}" for line, value in hits]
    return found


def test_private_rllib_keys_only_in_rllib_internals():
    uses = private_rllib_keys_used()
    assert not uses, (
        "Private RLlib shared-data keys used outside rllib_mappg/rllib_internals/ (add a "
        "named function there, with why it is needed, and call it):\n  " + "\n  ".join(uses))


def test_the_key_check_finds_a_private_key(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text('def f(shared_data, mid):\n'
                     '    shared_data["_added_loss_mask_for_valid_episode_ts"] = True\n'
                     '    return shared_data.get(f"_zero_padded_for_mid={mid}"), "_our_own_key"\n')
    assert private_rllib_keys_used([probe]) == [
        "probe.py:2 '_added_loss_mask_for_valid_episode_ts'", "probe.py:3 '_zero_padded_for_mid='"]
