"""cProfile of MAPPG's learner connector pipeline on one Spread-3 iteration.

The pipeline turns an iteration's episodes into the padded train batch (RLlib's
default learner pieces with the package's ArrayAddOneTs and ArrayZeroPad in place of
RLlib's bootstrap-step and padding pieces, the package's agent order, the recurrent
critic's pass and GAE in CentralisedCriticGAE); benchmarks/phase_limit.py shows it is
the policy phase's main distance from its plain-torch limit. Prints the
top functions by cumulative time over 3 calls (after one warm-up call).

Usage (repository root, package virtualenv, quiet cores)::

    python benchmarks/profile_learner_connector.py              # Spread-3
    python benchmarks/profile_learner_connector.py --agents 8   # Spread-8
"""

from __future__ import annotations

import copy
import cProfile
import os
import pstats

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench_common import tuned_mappg_config  # noqa: E402


def main(argv=None) -> None:
    import argparse

    import ray

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agents", type=int, default=3, help="Spread size N (3)")
    parser.add_argument("--top", type=int, default=30, help="functions printed (30)")
    args = parser.parse_args(argv)
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    config = tuned_mappg_config("mappg_spread.yaml")
    config.environment(env_config={**config.env_config, "N": args.agents, "backend": "numpy"})
    config.env_runners(num_env_runners=0, num_envs_per_env_runner=64).debugging(seed=0)
    algo = config.build_algo()
    try:
        learner = algo.learner_group._learner  # the local learner (num_learners=0)
        episodes = algo.env_runner.sample(num_timesteps=config.train_batch_size_per_learner)

        def run(copies) -> None:
            for eps in copies:
                learner._learner_connector(rl_module=learner.module, batch={}, episodes=eps,
                                           shared_data={}, metrics=None)

        run([copy.deepcopy(episodes)])
        # Copied before profiling (the pipeline changes the episodes it is given).
        copies = [copy.deepcopy(episodes) for _ in range(3)]
        profile = cProfile.Profile()
        profile.enable()
        run(copies)
        profile.disable()
        pstats.Stats(profile).sort_stats("cumulative").print_stats(args.top)
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
