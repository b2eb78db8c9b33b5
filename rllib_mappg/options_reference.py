"""docs/options.md, generated from the config classes.

Every option that ``MAPPGConfig`` and ``MADDPGConfig`` add over RLlib's
``AlgorithmConfig``, the RLlib options they change or check or that the tuned
examples set, the ``model_config`` keys of their networks and the ``env_config`` keys
of the ``mpe`` and ``mamujoco`` envs: each with its default (read from a fresh
instance or the defaults dict), its allowed values (the range tables
``config_ranges.COMMON_RANGES``, ``mappg.MAPPG_RANGES`` and ``maddpg.MADDPG_RANGES``,
and the modes of string options) and its description (parsed from the docstrings,
which list options as ``name (default): text`` lines; RLlib's own options fall back
to the ``Args:`` of ``AlgorithmConfig``'s setters).

    python -m rllib_mappg.options_reference > docs/options.md
    python -m rllib_mappg.options_reference --write     # the same, into docs/options.md

``tests/test_docs.py`` holds docs/options.md equal to :func:`render`.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

NOT_DOCUMENTED = "(not documented)"

#: ``AlgorithmConfig`` setters whose ``Args:`` describe RLlib's options, in the
#: order they are searched.
_RLLIB_SETTERS = ("training", "env_runners", "learners", "evaluation", "reporting",
                  "debugging", "fault_tolerance", "resources", "environment",
                  "multi_agent", "rl_module", "callbacks", "checkpointing", "framework",
                  "api_stack", "offline_data")

#: RLlib attributes that the package's configs set but that are not options a user
#: writes (classes and the policy set, derived from other options).
_INTERNAL = {"algo_class", "callbacks_class", "env_runner_cls", "policies",
             "policy_mapping_fn"}

#: How YAML files and Tune param spaces spell an attribute, where they differ.
_YAML_NAMES = {"lambda_": "lambda"}


# --------------------------------------------------------------------------------------
# Docstring parsing


@dataclass
class _Block:
    """One entry (``name (default): text`` and its continuation lines) or paragraph."""

    text: str
    names: Tuple[str, ...] = ()


def _clean(text: str) -> str:
    """Docstring text as one Markdown line: RST roles and double backticks made
    Markdown, whitespace collapsed."""
    text = re.sub(r":(?:class|func|meth|data|attr|mod):`~?([^`]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    return re.sub(r"\s+", " ", text).strip()


def _strip_parens(text: str) -> str:
    out, depth = [], 0
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth = max(0, depth - 1)
        elif depth == 0:
            out.append(ch)
    return "".join(out)


def _split_header(text: str) -> Tuple[str, Optional[str]]:
    """(header, description) at the first ``": "`` outside parentheses; (text, None)
    where there is none."""
    depth = 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth = max(0, depth - 1)
        elif ch == ":" and depth == 0 and (i + 1 == len(text) or text[i + 1] == " "):
            return text[:i], text[i + 1:].strip()
    return text, None


def _leading_name(line: str) -> Optional[str]:
    m = re.match(r"(?:``)?([A-Za-z_]\w*)(?:``)?\s*[(:]", line)
    return m.group(1) if m else None


def _blocks(doc: Optional[str], names: Iterable[str]) -> List[_Block]:
    """A docstring cut into entries and paragraphs.

    A section is a line at the left margin ending with ``:``; its entries are the
    lines at the section's first indentation that begin with one of ``names``, each
    with the lines after it up to the next entry. Other text forms paragraphs.
    """
    names = set(names)
    blocks: List[_Block] = []
    lines = inspect.cleandoc(doc or "").splitlines()
    current: List[str] = []
    entry_indent: Optional[int] = None
    in_section = False

    def flush():
        if current:
            text = _clean(" ".join(current))
            header, _ = _split_header(text)
            found = [w for w in re.findall(r"[A-Za-z_]\w*", _strip_parens(header.replace("`", "")))
                     if w in names]
            first = _leading_name(current[0].strip())
            blocks.append(_Block(text, tuple(dict.fromkeys(found)) if first in names else ()))
            current.clear()

    for line in lines:
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if not stripped:
            if not in_section:
                flush()
            continue
        if indent == 0:
            if stripped.endswith(":"):
                flush()
                in_section, entry_indent = True, None
            else:
                if in_section:
                    flush()
                in_section = False
                current.append(stripped)
            continue
        if in_section:
            if entry_indent is None:
                entry_indent = indent
            if indent <= entry_indent and _leading_name(stripped) in names:
                flush()
        current.append(stripped)
    flush()
    return blocks


def _informative(paren: str) -> bool:
    """Whether a parenthetical says more than a default value."""
    paren = re.sub(r"^default\b", "", paren.strip())
    return bool(re.search(r"[A-Za-z]{2,}\s", paren)) or ";" in paren or ":" in paren


def _paren_after(text: str, name: str) -> Optional[str]:
    """The parenthesised text right after ``name`` in ``text`` (nesting allowed)."""
    m = re.search(rf"(?<![\w.]){re.escape(name)}`?\s*\(", text)
    if not m:
        return None
    depth, start = 0, m.end() - 1
    for i in range(start, len(text)):
        if text[i] == "(":
            depth += 1
        elif text[i] == ")":
            depth -= 1
            if depth == 0:
                return text[start + 1:i].strip()
    return None


@dataclass
class _Found:
    text: str
    #: "own": the entry describes this option alone; "paren": the parenthesis after
    #: the option's name in a longer text; "shared": an entry of several options;
    #: "mention": another entry or a paragraph names it.
    how: str


def _entry_description(blocks: Sequence[_Block], i: int) -> Optional[str]:
    """Block ``i``'s text after its header, with the chained entries of a docstring
    resolved: ``a (1): x ...`` / ``b (2): ... y,`` / ``c ("d"): or "e"`` reads as
    "x y" for ``b`` and "x y: "d" or "e"" for ``c``."""
    header, desc = _split_header(blocks[i].text)
    if desc is None or i == 0 or not blocks[i - 1].names:
        return desc
    prev_raw = _split_header(blocks[i - 1].text)[1]
    prev = _entry_description(blocks, i - 1)
    if not prev or not prev_raw:
        return desc
    if desc.startswith("..."):
        return prev.rstrip(" .,") + " " + desc.lstrip(". ")
    if desc.startswith("or ") and prev_raw.rstrip().endswith(","):
        default = _paren_after(header, blocks[i].names[0]) if blocks[i].names else None
        return prev.rstrip(" .,") + ": " + (f"{default} " if default else "") + desc
    return desc


def _describe(blocks: Sequence[_Block], name: str) -> Optional[_Found]:
    for i, block in enumerate(blocks):
        if name not in block.names:
            continue
        header, desc = _split_header(block.text)
        if len(block.names) == 1:
            if desc:
                return _Found(_entry_description(blocks, i), "own")
            paren = _paren_after(block.text, name)
            if paren and _informative(paren):
                return _Found(paren, "own")
            return _Found(block.text, "own")
        # Several names before one description: positional when the header is a
        # plain list of them and the description has as many comma-separated parts.
        if desc is not None:
            plain = _strip_parens(header).replace("`", "")
            parts = [p.strip() for p in _strip_parens(desc).rstrip(".").split(",")]
            if (re.fullmatch(r"[\w\s,]*", plain)
                    and re.findall(r"\w+", plain) == list(block.names)
                    and len(parts) == len(block.names)
                    and _strip_parens(desc).count(",") == desc.count(",")):
                pieces = [p.strip() for p in desc.rstrip(".").split(",")]
                return _Found(pieces[block.names.index(name)], "own")
        paren = _paren_after(header, name)
        if paren and _informative(paren):
            return _Found(paren, "paren")
        return _Found(block.text, "shared")
    for block in blocks:
        if re.search(rf"(?<![\w.]){re.escape(name)}(?!\w)", block.text):
            paren = _paren_after(block.text, name)
            if paren and _informative(paren):
                return _Found(paren, "paren")
            return _Found(block.text, "mention")
    return None


def _sentence_naming(text: str, name: str) -> Optional[str]:
    """The sentence of ``text`` that names ``name`` as code (`` `name` ``), if any."""
    for sentence in re.split(r"(?<=\.)\s+(?=[A-Z`])", text):
        if f"`{name}`" in sentence:
            return sentence
    return None


def _display(text: str) -> str:
    text = text.strip()
    return re.sub(r"\s*\.\.\.$", "", text).rstrip(",;")


def _comments_in_dict(module: Any, dict_name: str) -> Dict[str, str]:
    """{key: the comment lines right above it} in the source of a module-level dict
    literal (``NAME: type = {...}`` or ``NAME = {...}``)."""
    try:
        source = inspect.getsource(module)
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    for node in ast.parse(source).body:
        target = getattr(node, "target", None) or (node.targets[0] if isinstance(node, ast.Assign) else None)
        if isinstance(target, ast.Name) and target.id == dict_name and isinstance(node.value, ast.Dict):
            out = {}
            for key in node.value.keys:
                if not isinstance(key, ast.Constant):
                    continue
                comment, row = [], key.lineno - 2
                while row >= 0 and lines[row].strip().startswith("#"):
                    comment.insert(0, lines[row].strip().lstrip("#").strip())
                    row -= 1
                if comment:
                    out[key.value] = _clean(" ".join(comment))
            return out
    return {}


def _rllib_descriptions() -> Dict[str, str]:
    """{option: first sentence of its ``Args:`` entry} over AlgorithmConfig's setters."""
    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    out: Dict[str, str] = {}
    for setter in _RLLIB_SETTERS:
        doc = inspect.getdoc(getattr(AlgorithmConfig, setter, None)) or ""
        args = re.split(r"^Args:\s*$", doc, maxsplit=1, flags=re.M)
        if len(args) < 2:
            continue
        body = re.split(r"^\S", args[1], maxsplit=1, flags=re.M)[0]
        for m in re.finditer(r"^    (\w+): (.*?)(?=^    \w+: |\Z)", body, flags=re.M | re.S):
            text = _clean(m.group(2))
            first = re.split(r"(?<=[a-z0-9)\]`'\"])(?<!e\.g)(?<!i\.e)\.(?:\s|$)", text, maxsplit=1)[0].rstrip(".")
            out.setdefault(m.group(1), first + ".")
    return out


# --------------------------------------------------------------------------------------
# Values


def _fmt(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return f"`{value}`"
    if isinstance(value, int):
        return f"`{value:_}`" if abs(value) >= 10_000 else f"`{value}`"
    if isinstance(value, float):
        return f"`{value!r}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(_fmt(v).strip("`") for v in value) + "]`"
    if isinstance(value, type):
        return f"`{value.__name__}`"
    return f"`{value!r}`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> List[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def _order(names: Iterable[str], blocks: Sequence[_Block]) -> List[str]:
    """Names in the order the docstrings list them, the rest sorted."""
    position = {}
    for i, block in enumerate(blocks):
        for j, n in enumerate(block.names):
            position.setdefault(n, (i, j))
    return sorted(set(names), key=lambda n: (position.get(n, (len(blocks), 0)), n))


def tuned_example_keys(run_names: Sequence[str]) -> Dict[str, set]:
    """{config key: the model_config / env_config keys} the tuned examples of the
    given ``run:`` values set (with ``base:`` files merged)."""
    from rllib_mappg.cli import load_experiments

    root = Path(__file__).resolve().parent.parent / "tuned_examples"
    if not root.is_dir():
        root = Path(__file__).resolve().parent / "tuned_examples"
    keys: Dict[str, set] = {}
    for path in sorted(root.glob("**/*.yaml")):
        for exp in load_experiments(str(path)).values():
            if exp.get("run") not in run_names:
                continue
            for key, value in exp.get("config", {}).items():
                inner = keys.setdefault(key, set())
                if isinstance(value, Mapping) and key in ("model_config", "env_config"):
                    inner.update(value)
    return keys


# --------------------------------------------------------------------------------------
# Sections


@dataclass
class _AlgoSpec:
    title: str
    config_cls: Any
    ranges: Mapping[str, Any]
    module: Any
    runs: Tuple[str, ...]
    note: str
    #: Further classes whose docstrings describe options (searched after the config's).
    more_docs: Tuple[Any, ...] = ()

    def blocks(self, names: Iterable[str]) -> List[_Block]:
        names = set(names)
        return [b for cls in (self.config_cls, *self.more_docs) for b in _blocks(cls.__doc__, names)]


def _allowed(spec: _AlgoSpec, name: str) -> str:
    from rllib_mappg.config_ranges import COMMON_RANGES

    rng = spec.ranges.get(name) or COMMON_RANGES.get(name)
    if rng is not None:
        return rng.describe()
    modes = getattr(spec.module, f"{name.upper()}_MODES", None)
    if modes:
        return "one of " + ", ".join(f'`"{m}"`' for m in modes)
    return "-"


def _option_rows(spec: _AlgoSpec, names: Sequence[str], blocks: Sequence[_Block],
                 sibling: Sequence[_Block], rllib: Mapping[str, str],
                 rllib_defaults: Mapping[str, Any], own: bool) -> List[List[str]]:
    """Table rows; ``own``: options the config adds (described by its docstrings, or
    the other algorithm's where its own only mention them), else RLlib's options
    (the package's description where it has one of its own, else RLlib's)."""
    config = spec.config_cls()
    cls_name = spec.config_cls.__name__
    rows = []
    for name in names:
        default = getattr(config, name)
        found = _describe(blocks, name)
        if own:
            if found is None or found.how == "mention":
                other = _describe(sibling, name)
                if other is not None and other.how != "mention":
                    found = other
            text = _display(found.text) if found else NOT_DOCUMENTED
        else:
            base = rllib.get(name)
            mine = _display(found.text) if found else None
            if found is not None and found.how in ("own", "paren") and not mine.startswith("also "):
                text = mine
            elif base and found is not None and found.how != "mention":
                text = f"RLlib: {base} {cls_name}: {mine}"
            elif base and found is not None and _sentence_naming(found.text, name):
                text = f"RLlib: {base} {cls_name}: {_sentence_naming(found.text, name)}"
            elif base:
                text = f"RLlib: {base}"
            else:
                text = mine or NOT_DOCUMENTED
        default_text = _fmt(default)
        if not own and name in rllib_defaults and repr(rllib_defaults[name]) != repr(default):
            default_text += f" (RLlib: {_fmt(rllib_defaults[name])})"
        label = f"`{name}`"
        if name in _YAML_NAMES:
            label += f" (YAML: `{_YAML_NAMES[name]}`)"
        rows.append([label, default_text, _allowed(spec, name), text])
    return rows


def _algo_section(spec: _AlgoSpec, sibling: _AlgoSpec) -> List[str]:
    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    from rllib_mappg.config_ranges import COMMON_RANGES

    base = AlgorithmConfig()
    base_vars = vars(base)
    config = spec.config_cls()
    ours = own_option_names(spec.config_cls, spec.ranges)
    changed = {k.lstrip("_") for k, v in vars(config).items()
               if k in base_vars and repr(v) != repr(base_vars[k])}
    used = set(tuned_example_keys(spec.runs)) - {"model_config", "env_config"}
    used = {k + "_" if hasattr(config, k + "_") and not hasattr(config, k) else k for k in used}
    rllib_names = ({k for k in changed | used | set(COMMON_RANGES) if hasattr(config, k)}
                   - ours - _INTERNAL)
    known = ours | rllib_names
    blocks = spec.blocks(known)
    # The sibling's docstring is cut at its own options too, so an option only it has
    # does not run into the entry before it.
    sibling_blocks = sibling.blocks(known | own_option_names(sibling.config_cls, sibling.ranges))
    rllib = _rllib_descriptions()
    rllib_defaults = {k: getattr(base, k) for k in rllib_names if hasattr(base, k)}
    cls_name = spec.config_cls.__name__
    lines = [f"## {spec.title}", "", spec.note, "", f"### Options `{cls_name}` adds", ""]
    lines += _table(["option", "default", "allowed", "meaning"],
                    _option_rows(spec, _order(ours, blocks), blocks, sibling_blocks, rllib,
                                 rllib_defaults, own=True))
    lines += ["", "### RLlib options it sets, checks or its tuned examples use", "",
              f"Defaults as a fresh `{cls_name}()` holds them; where RLlib's own "
              "`AlgorithmConfig()` differs, its value follows in brackets.", ""]
    lines += _table(["option", "default", "allowed", "meaning"],
                    _option_rows(spec, _order(rllib_names, blocks), blocks, sibling_blocks,
                                 rllib, rllib_defaults, own=False))
    return lines + [""]


def own_option_names(config_cls: Any, ranges: Mapping[str, Any]) -> set:
    """Options ``config_cls`` adds over RLlib's AlgorithmConfig, and those of its own
    range table (e.g. MADDPG's ``learning_starts``, an RLlib name it gives a meaning)."""
    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    base = vars(AlgorithmConfig())
    added = {k for k in vars(config_cls()) if k not in base and not k.startswith("_")}
    return added | set(ranges)


def _model_section() -> List[str]:
    from rllib_mappg.algorithms.maddpg.torch import maddpg_torch_rl_module as maddpg_mod
    from rllib_mappg.algorithms.mappg.torch import model_config as mc
    from rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module import CentralisedCriticTorchRLModule
    from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule
    from rllib_mappg.algorithms.maddpg.maddpg import MADDPGConfig

    mappg_keys = list(dict.fromkeys([*mc.ACTOR_DEFAULTS, *mc.CRITIC_DEFAULTS]))
    maddpg_keys = list(maddpg_mod.MADDPG_MODEL_DEFAULTS)
    names = set(mappg_keys) | set(maddpg_keys)
    actor = _blocks(MAPPGActorTorchRLModule.__doc__, names)
    critic = _blocks(CentralisedCriticTorchRLModule.__doc__, names)
    rows = []
    for key in mappg_keys:
        users = [who for who, table in (("actor", mc.ACTOR_DEFAULTS), ("critic", mc.CRITIC_DEFAULTS))
                 if key in table]
        found = (_describe(actor, key) if "actor" in users else None) or _describe(critic, key)
        default = mc.ACTOR_DEFAULTS.get(key, mc.CRITIC_DEFAULTS.get(key))
        rows.append([f"`{key}`", _fmt(default), ", ".join(users),
                     found.text if found else NOT_DOCUMENTED])
    comments = _comments_in_dict(maddpg_mod, "MADDPG_MODEL_DEFAULTS")
    maddpg_docs = [_blocks(c.__doc__, names) for c in (
        maddpg_mod.MADDPGActorTorchRLModule, maddpg_mod.MADDPGCriticTorchRLModule, MADDPGConfig)]
    maddpg_rows = []
    for key in maddpg_keys:
        found = next((f for f in (_describe(b, key) for b in maddpg_docs)
                      if f is not None and f.how in ("own", "paren")), None)
        text = found.text if found else comments.get(key)
        if text is None:
            sib = _describe(actor, key) or _describe(critic, key)
            text = sib.text if sib else NOT_DOCUMENTED
        maddpg_rows.append([f"`{key}`", _fmt(maddpg_mod.MADDPG_MODEL_DEFAULTS[key]), text])
    lines = ["## model_config keys", "",
             "Set with `config.rl_module(model_config={...})` or, in a YAML file or a Tune "
             "param space, `model_config: {...}` inside `config` (merged over the defaults; "
             "an unknown key fails validation).", "",
             "### MAPPG and MAPPO (actor `MAPPGActorTorchRLModule`, critic "
             "`CentralisedCriticTorchRLModule`)", ""]
    lines += _table(["key", "default", "used by", "meaning"], rows)
    lines += ["", "### MADDPG (`MADDPGActorTorchRLModule`, `MADDPGCriticTorchRLModule`)", ""]
    lines += _table(["key", "default", "meaning"], maddpg_rows)
    return lines + [""]


def _env_section() -> List[str]:
    from rllib_mappg.envs import base as env_base
    from rllib_mappg.envs import mamujoco, mpe

    common = env_base.COMMON_CONFIG_DEFAULTS
    lines = ["## env_config keys", "",
             "Set with `config.environment(\"mpe\" or \"mamujoco\", env_config={...})` or "
             "`env_config: {...}` in a YAML file's `config`; an unknown key raises "
             "`ValueError` naming the valid ones.", ""]
    for env_name, cls, defaults in (("mpe", mpe.MPEEnv, mpe._DEFAULTS),
                                    ("mamujoco", mamujoco.MaMuJoCoEnv, mamujoco._DEFAULTS)):
        blocks = _blocks(cls.__doc__, defaults)
        keys = [k for k in defaults if k not in common]
        rows = []
        for key in keys:
            found = _describe(blocks, key)
            rows.append([f"`{key}`", _fmt(defaults[key]), found.text if found else NOT_DOCUMENTED])
        lines += [f"### `{env_name}` (`{cls.__module__}.{cls.__name__}`)", ""]
        lines += _table(["key", "default", "meaning"], rows) + [""]
    blocks = _blocks(env_base.GlobalStateMultiAgentEnv.__doc__, common)
    rows = []
    for key in common:
        found = _describe(blocks, key)
        rows.append([f"`{key}`", _fmt(common[key]), found.text if found else NOT_DOCUMENTED])
    lines += ["### Both envs (`GlobalStateMultiAgentEnv`)", ""]
    lines += _table(["key", "default", "meaning"], rows)
    return lines + [""]


def render() -> str:
    """The text of docs/options.md."""
    from rllib_mappg.algorithms.maddpg import maddpg
    from rllib_mappg.algorithms.mappg import mappg
    from rllib_mappg.connectors.centralised_critic_gae import CentralisedCriticGAE

    mappg_spec = _AlgoSpec(
        "MAPPG and MAPPO (`MAPPGConfig`, `MAPPOConfig`)", mappg.MAPPGConfig, mappg.MAPPG_RANGES,
        mappg, ("MAPPG", "MAPPO"),
        more_docs=(CentralisedCriticGAE,),
        note="`MAPPOConfig` (`run: MAPPO`) is `MAPPGConfig` with `use_aux_phase` set to "
        f"{_fmt(mappg.MAPPOConfig().use_aux_phase)}; every other default is the same. "
        "Set options with `.training(...)` (RLlib's options with their own setters: "
        "`.env_runners(...)`, `.learners(...)`, `.debugging(seed=...)`, ...) or as keys "
        "of a YAML file's `config`.")
    maddpg_spec = _AlgoSpec(
        "MADDPG (`MADDPGConfig`)", maddpg.MADDPGConfig, maddpg.MADDPG_RANGES, maddpg,
        ("MADDPG",),
        note="Units: env steps are joint steps of all agents; see [maddpg.md](maddpg.md).")
    lines = [
        "# Options",
        "",
        "<!-- Generated by `python -m rllib_mappg.options_reference --write` from the "
        "config classes (defaults of fresh instances, the range tables, the docstrings). "
        "Do not edit by hand. -->",
        "",
        "Every option the package's algorithm configs add over RLlib's `AlgorithmConfig`, "
        "the RLlib options they set, check or use in the tuned examples, and the "
        "`model_config` and `env_config` keys. \"allowed\" is what `config.validate()` "
        "(and `rllib train file`, before anything starts) accepts; a value outside it "
        "fails with one line naming the key, the value and this text. An unknown config "
        "key fails the same way, with the closest valid key suggested.",
        "",
        "Contents: [MAPPG and MAPPO](#mappg-and-mappo-mappgconfig-mappoconfig), "
        "[MADDPG](#maddpg-maddpgconfig), [model_config keys](#model_config-keys), "
        "[env_config keys](#env_config-keys).",
        "",
    ]
    lines += _algo_section(mappg_spec, maddpg_spec)
    lines += _algo_section(maddpg_spec, mappg_spec)
    lines += _model_section()
    lines += _env_section()
    return "\n".join(lines).rstrip("\n") + "\n"


DOCS_PATH = Path(__file__).resolve().parent.parent / "docs" / "options.md"


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rllib_mappg.options_reference",
        description="Print docs/options.md, generated from the config classes.")
    parser.add_argument("--write", action="store_true", help=f"Write {DOCS_PATH} instead")
    args = parser.parse_args(argv)
    text = render()
    if args.write:
        DOCS_PATH.parent.mkdir(parents=True, exist_ok=True)
        DOCS_PATH.write_text(text)
        print(f"wrote {DOCS_PATH}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
