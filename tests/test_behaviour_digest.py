"""The package's behaviour, bit for bit, against the digest recorded before its
layout moved (``tests/behaviour_digest.py`` says what is trained).

Floating-point kernels differ across CPU capabilities and library versions, so the
comparison runs only where the machine fingerprint matches the recorded one; there
it must match exactly. A deliberate change of behaviour rewrites the file:
``python -m tests.behaviour_digest tests/data/behaviour_digest.json``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RECORDED = ROOT / "tests" / "data" / "behaviour_digest.json"


def test_recorded_digest_covers_the_three_algorithms_and_both_phases():
    recorded = json.loads(RECORDED.read_text())
    assert {"mappg_spread3", "mappo_walker2x3", "maddpg_spread3"} <= set(recorded["cases"])
    aux = [it["shared_policy"].get("aux_loss") for it in recorded["cases"]["mappg_spread3"]["losses"]]
    # Some iterations ran the aux phase (a number), some did not (nan).
    assert "nan" in aux and any(a not in ("nan", None) for a in aux)


def test_training_matches_the_recorded_digest_bit_for_bit(tmp_path):
    from tests.behaviour_digest import machine

    recorded = json.loads(RECORDED.read_text())
    here = machine()
    if here != recorded["machine"]:
        pytest.skip(f"machine fingerprint {here} differs from the recorded "
                    f"{recorded['machine']}: bits are comparable only on the same one")
    out = tmp_path / "digest.json"
    env = {**os.environ, "RAY_ADDRESS": "local", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "tests.behaviour_digest", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    fresh = json.loads(out.read_text())
    for case, digest in recorded["cases"].items():
        assert fresh["cases"][case]["losses"] == digest["losses"], case
        assert fresh["cases"][case]["weights"] == digest["weights"], case
