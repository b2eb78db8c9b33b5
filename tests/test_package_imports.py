"""The package's import graph: no module imports, directly or through others, a
module that imports it back (deferred imports inside functions count too: they
only hide a circle until someone moves them), and shared names live in a leaf."""

import ast
from pathlib import Path
from typing import Dict, List, Set

PACKAGE = Path(__file__).resolve().parent.parent / "rllib_mappg"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> Dict[str, Set[str]]:
    """Module -> the package modules it imports (``from m import x`` names m.x where
    x is a submodule, else m)."""
    paths = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: Dict[str, Set[str]] = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps: Set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in paths else base
                           for a in node.names]
            else:
                continue
            deps.update(t for t in targets if t in paths and t != name)
        graph[name] = deps
    return graph


def cycles(graph: Dict[str, Set[str]]) -> List[List[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    found: List[List[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_sees_a_circle_through_three_modules():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_circle():
    graph = import_graph()
    assert "rllib_mappg.algorithms.mappg.mappg" in graph and graph["rllib_mappg.algorithms.mappg.mappg"]
    assert cycles(graph) == [], "modules that import each other (move the shared names to rllib_mappg/names.py)"


def test_names_module_is_a_leaf():
    tree = ast.parse((PACKAGE / "names.py").read_text())
    assert not [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]


def test_moved_modules_keep_their_old_paths_for_older_checkpoints():
    import importlib
    import pickle

    moved = {
        "rllib_mappg.mappg": "rllib_mappg.algorithms.mappg.mappg",
        "rllib_mappg.mappg_learner": "rllib_mappg.algorithms.mappg.mappg_learner",
        "rllib_mappg.maddpg": "rllib_mappg.algorithms.maddpg.maddpg",
        "rllib_mappg.torch.mappg_torch_learner": "rllib_mappg.algorithms.mappg.torch.mappg_torch_learner",
        "rllib_mappg.torch.mappg_torch_rl_module": "rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module",
        "rllib_mappg.torch.centralised_critic_torch_rl_module":
            "rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module",
        "rllib_mappg.torch.model_config": "rllib_mappg.algorithms.mappg.torch.model_config",
        "rllib_mappg.torch.maddpg_torch_learner": "rllib_mappg.algorithms.maddpg.torch.maddpg_torch_learner",
        "rllib_mappg.torch.maddpg_torch_rl_module":
            "rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module",
    }
    for old, new in moved.items():
        assert importlib.import_module(old) is importlib.import_module(new), old
    # What an older checkpoint's pickle holds: classes named by their old module.
    new_mappg = importlib.import_module("rllib_mappg.algorithms.mappg.mappg")
    assert pickle.loads(b"crllib_mappg.mappg\nMAPPGConfig\n.") is new_mappg.MAPPGConfig
    actor = pickle.loads(b"crllib_mappg.torch.mappg_torch_rl_module\nMAPPGActorTorchRLModule\n.")
    assert actor.__module__ == "rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module"
