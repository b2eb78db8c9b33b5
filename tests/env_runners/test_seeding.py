"""Every sub-env of every env runner samples its own random stream (MPE with both
backends, and MaMuJoCo).

RLlib alone gives all sub-envs one stream without a seed (its env pre-check resets
each with seed 42) and overlapping streams across runners with one.
"""

import numpy as np
import pytest

from rllib_mappg.env_runners import LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner
from rllib_mappg.env_runners.seeding import SubEnvSeeder
from tests.algorithms.mappg.test_mappg import tiny

WALKER = {"scenario": "Walker2d", "agent_conf": "2x3", "max_episode_steps": 30}


def config_for(env, seed, num_envs=4, num_env_runners=2):
    if env == "mpe":
        config = tiny(env_config={"scenario": "simple_spread_v3", "N": 3, "backend": "mpe2"})
    elif env == "mpe_numpy":
        config = tiny(env_config={"scenario": "simple_spread_v3", "N": 3, "backend": "numpy"})
    else:
        config = tiny(env="mamujoco", share_policy=False, env_config=WALKER)
    return (config.env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs)
            .debugging(seed=seed))


def initial_states(runner, episodes_per_env=2, limit=25):
    """The global state at t=0 of each episode a runner starts, in sampling order."""
    steps = runner.num_envs * limit * episodes_per_env
    # Actions from the seeded module, so that later episodes (after a Walker2d
    # fall) are reproducible too.
    episodes = runner.sample(num_timesteps=steps, explore=True)
    out = []
    for episode in episodes:
        if episode.env_t_started == 0:
            sa = next(iter(episode.agent_episodes.values()))
            out.append(np.asarray(sa.get_observations(0)["state"]).round(6).tobytes())
    return out


def test_seeder_streams_differ_by_runner_env_and_evaluation_and_repeat_with_a_seed():
    a = SubEnvSeeder(seed=5, worker_index=1, in_evaluation=False).next_seeds(8)
    b = SubEnvSeeder(seed=5, worker_index=2, in_evaluation=False).next_seeds(8)
    e = SubEnvSeeder(seed=5, worker_index=1, in_evaluation=True).next_seeds(8)
    assert len(set(a + b + e)) == 24
    assert SubEnvSeeder(seed=5, worker_index=1, in_evaluation=False).next_seeds(8) == a
    # RLlib's rule gives runner 1's env i and runner 2's env i-1 the same seed.
    assert SubEnvSeeder(seed=6, worker_index=1, in_evaluation=False).next_seeds(8) != b
    # A second initial reset (e.g. the next evaluation) spawns new streams.
    s = SubEnvSeeder(seed=5, worker_index=1, in_evaluation=False)
    assert set(s.next_seeds(8)).isdisjoint(s.next_seeds(8))
    # Without a seed: fresh entropy, different in every instance.
    assert SubEnvSeeder(None, 1, False).next_seeds(4) != SubEnvSeeder(None, 1, False).next_seeds(4)


@pytest.mark.parametrize("env,limit", [("mpe", 25), ("mpe_numpy", 25), ("mamujoco", 30)])
@pytest.mark.parametrize("seed", [None, 5])
@pytest.mark.parametrize("runner_cls", [LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner])
def test_all_sub_envs_of_two_runners_start_distinct_episodes(env, limit, seed, runner_cls):
    config = config_for(env, seed)
    config.validate()
    config.env_runner_cls = runner_cls
    states = []
    for worker_index in (1, 2):
        runner = runner_cls(config=config, worker_index=worker_index)
        states += initial_states(runner, limit=limit)
        runner.stop()
    # Walker2d episodes may end early (a fall), so some envs start more than two.
    assert len(states) >= 2 * 4 * 2
    assert len(set(states)) == len(states)


@pytest.mark.parametrize("env,limit", [("mpe", 25), ("mpe_numpy", 25), ("mamujoco", 30)])
def test_same_seed_same_episodes_other_seed_other_episodes(env, limit):
    def run(seed):
        config = config_for(env, seed)
        config.validate()
        runner = LeanMultiAgentEnvRunner(config=config, worker_index=1)
        try:
            return initial_states(runner, limit=limit)
        finally:
            runner.stop()

    first = run(7)
    assert run(7) == first
    assert set(run(8)).isdisjoint(first)


@pytest.mark.parametrize("env", ["mpe", "mpe_numpy"])
def test_remote_runners_of_an_unseeded_algorithm_sample_distinct_layouts(env):
    algo = config_for(env, None).build_algo()
    try:
        per_runner = algo.env_runner_group.foreach_env_runner(
            lambda r: initial_states(r), local_env_runner=False)
    finally:
        algo.stop()
    states = [s for r in per_runner for s in r]
    assert len(per_runner) == 2 and len(states) == 16
    assert len(set(states)) == 16
