"""MAPPG training throughput with 1 and 2 learners, env runners on 1 and 2 nodes.

Every setting runs on a local multi-node Ray cluster (``ray.cluster_utils.Cluster``:
separate raylets on this machine), so the two-node settings take the real
cross-node path (object transfers between raylets, placement by custom resource)
while sharing this machine's cores. Settings, each MAPPG on Spread-3 with
tuned_examples/mappg_spread.yaml's sizes (3200 env steps per iteration, 2 env runners
x 32 envs):

- ``1 learner, 1 node``: the local learner in the driver; both runners on the head;
- ``2 learners, 1 node``: ``num_learners=2`` (1600 env steps per learner, so each
  update still sees 3200);
- ``1 learner, 2 nodes``: one runner on each node (a ``runner_slot`` resource);
- ``2 learners, 2 nodes``: both.

Reported per setting: env steps per wall second over whole aux cycles (warm-up cycle
dropped), and the aux-phase figures of the last aux phase (the same keys for every
setting; the values come from different data). On a 2-core machine more processes
only contend for the same cores: the point is that the path works and what it
costs, not a speed-up.

Usage (repository root, package virtualenv)::

    python benchmarks/scaling.py --json results/scaling/scaling.json
    python benchmarks/scaling.py --quick     # smoke run (numbers not meaningful)
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any, Dict

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench_common import tuned_mappg_config, write_json  # noqa: E402
os.environ.setdefault("RAY_DEDUP_LOGS", "0")

SETTINGS = [
    ("1 learner, 1 node", 0, 1),
    ("2 learners, 1 node", 2, 1),
    ("1 learner, 2 nodes", 0, 2),
    ("2 learners, 2 nodes", 2, 2),
]
AUX_KEYS = ("aux_value_loss", "aux_kl", "aux_loss")


def build_config(num_learners: int, quick: bool):
    config = tuned_mappg_config("mappg_spread.yaml")
    total = 3200 if not quick else 400
    config.training(train_batch_size_per_learner=total // max(1, num_learners))
    config.env_runners(num_env_runners=2, num_cpus_per_env_runner=0.5,
                       num_envs_per_env_runner=32 if not quick else 4,
                       custom_resources_per_env_runner={"runner_slot": 1})
    config.learners(num_learners=num_learners,
                    num_cpus_per_learner=0.5 if num_learners else "auto")
    config.debugging(seed=0)
    return config


def measure(name: str, num_learners: int, num_nodes: int, cycles: int, quick: bool) -> Dict[str, Any]:
    import ray
    from ray.cluster_utils import Cluster

    from rllib_mappg.names import CRITIC_MODULE_ID

    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 2, "resources": {"runner_slot": 2 if num_nodes == 1 else 1}})
    if num_nodes == 2:
        cluster.add_node(num_cpus=1, resources={"runner_slot": 1})
    ray.init(address=cluster.address, log_to_driver=False)
    cluster.wait_for_nodes()
    try:
        algo = build_config(num_learners, quick).build_algo()
        try:
            nodes = sorted(set(algo.env_runner_group.foreach_env_runner(
                lambda runner: ray.get_runtime_context().get_node_id(),
                local_env_runner=False)))
            k = algo.config.aux_interval
            for _ in range(k):  # warm-up cycle
                algo.train()
            steps, t0 = 0, time.perf_counter()
            aux: Dict[str, float] = {}
            for _ in range(cycles * k):
                result = algo.train()
                steps += int(result["env_runners"]["num_env_steps_sampled"])
                if result["mappg"]["aux_phase_ran"]:
                    learners = result["learners"]
                    aux = {key: float(learners["shared_policy"][key]) for key in AUX_KEYS}
                    aux["aux_critic_loss"] = float(learners[CRITIC_MODULE_ID]["aux_critic_loss"])
                    aux["aux_num_sequences"] = float(
                        learners["__all_modules__"]["aux_num_sequences"])
            wall = time.perf_counter() - t0
        finally:
            algo.stop()
    finally:
        ray.shutdown()
        cluster.shutdown()
    return {"setting": name, "num_learners": num_learners, "nodes": num_nodes,
            "runner_nodes": len(nodes), "iterations": cycles * k, "env_steps": steps,
            "wall_s": wall, "env_steps_per_s": steps / wall, "aux_phase": aux}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cycles", type=int, default=3, help="aux cycles timed per setting")
    parser.add_argument("--quick", action="store_true", help="tiny batches, 1 cycle")
    parser.add_argument("--json", default="scaling.json", help="output file")
    args = parser.parse_args(argv)
    cycles = 1 if args.quick else args.cycles
    load_before = os.getloadavg()
    rows = [measure(name, nl, nn, cycles, args.quick) for name, nl, nn in SETTINGS]
    base = rows[0]["env_steps_per_s"]
    print(f"MAPPG Spread-3, {cycles} aux cycles per setting, {os.cpu_count()} CPUs\n")
    print("| setting | runner nodes | env steps/s | vs 1 learner, 1 node |")
    print("|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['setting']} | {r['runner_nodes']} | {r['env_steps_per_s']:,.0f} | "
              f"{r['env_steps_per_s'] / base:.2f}x |")
    print("\nLast aux phase of each setting:\n")
    keys = list(rows[0]["aux_phase"])
    print("| setting | " + " | ".join(keys) + " |")
    print("|---|" + "---:|" * len(keys))
    for r in rows:
        print(f"| {r['setting']} | " + " | ".join(
            f"{r['aux_phase'].get(k, float('nan')):.4g}" for k in keys) + " |")
    write_json(args.json, {"quick": args.quick, "rows": rows}, load_before=load_before)


if __name__ == "__main__":
    main()
