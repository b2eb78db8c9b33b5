"""What the package's algorithms share at run time (their configs share
``rllib_mappg.multi_agent_config``)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ray.rllib.env.env_runner_group import EnvRunnerGroup
from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED

from rllib_mappg.checkpoint_manifest import (
    RESTORE_MARKER,
    CheckpointDamagedError,
    is_intact,
    verify_checkpoint,
    write_manifest,
)
from rllib_mappg.envs import EnvOutputError
from rllib_mappg.rllib_internals import algorithm as rllib_algorithm

logger = logging.getLogger(__name__)


def raise_env_output_errors(episodes: Sequence[Any]) -> None:
    """Raises the first EnvOutputError a remote runner handed back among its episodes.

    ``SeededMultiAgentEnvRunner.sample`` returns it instead of raising (RLlib would
    kill the runner and keep only "actor died"): stop the run with the env
    adapter's message rather than train around the bad data.
    """
    for item in episodes:
        if isinstance(item, EnvOutputError):
            raise item


def sample_env_steps(group: EnvRunnerGroup, max_env_steps: int,
                     sample_timeout_s: float) -> Tuple[List[Any], List[Dict[str, Any]]]:
    """Episodes and runner metrics of at least ``max_env_steps`` env steps.

    RLlib's ``synchronous_parallel_sample`` (new stack, with metrics), but it stops
    at the first EnvOutputError a remote runner hands back. RLlib's loop counts
    that reply as 0 steps and samples again, and the failed runner then dies
    stepping its broken episode: the error surfaced only after
    ``sample_timeout_s`` (60 s by default) of restarts.
    """
    episodes: List[Any] = []
    stats: List[Dict[str, Any]] = []
    steps = 0
    while steps < max_env_steps:
        if group.num_remote_env_runners() <= 0:
            runner = group.local_env_runner
            replies = [(runner.sample(), runner.get_metrics())]
        else:
            replies = group.foreach_env_runner(lambda r: (r.sample(), r.get_metrics()),
                                               local_env_runner=False,
                                               timeout_seconds=sample_timeout_s)
            if not replies or group.num_healthy_remote_env_runners() <= 0:
                logger.warning(
                    "No samples from the remote env runners (none answered within "
                    "sample_timeout_s=%s s, or none is healthy); raise sample_timeout_s "
                    "for slow envs.", sample_timeout_s)
                break
        for runner_episodes, runner_stats in replies:
            raise_env_output_errors(runner_episodes)
            episodes.extend(runner_episodes)
            stats.append(runner_stats)
            steps += int(runner_stats.get(NUM_ENV_STEPS_SAMPLED, 0))
    return episodes, stats


class LocalEvaluationMixin:
    """``evaluate()`` that also works where no evaluation runners were configured.

    Mix in before ``Algorithm``.
    """

    def evaluate(self, parallel_train_future=None) -> Dict[str, Any]:
        """RLlib's ``evaluate()``, also where no evaluation runners were configured.

        RLlib evaluates on the training group's local env runner when there is no
        evaluation group, but with remote env runners (every tuned example) that
        runner has no env, so ``Algorithm.from_checkpoint(path).evaluate()`` failed.
        The first such call builds a local evaluation env runner from
        ``evaluation_config`` (so a user's settings apply); training runs that never
        evaluate pay nothing for it.
        """
        if self.eval_env_runner_group is None and getattr(self.env_runner, "env", None) is None:
            env_creator = rllib_algorithm.env_creator(
                self, self.evaluation_config.env, self.evaluation_config)
            # Only reached with evaluation_num_env_runners == 0 (RLlib builds the
            # group itself otherwise), so this group is its local runner alone.
            self.eval_env_runner_group = EnvRunnerGroup(
                env_creator=env_creator,
                validate_env=None,
                default_policy_class=self.get_default_policy_class(self.config),
                config=self.evaluation_config,
                logdir=self.logdir,
                tune_trial_id=self.trial_id,
                local_env_runner=True,
                pg_offset=self.config.num_env_runners,
            )
        return super().evaluate(parallel_train_future)


def _local_dir(path: Any, filesystem: Any = None) -> Optional[Path]:
    """``path`` as a local directory, or None for remote storage (not verified)."""
    if filesystem is not None and getattr(filesystem, "type_name", None) != "local":
        return None
    if not isinstance(path, (str, os.PathLike)):
        return None
    if "://" in str(path):
        return None
    return Path(os.path.abspath(os.path.expanduser(str(path))))


def _absolute(path: Any, filesystem: Any = None) -> Any:
    """A local ``path`` as an absolute one (``~`` expanded); anything else unchanged.

    RLlib hands paths to ``pyarrow.fs.FileSystem.from_uri``, which refuses a
    relative one ("URI has empty scheme") and does not expand ``~``; the manifest
    check already reads the expanded path, so RLlib now reads the same files.
    Absolute paths and "" (RLlib's own error) pass as they are.
    """
    local = _local_dir(path, filesystem)
    if local is None or not os.fspath(path) or os.path.isabs(os.fspath(path)):
        return path
    return str(local)


class VerifiedCheckpointMixin:
    """Checkpoints with a content manifest, checked on every way back in.

    ``save_to_path`` (also what Tune's checkpoints call) writes
    ``rllib_mappg_manifest.json`` after RLlib's files (``checkpoint_manifest``);
    ``from_checkpoint`` checks it before RLlib unpickles anything, and
    ``restore_from_path`` before it loads. Tune's resume (``load_checkpoint``)
    restores from the checkpoint ``--resume`` chose (``tune_logs.restore_points``),
    and from the newest intact checkpoint of the trial in place of a damaged one,
    with a warning: the iteration counter comes from the restored state. A
    checkpoint without a manifest (RLlib's own, or from an older version of this
    package) loads as before, with a warning. All three take a relative local path
    (or one starting with ``~``), which RLlib alone refuses. RLlib's
    ``Algorithm.from_checkpoint`` on its base class reads the path before it knows
    the class, so it still needs an absolute one (docs/evaluation.md).

    Mix in before ``Algorithm``.
    """

    def save_to_path(self, path=None, *, state=None, filesystem=None, **kwargs) -> str:
        """RLlib's ``save_to_path``, then the manifest of what it wrote."""
        if path is not None:
            path = _absolute(path, filesystem)
        path = super().save_to_path(path, state=state, filesystem=filesystem, **kwargs)
        local = _local_dir(path, filesystem)
        if local is not None and local.is_dir():
            write_manifest(local, training_iteration=self.training_iteration)
        return path

    @classmethod
    def from_checkpoint(cls, path, filesystem=None, **kwargs):
        """RLlib's ``from_checkpoint``, after checking the checkpoint's manifest."""
        path = _absolute(path, filesystem)
        _verify_or_warn(_local_dir(path, filesystem))
        return super().from_checkpoint(path, filesystem, **kwargs)

    def restore_from_path(self, path, *args, **kwargs):
        """RLlib's ``restore_from_path``, after checking the checkpoint's manifest;
        then every remote env runner gets the restored weights."""
        path = _absolute(path, kwargs.get("filesystem"))
        local = _local_dir(path, kwargs.get("filesystem"))
        if local is not None and isinstance(kwargs.get("component"), str):
            local = local / kwargs["component"]
        _verify_or_warn(local)
        out = super().restore_from_path(path, *args, **kwargs)
        push_learner_weights_to_remote_runners(self)
        return out

    def load_checkpoint(self, checkpoint_dir: str) -> None:
        # A resume (tune_logs.restore_points) may have chosen another checkpoint of
        # this trial than the one Tune registered: a newer complete one, or an
        # intact one in place of a damaged one.
        marker = Path(checkpoint_dir).parent / RESTORE_MARKER
        if marker.is_file():
            chosen = marker.parent / marker.read_text().strip()
            marker.unlink()
            if chosen.name.startswith("checkpoint_") and is_intact(chosen):
                logger.warning("Restoring from %s instead of %s, as the resume chose.",
                               chosen, checkpoint_dir)
                checkpoint_dir = str(chosen)
        try:
            verify_checkpoint(checkpoint_dir)
        except CheckpointDamagedError as e:
            if e.fallback is None:
                raise
            logger.warning("%s Restoring from that one instead.", e)
            checkpoint_dir = str(e.fallback)
        super().load_checkpoint(checkpoint_dir)


def push_learner_weights_to_remote_runners(algo: Any) -> None:
    """Sets every remote (training and evaluation) env runner's modules to the
    learner's weights, waiting until each runner has them.

    RLlib 2.61's ``restore_from_path`` syncs the restored weights with
    ``sync_weights``, which sends them as an asynchronous request that the actor
    manager drops while an earlier request to that runner is still in flight (during
    a restore, the runner-state sync just before it): after
    ``Algorithm.from_checkpoint`` or a Tune resume the remote runners could go on
    acting with their freshly built, untrained weights until the next training
    iteration synced them (tests/test_evaluation.py).
    """
    learner_group = getattr(algo, "learner_group", None)
    if learner_group is None:
        return
    for group in (algo.env_runner_group, algo.eval_env_runner_group):
        if group is None or group.num_remote_env_runners() == 0:
            continue
        # The runners hold the acting modules only (no critic).
        module_ids = group.foreach_env_runner(
            lambda r: list(r.module.keys()), local_env_runner=False)[0]
        state = learner_group.get_state(
            components=[f"learner/rl_module/{m}" for m in module_ids], inference_only=True)["learner"]
        group.foreach_env_runner(lambda r, s=state: r.set_state(s), local_env_runner=False)


def _verify_or_warn(path: Optional[Path]) -> None:
    if path is None or not path.exists():
        return  # RLlib's own error names a missing path
    if verify_checkpoint(path) is None:
        logger.warning(
            "%s has no rllib_mappg_manifest.json (written by RLlib itself or an older "
            "rllib_mappg): its files cannot be checked for damage. Load only "
            "checkpoints you trust: they are pickles, and unpickling runs code.", path)
