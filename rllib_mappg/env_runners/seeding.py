"""Independent random streams for every sub-env of every env runner.

RLlib 2.61 gets this wrong in two ways (measured, see the developers' notes):

- its env pre-check (``check_multiagent_environments``, on unless
  ``disable_env_checking``) calls ``reset(seed=42)`` on each sub-env while the
  runner builds its envs; with ``config.seed=None`` nothing reseeds them, so every
  sub-env of every runner replays one random stream (one MPE layout per batch);
- with a seed, runner k seeds its sub-env i with ``seed + k + i``, so the streams of
  neighbouring runners overlap (2 runners x 32 envs hold 33 distinct streams).

The rule here: each *initial reset* of a runner's vector env (the first ``sample()``,
and RLlib's re-reset before each episode-count evaluation) draws one seed per sub-env
from a ``numpy.random.SeedSequence`` owned by the runner. Its entropy is
``config.seed`` when set (so the same seed gives the same episodes in a fresh
process) and fresh OS entropy otherwise; its spawn key is (evaluation flag, runner
index), so no two runners, and no training and evaluation runner, share a stream;
successive initial resets spawn new children, so repeated evaluations do not replay
one set of layouts.
"""

from __future__ import annotations

from typing import List, Optional

import numpy as np


class SubEnvSeeder:
    """Hands out one independent integer seed per sub-env for each initial reset.

    Args:
        seed: ``config.seed`` (None: fresh OS entropy, different in every process).
        worker_index: the env runner's index (0 for the local runner).
        in_evaluation: True for evaluation runners (their own streams).
    """

    def __init__(self, seed: Optional[int], worker_index: int, in_evaluation: bool) -> None:
        self._root = np.random.SeedSequence(
            entropy=None if seed is None else int(seed),
            spawn_key=(int(bool(in_evaluation)), int(worker_index or 0)),
        )

    def next_seeds(self, num_envs: int) -> List[int]:
        """Seeds for ``num_envs`` sub-envs, from fresh children of the runner's stream."""
        return [int(child.generate_state(1, np.uint64)[0]) for child in self._root.spawn(num_envs)]


def make_seeder(env_runner) -> SubEnvSeeder:
    """The seeder for an RLlib ``EnvRunner`` (reads its config and worker index)."""
    config = env_runner.config
    return SubEnvSeeder(
        seed=config.seed,
        worker_index=env_runner.worker_index or 0,
        in_evaluation=bool(getattr(config, "in_evaluation", False)),
    )
