"""Does the learner see what the actors saw? Replays freshly sampled episodes through the
learner's own pipeline and compares the policy's outputs with those recorded at acting.

Usage (repository root):
    python analysis/recurrent_replay_check.py CHECKPOINT [--timesteps N]

Restores the checkpoint (``Algorithm.from_checkpoint``), samples ``--timesteps`` env steps
per remote env runner with sampled actions, runs the episodes through the learner's
connector pipeline (the bootstrap step, the GRU's ``max_seq_len`` chunks with STATE_IN at
each chunk start from the recorded states, zero-padding, the loss mask) and through each
actor's ``forward_train``, and prints, per actor and per position inside a chunk, the
largest difference between the distribution inputs recomputed there and those the env
runner recorded when it acted. Where every observation is paired with its own action and
each chunk starts from the state the actor really had, the difference is 0 (up to float
summation order); a defect in any of these shows as a difference that grows with the
position in the chunk or sits at the chunk start.
"""

from __future__ import annotations

import argparse
import sys
from typing import List, Optional

import numpy as np


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="Algorithm checkpoint directory (.../checkpoint_00000N)")
    p.add_argument("--timesteps", type=int, default=3000,
                   help="Env steps to sample per remote env runner (default 3000)")
    args = p.parse_args(argv)
    if args.timesteps < 1:
        p.error("--timesteps must be >= 1")

    import torch
    from ray.rllib.algorithms.algorithm import Algorithm
    from ray.rllib.core.columns import Columns

    from rllib_mappg.names import CRITIC_MODULE_ID
    from rllib_mappg.rllib_internals.learner import learner_connector

    algo = Algorithm.from_checkpoint(args.checkpoint)
    try:
        if algo.env_runner_group.num_remote_env_runners() == 0:
            print("The checkpoint's config has no remote env runners; sampling on the local one.")
            episodes = algo.env_runner.sample(num_timesteps=args.timesteps, explore=True)
        else:
            episodes = [e for eps in algo.env_runner_group.foreach_env_runner(
                lambda r, n=args.timesteps: r.sample(num_timesteps=n, explore=True),
                local_env_runner=False) for e in eps]
        learner = algo.learner_group._learner  # the local learner (num_learners 0)
        batch = learner_connector(learner)(rl_module=learner.module, batch={}, episodes=episodes,
                                           shared_data={}, metrics=None)
        worst = 0.0
        for mid, columns in batch.items():
            if mid == CRITIC_MODULE_ID or Columns.ACTION_DIST_INPUTS not in columns:
                continue
            tensors = {k: (torch.as_tensor(v) if isinstance(v, np.ndarray) else
                           {kk: torch.as_tensor(vv) for kk, vv in v.items()} if isinstance(v, dict) else v)
                       for k, v in columns.items()}
            with torch.no_grad():
                out = learner.module[mid].forward_train(tensors)
            recorded = np.asarray(columns[Columns.ACTION_DIST_INPUTS])
            replayed = out[Columns.ACTION_DIST_INPUTS].numpy()
            mask = np.asarray(columns[Columns.LOSS_MASK]).astype(bool)
            diff = np.abs(recorded - replayed).max(axis=-1)
            worst = max(worst, float(diff[mask].max()))
            print(f"{mid}: {int(mask.sum())} steps in {recorded.shape[0]} chunks of {recorded.shape[1]}; "
                  f"largest |recorded - replayed| {diff[mask].max():.3g}")
            by_pos = [diff[:, t][mask[:, t]] for t in range(recorded.shape[1])]
            print("  by position in the chunk: " + " ".join(
                f"{t}:{d.max():.2g}" for t, d in enumerate(by_pos) if d.size))
        print(f"largest difference over all actors: {worst:.3g}")
    finally:
        algo.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
