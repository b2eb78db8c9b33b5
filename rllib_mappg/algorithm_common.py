"""What the package's algorithms share at run time (their configs share
``rllib_mappg.multi_agent_config``)."""

from __future__ import annotations

from typing import Any, Dict, Sequence

from ray.rllib.env.env_runner_group import EnvRunnerGroup

from rllib_mappg.envs import EnvOutputError


def raise_env_output_errors(episodes: Sequence[Any]) -> None:
    """Raises the first EnvOutputError a remote runner handed back among its episodes.

    ``SeededMultiAgentEnvRunner.sample`` returns it instead of raising (RLlib would
    kill the runner and keep only "actor died"): stop the run with the env
    adapter's message rather than train around the bad data.
    """
    for item in episodes:
        if isinstance(item, EnvOutputError):
            raise item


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
            _, env_creator = self._get_env_id_and_creator(
                self.evaluation_config.env, self.evaluation_config)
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

