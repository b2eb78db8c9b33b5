"""MAPPO training iterations with and without the learner's thread shards, side by side.

Builds the tuned MAPPO config of one benchmark env twice in one process, with
``learner_thread_shards`` 1 (each minibatch in one pass on the learner's intra-op
threads) and "auto" (two thread shards on 2 cores), and alternates their ``train()``
iterations after one warm-up each, so both see the same machine over the same minutes
(on this VM, runs minutes apart differ by up to 20%). Prints the median wall time per
iteration, env steps/s, and the policy phase and sampling times.

Usage (repository root, package virtualenv, quiet cores)::

    python benchmarks/shards_ab.py --env spread3_numpy --iterations 8
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import throughput  # noqa: E402  (benchmarks/, the script's own folder)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="spread3_numpy", choices=sorted(throughput.ENVS))
    parser.add_argument("--iterations", type=int, default=8, help="timed per variant (8)")
    args = parser.parse_args(argv)
    sys.path.insert(0, throughput.REPO)
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    algos = {}
    try:
        for shards in (1, "auto"):
            cfg = throughput.make_config(args.env, mappo=True)
            cfg.training(learner_thread_shards=shards)
            algos[shards] = cfg.build_algo()
        rows = {k: [] for k in algos}
        for algo in algos.values():
            algo.train()
        for i in range(args.iterations):
            for k in (list(algos) if i % 2 == 0 else list(algos)[::-1]):
                t0 = time.perf_counter()
                result = algos[k].train()
                rows[k].append((time.perf_counter() - t0, result["mappg"]["policy_phase_time_s"],
                                result["mappg"]["sample_time_s"]))
        batch = int(algos[1].config.total_train_batch_size)
    finally:
        for algo in algos.values():
            algo.stop()
        ray.shutdown()
    print(f"MAPPO {throughput.ENVS[args.env]['label']}, {args.iterations} alternating iterations "
          f"each, medians\n")
    print("| learner_thread_shards | wall s / iteration | env steps/s | policy phase s | sampling s |")
    print("|---|---:|---:|---:|---:|")
    for k, r in rows.items():
        wall, policy, sample = (statistics.median(x) for x in zip(*r))
        print(f"| {k} | {wall:.3f} | {batch / wall:,.0f} | {policy:.3f} | {sample:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
