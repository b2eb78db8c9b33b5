"""Shared by the benchmark scripts in this folder (run as ``python benchmarks/X.py``)."""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Any, Dict

HERE = os.path.dirname(os.path.abspath(__file__))


def tuned_mappg_config(file_name: str = "mappg_spread.yaml"):
    """A ``MAPPGConfig`` with a tuned example's config and env (tuned_examples/)."""
    from rllib_mappg import MAPPGConfig
    from rllib_mappg.cli import load_experiments

    (exp,) = load_experiments(os.path.join(HERE, "..", "tuned_examples", file_name)).values()
    return MAPPGConfig().update_from_dict({**exp["config"], "env": exp["env"]})


def write_json(path: str, payload: Dict[str, Any], load_before=None) -> None:
    """Writes ``payload`` plus the date and the machine (CPUs, processor, Python, load)."""
    out = {"date": time.strftime("%Y-%m-%d"),
           "machine": {"cpus": os.cpu_count(), "processor": platform.processor(),
                       "python": platform.python_version(), "load_before": load_before,
                       "load_after": os.getloadavg()},
           **payload}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print(f"\nwritten: {path}")
