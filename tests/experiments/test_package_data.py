"""A wheel install carries the tuned examples that ``rllib reproduce`` reads.

The wheel is built from the working tree, installed with ``pip install --target`` and
run from a directory outside the repository, so neither the checkout nor its editable
install can supply the YAML files.
"""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Dict, List, NamedTuple

import pytest

from rllib_mappg.experiment_files import load_experiment_file

REPO = Path(__file__).resolve().parents[2]
PACKAGED = REPO / "rllib_mappg" / "tuned_examples"

# Settings that trial_config takes from the tuned file unchanged.
TUNED_KEYS = ("lr", "gamma", "clip_param", "num_epochs")
# Tuned files of one MPE and one MaMuJoCo task, and one that names a base file (so the
# installed wheel resolves `base:` too).
BASE_FILES = {"spread_3": "mappg_spread.yaml", "walker2d_2x3": "mappg_walker.yaml",
              "speaker_listener": "mappg_speaker_listener.yaml"}

# Run by the installed package's interpreter. argv: install target, tasks, then keys.
PROBE = """
import json
import sys
from pathlib import Path

import rllib_mappg
from rllib_mappg.experiments.spec import TASKS, select, trial_config

target, tasks, keys = Path(sys.argv[1]).resolve(), sys.argv[2].split(","), sys.argv[3:]
assert target in Path(rllib_mappg.__file__).resolve().parents, rllib_mappg.__file__
(smoke,) = select("smoke")
loaded = {}
for task in tasks:
    config = trial_config(smoke, task, "MAPPG")
    assert config["env_config"]["scenario"] == TASKS[task]["env_config"]["scenario"], config
    loaded[task] = {key: config[key] for key in keys}
print(json.dumps(loaded))
"""


class Installed(NamedTuple):
    """The built wheel, where it is installed, and a working directory outside the repo."""

    wheel: Path
    target: Path
    workdir: Path


def _source_files() -> List[Path]:
    """Repository-relative paths that a commit of the working tree would hold."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO, capture_output=True, check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("needs a git checkout to tell source files from build outputs")
    files = []
    for rel in sorted({Path(name) for name in out.decode().split("\0") if name}):
        # Index entries already moved or deleted in the working tree are no source, and
        # files seen through a symlinked folder come along with the link itself.
        if not os.path.lexists(REPO / rel):
            continue
        if any((REPO / parent).is_symlink() for parent in rel.parents if parent != Path(".")):
            continue
        files.append(rel)
    return files


def _copy_sources(dest: Path) -> None:
    for rel in _source_files():
        src, dst = REPO / rel, dest / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)


def _pip(*args: str) -> None:
    env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    proc = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _installed_env(target: Path) -> Dict[str, str]:
    # PYTHONPATH comes before site-packages and before the editable install's finder
    # (appended to sys.meta_path), so the wheel's copy is the one imported. A fresh
    # local Ray cluster, not this session's, so that trial workers inherit PYTHONPATH.
    return {**os.environ, "PYTHONPATH": str(target), "OMP_NUM_THREADS": "1",
            "RAY_ADDRESS": "local"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    tmp = tmp_path_factory.mktemp("wheel")
    # Build from a copy: setuptools writes build/ and *.egg-info beside the sources,
    # and the checkout's egg-info belongs to its editable install.
    _copy_sources(tmp / "src")
    # Absolute paths only: pip would look a bare "src" up on the package index.
    _pip("wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
         "-w", str(tmp / "dist"), str(tmp / "src"))
    (wheel,) = (tmp / "dist").glob("rllib_mappg-*.whl")
    _pip("install", "--no-deps", "--no-index", "-q", "--target", str(tmp / "site"), str(wheel))
    workdir = tmp / "run"
    workdir.mkdir()
    return Installed(wheel, tmp / "site", workdir)


def test_top_level_tuned_examples_is_a_relative_link_to_the_packaged_ones():
    link = REPO / "tuned_examples"
    assert link.is_symlink() and not os.path.isabs(os.readlink(link))
    assert link.resolve() == PACKAGED.resolve()


def test_wheel_ships_the_tuned_examples_and_the_spec_reads_them(installed):
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    expected = {f"rllib_mappg/tuned_examples/{p.relative_to(PACKAGED).as_posix()}"
                for p in PACKAGED.rglob("*.yaml")}
    assert expected and expected <= names, sorted(expected - names)
    proc = subprocess.run([sys.executable, "-c", PROBE, str(installed.target),
                           ",".join(BASE_FILES), *TUNED_KEYS],
                          cwd=installed.workdir, env=_installed_env(installed.target),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    for task, name in BASE_FILES.items():
        (experiment,) = load_experiment_file(PACKAGED / name).values()
        assert loaded[task] == {key: experiment["config"][key] for key in TUNED_KEYS}
    # Its own value, and one it takes from its base file.
    assert loaded["speaker_listener"]["num_epochs"] == 15
    assert loaded["speaker_listener"]["lr"] == loaded["spread_3"]["lr"]


def test_smoke_reproduction_from_the_installed_wheel(installed):
    rllib = installed.target / "bin" / "rllib"
    assert rllib.is_file(), "the wheel's console script was not installed"
    root = installed.workdir / "res"
    # One cell of the smoke profile, one seed: the full profile runs end to end in
    # test_report.py already; this checks what only a wheel can break.
    proc = subprocess.run([str(rllib), "reproduce", "--profile", "smoke", "--tasks", "spread_3",
                           "--algos", "MAPPG", "--seeds", "1", "--storage-path", str(root)],
                          cwd=installed.workdir, env=_installed_env(installed.target),
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = (root / "mpe_table.md").read_text()
    assert "MAPPG" in table
    assert (root / "mpe_table.csv").is_file() and (root / "report.md").is_file()
