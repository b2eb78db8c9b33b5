"""A content hash of every file of an algorithm checkpoint, written beside RLlib's files.

RLlib's checkpoint files carry no checksum: a truncated ``module_state.pkl`` fails
with a bare ``EOFError`` naming no file, and a weights file with flipped bytes loads
silently and evaluates to a plausible return. Each checkpoint the package's
algorithms write gets ``rllib_mappg_manifest.json`` (size and SHA-256 of each
file, and the training iteration it holds); restore, ``from_checkpoint``, Tune's
resume and ``rllib evaluate`` check it before reading anything, and name the damaged
file and the newest intact checkpoint beside it to fall back to.

RLlib's own files are left as they are; files added later (Tune's metadata) are
not listed and not checked. The manifest also records its format and the
rllib-mappg version that wrote it; a manifest of a newer format than this version
reads is refused with a message to upgrade; one without a format reads as format 1.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Dict, Optional

from rllib_mappg import __version__

MANIFEST_FILE = "rllib_mappg_manifest.json"
#: The manifest format this version writes and the newest it reads. Bump it only for
#: a change an older reader would misread; fields older readers ignore (as
#: ``rllib_mappg_version`` was) need no bump.
MANIFEST_FORMAT = 1
#: How far up from a component's directory (``learner_group/learner/rl_module/<id>``)
#: to look for its checkpoint's manifest.
_MAX_DEPTH = 6


class CheckpointDamagedError(ValueError):
    """A checkpoint file is missing, truncated or changed since it was written.

    Attributes: ``checkpoint`` (the directory), ``file`` (the damaged file, relative
    to it), ``problem`` (what is wrong with it), ``fallback`` (the newest intact checkpoint beside it, or None) and
    ``fallback_iteration``.
    """

    def __init__(self, checkpoint: Path, file: str, problem: str,
                 fallback: Optional[Path], fallback_iteration: Optional[int]):
        self.checkpoint, self.file, self.problem = checkpoint, file, problem
        self.fallback, self.fallback_iteration = fallback, fallback_iteration
        where = (f" The newest intact checkpoint beside it is {fallback} (after iteration "
                 f"{fallback_iteration})." if fallback else
                 " No intact checkpoint lies beside it.")
        super().__init__(f"Checkpoint {checkpoint} is damaged: {file} {problem}.{where}")


class CheckpointFormatError(ValueError):
    """A checkpoint's manifest is of a newer format than this rllib-mappg reads.

    Attributes: ``checkpoint`` (the directory), ``manifest_format`` and
    ``written_by`` (the rllib-mappg version the manifest names, or None).
    """

    def __init__(self, checkpoint: Path, manifest_format: int, written_by: Optional[str]):
        self.checkpoint, self.manifest_format, self.written_by = \
            checkpoint, manifest_format, written_by
        who = f"rllib-mappg {written_by}" if written_by else "a newer rllib-mappg"
        # The package is installed from a clone as often as from an index, so the
        # message names the version to get rather than one way to get it.
        to = f" to {written_by} or newer" if written_by else ""
        super().__init__(
            f"Checkpoint {checkpoint} was written by {who} (manifest format "
            f"{manifest_format}); this rllib-mappg {__version__} reads manifest format "
            f"{MANIFEST_FORMAT} at most. Upgrade rllib-mappg{to} to load it.")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_manifest(checkpoint: Any, *, training_iteration: int) -> Path:
    """Writes the manifest of every file now under ``checkpoint``; returns its path."""
    root = Path(checkpoint)
    files: Dict[str, Dict[str, Any]] = {}
    for path in sorted(root.rglob("*")):
        if path.is_file() and not path.is_symlink() and path.name != MANIFEST_FILE:
            rel = path.relative_to(root).as_posix()
            files[rel] = {"size": path.stat().st_size, "sha256": _sha256(path)}
    manifest = {"format": MANIFEST_FORMAT, "rllib_mappg_version": __version__,
                "training_iteration": int(training_iteration), "files": files}
    target = root / MANIFEST_FILE
    tmp = root / f".{MANIFEST_FILE}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, target)
    return target


def _find_manifest(path: Path) -> Optional[Path]:
    for candidate in [path, *list(path.parents)[:_MAX_DEPTH]]:
        if (candidate / MANIFEST_FILE).is_file():
            return candidate
    return None


def _read_manifest(root: Path) -> Optional[Dict[str, Any]]:
    """The manifest, or None when it is not readable (damage, reported by callers)."""
    try:
        manifest = json.loads((root / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
        return None
    fmt = manifest.get("format", 1)
    # bool is an int to isinstance; a format of true is as unreadable as one of "x".
    if isinstance(fmt, bool) or not isinstance(fmt, int) or fmt < 1:
        return None
    return manifest


def _newer_format(root: Path, manifest: Dict[str, Any]) -> Optional[CheckpointFormatError]:
    """The error to raise for a manifest this version cannot read, or None.

    Its file entries may mean something else in a newer format, so none are checked.
    """
    fmt = manifest.get("format", 1)
    if fmt <= MANIFEST_FORMAT:
        return None
    written_by = manifest.get("rllib_mappg_version")
    return CheckpointFormatError(root, fmt, written_by if isinstance(written_by, str) else None)


def _problem(root: Path, manifest: Dict[str, Any], under: str = "") -> Optional[tuple]:
    """(file, problem) of the first damaged file below ``under``, or None."""
    if not manifest["files"]:
        # write_manifest runs after RLlib's files are written, so an empty list means
        # the manifest was rewritten or written for an empty directory: nothing in
        # the checkpoint is vouched for.
        return MANIFEST_FILE, "lists no files"
    for rel, entry in sorted(manifest["files"].items()):
        if under and not (rel == under or rel.startswith(under + "/")):
            continue
        path = root / rel
        if not path.is_file():
            return rel, "is missing"
        size = path.stat().st_size
        if size != entry.get("size"):
            return rel, f"has {size:,} bytes, {entry.get('size'):,} were written (truncated?)"
        if _sha256(path) != entry.get("sha256"):
            return rel, "differs from what was written (its content hash does not match)"
    return None


def is_intact(checkpoint: Any) -> bool:
    """True if ``checkpoint`` has a manifest of a format this version reads, listing
    at least one file, and every file in it matches."""
    root = Path(checkpoint)
    return (root / MANIFEST_FILE).is_file() and _damage(root) is None


def manifest_iteration(checkpoint: Any) -> Optional[int]:
    """The training iteration a checkpoint's manifest records (None: no manifest)."""
    try:
        return int(json.loads((Path(checkpoint) / MANIFEST_FILE).read_text())["training_iteration"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _fallback(checkpoint: Path) -> tuple:
    """(the intact sibling checkpoint of the highest iteration, that iteration).

    By the manifests' iterations, not by name: after a resume Tune numbers new
    checkpoints on from the one it restored, so names need not follow iterations.
    """
    parent = checkpoint.parent
    if not parent.is_dir():
        return None, None
    best = (None, None)
    for sibling in sorted(parent.glob("checkpoint_*")):
        if sibling == checkpoint or not sibling.is_dir():
            continue
        it = manifest_iteration(sibling)
        if it is not None and (best[1] is None or it > best[1]) and is_intact(sibling):
            best = (sibling, it)
    return best


def verify_checkpoint(path: Any) -> Optional[Dict[str, Any]]:
    """Checks the files of a checkpoint (or of a component directory inside one)
    against the checkpoint's manifest.

    Returns the manifest, or None when no manifest covers ``path`` (a checkpoint
    written by RLlib itself or by an older version of this package: unverified).

    Raises:
        CheckpointDamagedError: a listed file is missing, has another size or
            another content hash, or the manifest is unreadable or lists no files;
            the message names it and the fallback.
        CheckpointFormatError: the manifest is of a newer format than this version
            reads (the message says to upgrade rllib-mappg).
    """
    target = Path(os.path.abspath(os.path.expanduser(str(path))))
    root = _find_manifest(target)
    if root is None:
        return None
    manifest = _read_manifest(root)
    if manifest is not None and (newer := _newer_format(root, manifest)) is not None:
        raise newer
    under = target.relative_to(root).as_posix() if target != root else ""
    problem = (MANIFEST_FILE, "is not readable") if manifest is None else \
        _problem(root, manifest, under)
    if problem is not None:
        raise CheckpointDamagedError(root, problem[0], problem[1], *_fallback(root))
    return manifest


#: File a resume leaves in a trial directory naming the checkpoint the trial is to
#: restore from, when that is not the one Tune's experiment state registered.
RESTORE_MARKER = ".rllib_mappg_restore_from"


def choose_restore_checkpoint(trial_dir: Path, registered: Optional[Path],
                              registered_iteration: int, last_logged: int) -> tuple:
    """(checkpoint, iteration, note) a resumed trial should restore from.

    Tune restores from the checkpoint its experiment state registered. That one may
    be damaged, or older than a complete checkpoint written after the state was last
    saved (a kill between the two). The newest intact checkpoint of the trial wins
    if it is newer than the registered one or the registered one is damaged, as
    long as its iteration is logged in result.json (else its iterations would be
    missing from the logs). ``registered`` None: Tune starts the trial over, and so
    do we.

    Raises:
        CheckpointDamagedError: the registered checkpoint is damaged and nothing
            intact can replace it.
        CheckpointFormatError: the registered checkpoint was written in a newer
            manifest format (an older intact one would silently drop its iterations).
    """
    if registered is None:
        return None, 0, "from scratch (no checkpoint)"
    manifest = _read_manifest(registered) if (registered / MANIFEST_FILE).is_file() else None
    if manifest is not None and (newer := _newer_format(registered, manifest)) is not None:
        raise newer
    damage = _damage(registered)
    by_iteration = sorted(((it, path) for path in trial_dir.glob("checkpoint_*")
                           if (it := manifest_iteration(path)) is not None and it <= last_logged),
                          key=lambda item: item[0], reverse=True)
    # Newest first, so only checkpoints newer than the first intact one are hashed.
    best = next(((path, it) for it, path in by_iteration
                 if (damage is None if path == registered else is_intact(path))), None)
    if damage is not None:
        if best is None:
            raise CheckpointDamagedError(registered, damage[0], damage[1], None, None)
        return best[0], best[1], (f"after iteration {best[1]}, from {best[0].name}: "
                                  f"{registered.name} is damaged ({damage[0]})")
    if best is not None and best[1] > registered_iteration:
        return best[0], best[1], (f"after iteration {best[1]}, from {best[0].name} (written "
                                  f"after {registered.name}, which the experiment state "
                                  "registered last)")
    return registered, registered_iteration, (f"after iteration {registered_iteration}"
                                              if registered_iteration else
                                              "from scratch (no checkpoint)")


def _damage(checkpoint: Path) -> Optional[tuple]:
    """(file, problem) of a damaged checkpoint, or of one whose manifest is of a newer
    format (it cannot be checked); None if intact or without a manifest."""
    if not (checkpoint / MANIFEST_FILE).is_file():
        return None
    manifest = _read_manifest(checkpoint)
    if manifest is None:
        return MANIFEST_FILE, "is not readable"
    if _newer_format(checkpoint, manifest) is not None:
        return MANIFEST_FILE, f"is of manifest format {manifest['format']}, newer than this version reads"
    return _problem(checkpoint, manifest)
