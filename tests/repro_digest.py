"""Runs a tiny seeded MAPPG training and writes a digest of what it produced.

Used by ``tests/test_reproducibility.py``, which runs it in fresh processes with
different ``PYTHONHASHSEED`` values: any iteration over a set or a hash-ordered
structure that reaches the RNG streams, the batch layout or the module build order
shows up as a digest mismatch.

    python -m tests.repro_digest OUT.json CASE [CASE ...]    # CASE: a key of CASES

(as a module from the repository root: run as a file, its folder would come first
on sys.path and tests/torch would shadow torch).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from typing import Any, Dict, List

# Before torch/ray load: one torch thread, so thread scheduling cannot reorder
# floating-point reductions; a fresh local Ray instance, not a running cluster.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAY_ADDRESS", "local")

import numpy as np  # noqa: E402

from rllib_mappg import MAPPGConfig  # noqa: E402

MODEL = {"gru_hidden": 8, "hidden": [8], "input_size": 8}
CASES: Dict[str, Dict[str, Any]] = {
    "mpe_shared": dict(env="mpe", env_config={"scenario": "simple_spread_v3", "N": 3},
                       share_policy=True),
    "mpe_per_agent": dict(env="mpe", env_config={"scenario": "simple_spread_v3", "N": 3},
                          share_policy=False),
    # RLlib's own sampling loop (not in the test: the lean runner is the default).
    "mpe_shared_stock": dict(env="mpe", env_config={"scenario": "simple_spread_v3", "N": 3},
                             share_policy=True, use_lean_env_runner=False),
    "mamujoco": dict(env="mamujoco",
                     env_config={"scenario": "Walker2d", "agent_conf": "2x3",
                                 "max_episode_steps": 40},
                     share_policy=False),
}


def _sha(arrays: List[np.ndarray], names: Any = ()) -> str:
    h = hashlib.sha256(repr(list(names)).encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _episode_actions(episodes) -> Dict[str, List[List[float]]]:
    """Every agent's actions, per episode chunk, in the order the runner returned them."""
    out: Dict[str, List[List[float]]] = {}
    for i, episode in enumerate(episodes):
        for aid in sorted(episode.agent_episodes):
            acts = np.asarray(episode.agent_episodes[aid].get_actions(), dtype=np.float64)
            out[f"{i}/{aid}"] = acts.reshape(len(acts), -1).tolist()
    return out


def loss_figures(result: Dict[str, Any]) -> Dict[str, Dict[str, str]]:
    """Every module's loss figures of one training result, exactly (``repr``: NaN, an
    aux figure of a no-aux iteration, equals itself)."""
    return {
        str(mid): {k: repr(float(v)) for k, v in sorted(values.items())
                   if "loss" in k and np.isscalar(v)}
        for mid, values in sorted(result["learners"].items(), key=lambda kv: str(kv[0]))
        if isinstance(values, dict)
    }


def weight_digests(algo) -> Dict[str, str]:
    """A SHA-256 of each learner module's weights."""
    modules = algo.learner_group.get_state(components="learner/rl_module")["learner"]["rl_module"]
    return {
        str(mid): _sha([np.asarray(params[k]) for k in sorted(params)], sorted(params))
        for mid, params in sorted(modules.items(), key=lambda kv: str(kv[0]))
    }


def run(case: str, iterations: int = 3) -> Dict[str, Any]:
    """Trains ``case`` for ``iterations`` and returns its digest (JSON-serialisable)."""
    spec = dict(CASES[case])
    config = (
        MAPPGConfig()
        .environment(spec.pop("env"), env_config=spec.pop("env_config"))
        .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
        .training(train_batch_size_per_learner=120, num_epochs=1, aux_interval=2,
                  aux_epochs=1, aux_critic_epochs=1, **spec)
        .rl_module(model_config=MODEL)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    runner = algo.env_runner
    sampled: Dict[str, Any] = {}
    stock_sample = runner.sample

    def recording_sample(*args, **kwargs):
        episodes = stock_sample(*args, **kwargs)
        # Copied now: with num_learners=0 the learner connector edits the episodes.
        sampled["actions"] = _episode_actions(episodes)
        return episodes

    runner.sample = recording_sample
    try:
        losses = [loss_figures(algo.train()) for _ in range(iterations)]
        weights = weight_digests(algo)
    finally:
        algo.stop()
    return {
        "module_ids": sorted(str(m) for m in weights),
        "weights": weights,
        "losses": losses,
        "actions_sha": _sha([np.asarray(v) for _, v in sorted(sampled["actions"].items())]),
        "actions": sampled["actions"],
    }


def set_order() -> List[str]:
    """How this process iterates a set of the envs' agent ids (hash dependent)."""
    return list({"agent_0", "agent_1", "agent_2"})


if __name__ == "__main__":
    # Several cases in one process share one Ray start-up.
    path, cases = sys.argv[1], sys.argv[2:]
    out = {"set_order": set_order(), "cases": {case: run(case) for case in cases}}
    with open(path, "w") as f:
        json.dump(out, f, indent=1, sort_keys=True)
