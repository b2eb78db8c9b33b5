"""Asked for n episodes, both env runners start exactly n and wait for all of them:
the evaluated mean is the sequential one, also where short episodes are the bad ones."""

import gymnasium as gym
import numpy as np
import pytest
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.tune.registry import register_env

from rllib_mappg.env_runners import LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner
from rllib_mappg.envs.base import GlobalStateMultiAgentEnv
from rllib_mappg.names import EVALUATION_EPISODE_LENS_KEY, EVALUATION_TEAM_RETURNS_KEY, TEAM_RETURN_KEY
from tests.algorithms.mappg.test_mappg import tiny

LIMIT = 30
#: Expected length (= return per agent and step) of one episode: it falls at a step
#: drawn uniformly from 3..10 with probability 1/2, else runs to the time limit.
TRUE_MEAN_LENGTH = 0.5 * 6.5 + 0.5 * LIMIT


class FallingParallelEnv:
    """Two agents; each episode ends early (terminated) with probability 1/2, else at
    the time limit (truncated). Reward 1 per agent and step: the return is the length,
    so a sampler that keeps the short episodes reports a low return."""

    possible_agents = ["a0", "a1"]
    state_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def __init__(self):
        self.agents, self.rng, self.t, self.fall = [], np.random.default_rng(), 0, None

    def observation_space(self, agent):
        return gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def action_space(self, agent):
        return gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t, self.agents = 0, list(self.possible_agents)
        self.fall = int(self.rng.integers(3, 11)) if self.rng.random() < 0.5 else None
        return self._obs(), {a: {} for a in self.agents}

    def _obs(self):
        return {a: np.array([self.t, 0], np.float32) for a in self.possible_agents}

    def step(self, actions):
        self.t += 1
        fell, timeout = self.fall == self.t, self.t >= LIMIT
        if fell or timeout:
            self.agents = []
        ags = self.possible_agents
        return (self._obs(), {a: 1.0 for a in ags}, {a: fell for a in ags},
                {a: timeout and not fell for a in ags}, {a: {} for a in ags})

    def state(self):
        return np.array([self.t, 1], np.float32)

    def close(self):
        pass


@pytest.fixture(scope="module", autouse=True)
def falling_env():
    register_env("falling_toy", lambda cfg: GlobalStateMultiAgentEnv(FallingParallelEnv(), episode_limit=LIMIT))


class CountEnds(RLlibCallback):
    ends = 0

    def on_episode_end(self, **kwargs):
        type(self).ends += 1


def lengths(runner_cls, num_envs, calls=25, n=8):
    config = tiny(env="falling_toy", env_config={}).env_runners(num_envs_per_env_runner=num_envs)
    config.callbacks(CountEnds)
    config.validate()
    runner = runner_cls(config=config, worker_index=0)
    out = []
    try:
        for _ in range(calls):
            CountEnds.ends = 0
            episodes = runner.sample(num_episodes=n, explore=False)
            assert len(episodes) == n and all(e.is_done for e in episodes)
            # No episode beyond the n asked for ran to its end.
            assert CountEnds.ends == n
            # Reported over exactly these episodes (a runner's metrics are Stats objects).
            reported = runner.get_metrics()["episode_len_mean"].peek()
            assert reported == pytest.approx(np.mean([len(e) for e in episodes]))
            out += [len(e) for e in episodes]
    finally:
        runner.stop()
    return np.array(out, dtype=float)


@pytest.mark.parametrize("runner_cls", [LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner], ids=["lean", "stock"])
def test_episode_count_sampling_is_not_biased_towards_short_episodes(runner_cls):
    sequential = lengths(runner_cls, num_envs=1)
    batched = lengths(runner_cls, num_envs=8)
    # Eight sub-envs, eight episodes a call: the first eight to end would be mostly
    # falls (mean length about 11.5 here, against 18.25).
    se = np.hypot(sequential.std(), batched.std()) / np.sqrt(len(batched))
    assert abs(batched.mean() - sequential.mean()) < 2.5 * se, (batched.mean(), sequential.mean(), se)
    assert abs(batched.mean() - TRUE_MEAN_LENGTH) < 2.5 * batched.std() / np.sqrt(len(batched))


def test_fewer_episodes_than_sub_envs():
    for runner_cls in (LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner):
        assert len(lengths(runner_cls, num_envs=8, calls=3, n=3)) == 9


def test_an_evaluation_lists_every_episode_it_ran():
    config = tiny(env="falling_toy", env_config={}).env_runners(num_envs_per_env_runner=4).evaluation(
        evaluation_interval=1, evaluation_duration=6, evaluation_duration_unit="episodes",
        evaluation_num_env_runners=0, evaluation_config={"explore": False})
    algo = config.build_algo()
    try:
        for _ in range(2):
            ev = algo.train()["evaluation"]["env_runners"]
            returns, lens = ev[EVALUATION_TEAM_RETURNS_KEY], ev[EVALUATION_EPISODE_LENS_KEY]
            assert len(returns) == len(lens) == ev["num_episodes"] == 6
            assert np.mean(returns) == pytest.approx(ev[TEAM_RETURN_KEY])
            assert np.mean(lens) == pytest.approx(ev["episode_len_mean"])
            # Two agents, team reward 2 per step: the team return is twice the length.
            np.testing.assert_allclose(returns, 2.0 * np.asarray(lens))
        # Training results carry no per-episode lists.
        assert EVALUATION_TEAM_RETURNS_KEY not in algo.train()["env_runners"]
    finally:
        algo.stop()
