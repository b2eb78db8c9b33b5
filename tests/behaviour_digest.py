"""Bit-level fingerprint of what three seeded trainings produce, to show that a
refactor changed no behaviour.

Each case is a tuned example shrunk to test size (tiny batches, no remote env
runners) and trained for five seeded iterations; the digest holds a SHA-256 of every
module's weights and the exact loss figures of every iteration. The committed
``tests/data/behaviour_digest.json`` was written before the package's layout moved;
``tests/test_behaviour_digest.py`` compares a fresh run against it on a machine whose
fingerprint (torch, numpy, CPU capability) matches the recorded one, because floating
point kernels differ across CPUs and library versions.

    python -m tests.behaviour_digest OUT.json [CASE ...]     # CASE: a key of CASES
"""

from __future__ import annotations

import json
import os
import platform
import sys
from typing import Any, Dict

# Before torch/ray load: one torch thread, so thread scheduling cannot reorder
# floating-point reductions; a fresh local Ray instance, not a running cluster.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAY_ADDRESS", "local")

import numpy as np  # noqa: E402

from tests.repro_digest import loss_figures, weight_digests  # noqa: E402

ITERATIONS = 5
_MPE_SMALL = {"num_env_runners": 0, "num_envs_per_env_runner": 2}
CASES: Dict[str, Dict[str, Any]] = {
    "mappg_spread3": {
        "file": "mappg_spread.yaml",
        "config": {**_MPE_SMALL, "train_batch_size_per_learner": 200, "minibatch_size": 100,
                   "num_epochs": 2, "aux_interval": 2, "aux_epochs": 1,
                   "aux_critic_epochs": 1, "aux_minibatch_size": 100,
                   "model_config": {"hidden": [16], "gru_hidden": 16, "input_size": 16}},
    },
    # The aux phase over two thread shards, on the policy phase's Adam at aux_lr,
    # with PPG's KL (the NMD ablation's objective).
    "mappg_spread3_shards_shared_ppg": {
        "file": "mappg_spread.yaml",
        "config": {**_MPE_SMALL, "train_batch_size_per_learner": 640, "minibatch_size": 640,
                   "num_epochs": 1, "aux_interval": 2, "aux_epochs": 2,
                   "aux_critic_epochs": 1, "aux_minibatch_size": 640,
                   "learner_thread_shards": 2, "aux_optimizer": "shared", "aux_lr": 1e-3,
                   "aux_kl": "ppg", "md_anneal": "constant",
                   "model_config": {"hidden": [16], "gru_hidden": 16, "input_size": 16}},
    },
    "mappo_walker2x3": {
        "file": "mappo_walker.yaml",
        "config": {"num_env_runners": 0, "num_envs_per_env_runner": 1,
                   "train_batch_size_per_learner": 160, "minibatch_size": 80,
                   "num_epochs": 2,
                   "env_config": {"max_episode_steps": 50},
                   "model_config": {"hidden": [16], "gru_hidden": 16, "input_size": 16}},
    },
    "maddpg_spread3": {
        "file": "maddpg_spread.yaml",
        "config": {**_MPE_SMALL, "replay_buffer_capacity": 2000,
                   "train_batch_size_per_learner": 32, "env_steps_per_iteration": 50,
                   "updates_per_iteration": 2, "learning_starts": 50,
                   "model_config": {"actor_hidden": [16], "critic_hidden": [16]}},
    },
}


def machine() -> Dict[str, str]:
    """What decides the floating-point bits besides the code."""
    import torch

    return {
        "torch": torch.__version__,
        "numpy": np.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "machine": platform.machine(),
    }


def _config(case: str):
    from importlib.resources import files

    from ray.tune.registry import get_trainable_cls

    from rllib_mappg import register_algorithms
    from rllib_mappg.experiment_files import deep_update, load_packaged_experiment

    register_algorithms()
    spec = CASES[case]
    exp = load_packaged_experiment(files("rllib_mappg") / "tuned_examples", spec["file"])
    config = deep_update(dict(exp.get("config") or {}), spec["config"])
    config = {**config, "env": exp["env"], "seed": 0}
    return get_trainable_cls(exp["run"]).get_default_config().update_from_dict(config)


def run(case: str) -> Dict[str, Any]:
    """Trains ``case`` for ITERATIONS and returns its digest (JSON-serialisable)."""
    algo = _config(case).build_algo()
    try:
        losses = [loss_figures(algo.train()) for _ in range(ITERATIONS)]
        weights = weight_digests(algo)
    finally:
        algo.stop()
    return {"weights": weights, "losses": losses}


if __name__ == "__main__":
    path, cases = sys.argv[1], sys.argv[2:] or list(CASES)
    out = {"machine": machine(), "iterations": ITERATIONS,
           "cases": {case: run(case) for case in cases}}
    with open(path, "w") as f:
        json.dump(out, f, indent=1, sort_keys=True)
