"""Reading one of this package's algorithm checkpoints in this process, without Ray:
where it is (with hints for a Tune trial folder or a folder inside a checkpoint), its
manifest check before any pickle is read, its config, and its actor modules.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
from pathlib import Path
from typing import Any, Dict, Tuple

from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE

logger = logging.getLogger(__name__)

__all__ = ["load_actor_modules", "load_checkpoint_config", "load_modules", "read_checkpoint"]

# RLlib's names of an algorithm checkpoint's metadata and constructor files, and the
# folder of the learner's RL modules inside it.
_CHECKPOINT_JSON = Algorithm.METADATA_FILE_NAME
_CTOR_FILE = Algorithm.CLASS_AND_CTOR_ARGS_FILE_NAME
_MODULES_SUBDIR = os.path.join(COMPONENT_LEARNER_GROUP, COMPONENT_LEARNER, COMPONENT_RL_MODULE)


def _checkpoint_dir(path: Any) -> Path:
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    if not p.exists():
        raise FileNotFoundError(
            f"No such checkpoint: {p} does not exist. Pass an RLlib algorithm checkpoint "
            "directory, e.g. <storage-path>/<experiment>/<trial>/checkpoint_000000 or the "
            "directory given to algo.save_to_path()."
        )
    return p


def _not_a_checkpoint(p: Path, missing: str) -> ValueError:
    hint = ""
    if p.is_dir():
        # A Tune experiment or trial directory: name the checkpoints below it
        # (three levels at most, so a large directory is not crawled).
        found = sorted(
            str(c) for pattern in ("checkpoint_*", "*/checkpoint_*", "*/*/checkpoint_*")
            for c in p.glob(pattern) if (c / _CHECKPOINT_JSON).is_file()
        )
        if found:
            shown = ", ".join(found[-3:])
            hint = f" Checkpoints found below it: {shown}{' ...' if len(found) > 3 else ''}."
    # A directory inside a checkpoint (e.g. its learner_group/ or a module dir).
    for parent in p.parents:
        if (parent / _CHECKPOINT_JSON).is_file():
            hint += f" It lies inside the checkpoint {parent}: pass that directory."
            break
    return ValueError(
        f"{p} is not an RLlib algorithm checkpoint: {missing} is missing. A checkpoint "
        "directory holds rllib_checkpoint.json and class_and_ctor_args.pkl, e.g. "
        f".../<trial>/checkpoint_000000 (Tune) or the directory given to "
        f"algo.save_to_path().{hint}"
    )


def _verify(p: Path, trust_unverified: bool) -> None:
    """Checks the checkpoint's manifest before any of its pickles is read."""
    from rllib_mappg.checkpoint_manifest import (
        MANIFEST_FILE,
        CheckpointDamagedError,
        verify_checkpoint,
    )

    try:
        manifest = verify_checkpoint(p)
    except CheckpointDamagedError as e:
        if not trust_unverified:
            raise
        # The user vouches for files that changed since they were written (e.g.
        # edited weights); a truncated one still fails in RLlib's reader.
        logger.warning("%s Loading it anyway (trust_unverified).", e)
        return
    if manifest is None and not trust_unverified:
        raise ValueError(
            f"{p} has no {MANIFEST_FILE}, so its files cannot be checked for damage or "
            "tampering (checkpoints are pickles: loading one runs code). It was written "
            "by RLlib itself or an older rllib_mappg. If you trust where it came from, "
            "pass --trust-unverified (rllib evaluate) or trust_unverified=True."
        )


def read_checkpoint(path: Any, trust_unverified: bool = False) -> Tuple[Path, type, Any]:
    """(checkpoint dir, algorithm class, config) of a MAPPG/MAPPO/MADDPG checkpoint,
    verified against its manifest first (see ``checkpoint_manifest``)."""
    from rllib_mappg.algorithms.maddpg.maddpg import MADDPG
    from rllib_mappg.algorithms.mappg.mappg import MAPPG

    p = _checkpoint_dir(path)
    if not p.is_dir():
        raise _not_a_checkpoint(p, f"{_CHECKPOINT_JSON} (it is a file, not a directory)")
    for name in (_CHECKPOINT_JSON, _CTOR_FILE):
        if not (p / name).is_file():
            raise _not_a_checkpoint(p, name)
    _verify(p, trust_unverified)
    try:
        meta = json.loads((p / _CHECKPOINT_JSON).read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{p / _CHECKPOINT_JSON} is not readable JSON: {e}") from None
    if isinstance(meta, dict) and meta.get("type") not in (None, "Algorithm"):
        raise ValueError(
            f"{p} is an RLlib checkpoint of a {meta.get('type')}, not of an algorithm; "
            "pass the algorithm checkpoint directory (the one holding algorithm_state.pkl)."
        )
    try:
        with open(p / _CTOR_FILE, "rb") as f:
            ctor_info = pickle.load(f)
        algo_cls = ctor_info["class"]
        args = ctor_info["ctor_args_and_kwargs"][0]
        config = args[0] if isinstance(args, (list, tuple)) else args
    except Exception as e:  # unpickling runs arbitrary imports; report any failure
        raise ValueError(
            f"Cannot read {p / _CTOR_FILE} ({type(e).__name__}: {e}); was the checkpoint "
            "written with another Python, Ray or rllib_mappg version?"
        ) from None
    if not (isinstance(algo_cls, type) and issubclass(algo_cls, (MAPPG, MADDPG))):
        name = getattr(algo_cls, "__name__", repr(algo_cls))
        module = getattr(algo_cls, "__module__", "?")
        raise ValueError(
            f"{p} is a checkpoint of {name} ({module}.{name}), not of MAPPG, MAPPO or "
            "MADDPG; this evaluator only runs this package's checkpoints. For other "
            "algorithms use "
            f"ray.rllib.algorithms.algorithm.Algorithm.from_checkpoint({str(p)!r}).evaluate()."
        )
    default = algo_cls.get_default_config()
    if isinstance(config, dict):
        # As Algorithm.__init__ does: a full state dict carries its config class.
        config = default.from_state(config) if "class" in config else default.update_from_dict(config)
    elif not isinstance(config, type(default)):
        config = default.update_from_dict(config.to_dict())
    return p, algo_cls, config


def load_checkpoint_config(path: Any, *, trust_unverified: bool = False):
    """The :class:`MAPPGConfig` (or ``MAPPOConfig``) stored in an algorithm checkpoint.

    Reads only ``rllib_checkpoint.json`` and ``class_and_ctor_args.pkl``, after
    checking every file against the checkpoint's manifest; starts no Ray cluster
    and builds nothing. ``trust_unverified`` (False): also read a checkpoint that has
    no manifest (RLlib's own, or from an older rllib_mappg), or whose files no longer
    match it (with a warning).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: ``path`` is not an RLlib algorithm checkpoint directory (the
            message names the missing file), or it is one of another algorithm
            than MAPPG/MAPPO/MADDPG (the message names that class), or a file is
            damaged (``CheckpointDamagedError``, naming it and the checkpoint to
            fall back to), or it has no manifest and ``trust_unverified`` is False.
    """
    return read_checkpoint(path, trust_unverified)[2]


def _module_ids(p: Path) -> list[str]:
    from rllib_mappg.names import CRITIC_MODULE_ID

    root = p / _MODULES_SUBDIR
    if not root.is_dir():
        raise _not_a_checkpoint(p, _MODULES_SUBDIR)
    ids = sorted(
        d.name for d in root.iterdir()
        if d.is_dir() and d.name != CRITIC_MODULE_ID and (d / _CTOR_FILE).is_file()
    )
    if not ids:
        raise ValueError(f"{root} holds no actor module (only the critic, or nothing).")
    return ids


def load_actor_modules(path: Any, *, trust_unverified: bool = False) -> Dict[str, Any]:
    """Every actor module of a MAPPG/MAPPO/MADDPG checkpoint, by module id (critic excluded).

    Each one comes from ``RLModule.from_checkpoint(<path>/learner_group/learner/
    rl_module/<module_id>)``, the learner's copy of the weights (the newest ones).
    Needs no Ray cluster. Raises like :func:`load_checkpoint_config`.
    """
    return load_modules(read_checkpoint(path, trust_unverified)[0])


def load_modules(p: Path) -> Dict[str, Any]:
    """The actor modules of the checkpoint directory ``p`` (already read and verified
    by :func:`read_checkpoint`), in eval mode, by module id."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    import torch

    modules = {}
    # Building a module draws its (then overwritten) initial weights from torch's
    # global RNG: leave the caller's RNG state as it was.
    with torch.random.fork_rng(devices=[]):
        for mid in _module_ids(p):
            module = RLModule.from_checkpoint(str(p / _MODULES_SUBDIR / mid))
            if hasattr(module, "eval"):
                module.eval()
            modules[mid] = module
    return modules
