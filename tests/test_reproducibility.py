"""A seeded run reproduces bit for bit in fresh processes, whatever PYTHONHASHSEED is.

String hashes (and so the iteration order of sets of agent or module ids) differ
between processes unless PYTHONHASHSEED is fixed. Two processes with different
hash seeds train the same tiny seeded configs (``tests/repro_digest.py``) for 3
iterations: the learner weights, every reported loss and the actions of the last
sampled batch must be identical.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict

REPO = Path(__file__).resolve().parent.parent
#: Hash seeds under which a set of agent_0..agent_2 (and of agent_0, agent_1)
#: iterates in different orders (checked below, so the test keeps testing that).
HASH_SEEDS = ("0", "2")
CASES = ("mpe_shared", "mpe_per_agent", "mamujoco")


def _run_digests(tmp_path: Path) -> Dict[str, Dict[str, Any]]:
    procs = {}
    for seed in HASH_SEEDS:
        out = tmp_path / f"digest_{seed}.json"
        log = (tmp_path / f"digest_{seed}.log").open("w")
        env = {**os.environ, "PYTHONHASHSEED": seed, "OMP_NUM_THREADS": "1",
               "RAY_ADDRESS": "local"}
        # Both at once: each uses one core (torch and the env runner are
        # single-threaded here).
        procs[seed] = (subprocess.Popen(
            [sys.executable, "-m", "tests.repro_digest", str(out), *CASES],
            cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT), out, log)
    digests = {}
    for seed, (proc, out, log) in procs.items():
        try:
            rc = proc.wait(timeout=600)
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
        assert rc == 0, Path(log.name).read_text()[-3000:]
        digests[seed] = json.loads(out.read_text())
    return digests


def _differences(a: Dict[str, Any], b: Dict[str, Any]) -> list:
    diffs = []
    for case in CASES:
        x, y = a[case], b[case]
        for key in ("module_ids", "weights", "losses", "actions_sha"):
            if x[key] != y[key]:
                diffs.append(f"{case}: {key} differ: {x[key]!r} != {y[key]!r}"[:600])
    return diffs


def test_seeded_training_is_identical_across_hash_seeds(tmp_path):
    digests = _run_digests(tmp_path)
    first, second = (digests[s] for s in HASH_SEEDS)
    assert first["set_order"] != second["set_order"], (
        "the two hash seeds iterate agent-id sets alike; pick others in HASH_SEEDS")
    diffs = _differences(first["cases"], second["cases"])
    assert not diffs, "\n".join(diffs)
    # Something was trained and sampled (a digest of nothing would match too).
    for case in CASES:
        digest = first["cases"][case]
        assert len(digest["losses"]) == 3 and digest["actions"], case
