"""How much memory a trial needs at least, from its spaces and sizes, before it is built.

A config can ask for far more than the machine has: ``env_config: {N: 100}`` on
Spread gives every agent's observation a ~60,000-wide global state, and one worker
grew to 19.6 GB before Ray's memory monitor killed processes on the whole node
(including an unrelated run). The estimate counts only the arrays whose size the
config sets, so it is a lower bound: the observation rows of one train batch,
held several times over on the learner (episodes, the padded batch, its tensors)
plus what the algorithm buffers across iterations, and on the env runners the
episodes of one sample plus each sub-env itself. Ray, torch and the networks
come on top.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, Iterable, Optional

import gymnasium as gym
import numpy as np

#: Copies of one train batch's observation rows the learner holds during an update
#: (the episodes, RLlib's batch, the zero-padded batch and its torch tensors).
LEARNER_BATCH_COPIES = 4
#: Copies of one sample's observation rows on the env runners (the running
#: episodes and the numpy'd chunks handed to the driver).
RUNNER_SAMPLE_COPIES = 2
GIB = 1024 ** 3


def space_bytes(space: gym.Space) -> int:
    """Bytes of one sample of ``space`` as numpy holds it (Dict/Tuple: summed)."""
    if isinstance(space, gym.spaces.Dict):
        return sum(space_bytes(s) for s in space.spaces.values())
    if isinstance(space, gym.spaces.Tuple):
        return sum(space_bytes(s) for s in space.spaces)
    if isinstance(space, gym.spaces.Discrete):
        return 8
    shape = getattr(space, "shape", None) or (1,)
    dtype = np.dtype(getattr(space, "dtype", None) or np.float32)
    return int(math.prod(shape)) * dtype.itemsize


def estimate_trial_bytes(*, agent_obs_bytes: Iterable[int], batch_env_steps: int,
                         learner_buffer_bytes: int, num_learners: int,
                         num_env_runners: int, num_envs_per_env_runner: int,
                         env_bytes: int) -> Dict[str, int]:
    """Lower bound of a trial's memory in bytes: {"learner", "env_runners", "total"}.

    Args:
        agent_obs_bytes: bytes of one observation of each agent (an env step holds
            one per agent).
        batch_env_steps: env steps of one train batch per learner.
        learner_buffer_bytes: bytes each learner keeps across iterations (MAPPG's
            aux buffer, MADDPG's replay buffer; 0 for MAPPO).
        num_learners: 0 means one learner in the driver.
        num_env_runners: 0 means one local runner in the driver.
        num_envs_per_env_runner: sub-envs per runner.
        env_bytes: memory of one sub-env (measured when the config built one).
    """
    step = int(sum(agent_obs_bytes))
    learners = max(1, int(num_learners))
    runners = max(1, int(num_env_runners))
    learner = learners * (step * LEARNER_BATCH_COPIES * int(batch_env_steps)
                          + int(learner_buffer_bytes))
    env_runners = (RUNNER_SAMPLE_COPIES * step * learners * int(batch_env_steps)
                   + runners * int(num_envs_per_env_runner) * int(env_bytes))
    return {"learner": learner, "env_runners": env_runners, "total": learner + env_runners}


#: Where Linux states the memory it can give new processes without swapping.
MEMINFO = Path("/proc/meminfo")


def available_bytes() -> Optional[int]:
    """Memory this machine can give a new trial now, or None where it cannot be read.

    The kernel's MemAvailable from /proc/meminfo (the number psutil's
    ``virtual_memory().available`` reports on Linux). Elsewhere psutil, where it
    imports: the package does not depend on it (Ray puts a copy of its own on the
    path once imported).
    """
    try:
        for line in MEMINFO.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                kib = line.split()[1]
                return int(kib) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import psutil
    except ImportError:
        return None
    return int(psutil.virtual_memory().available)


def check_trial_fits_memory(estimate: Dict[str, int], available: Optional[int], *,
                            what: str, name: str) -> None:
    """Raises ValueError when the estimate exceeds ``available`` bytes.

    ``what`` says where the numbers came from (agents, widths, batch); the message
    adds what to lower. ``available`` None (not known on this machine): no check.
    """
    if available is None or estimate["total"] <= available:
        return
    raise ValueError(
        f"Invalid {name}: this trial needs at least {estimate['total'] / GIB:.1f} GiB "
        f"(learner {estimate['learner'] / GIB:.1f} GiB, env runners "
        f"{estimate['env_runners'] / GIB:.1f} GiB; {what}), more than the "
        f"{available / GIB:.1f} GiB this machine has available. Lower the number of "
        "agents (env_config N), train_batch_size_per_learner, num_envs_per_env_runner, "
        "or what the algorithm buffers (aux_interval; replay_buffer_capacity)."
    )
