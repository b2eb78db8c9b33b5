"""Input checks of the adapter base class (rllib_mappg.envs.base): bad env data fails
at the step that produced it, with a message naming the agent, the key and the step."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from ray.tune.registry import register_env

from rllib_mappg import MAPPGConfig
from rllib_mappg.envs.base import EnvOutputError, GlobalStateMultiAgentEnv

AGENTS = ["a0", "a1"]


class FakeParallel:
    """A tiny PettingZoo-parallel-style env with ``state()``.

    Every agent observes the step count t; the state is t as well. ``bad`` maps
    ``(t, agent, key)`` (agent None for "state") to what the env returns instead, so
    a test can corrupt exactly one observation, state or reward.
    """

    def __init__(self, *, obs_shape=(3,), state_shape=(4,), action_space=None, bad=None,
                 obs_dtype=np.float32):
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.obs_shape = obs_shape
        self.obs_dtype = obs_dtype
        self.state_space = gym.spaces.Box(-np.inf, np.inf, state_shape, np.float32)
        self._action_space = action_space or gym.spaces.Discrete(2)
        self.bad = bad or {}
        self.t = 0

    def observation_space(self, agent):
        return gym.spaces.Box(-np.inf, np.inf, self.obs_shape, self.obs_dtype)

    def action_space(self, agent):
        return self._action_space

    def _obs(self):
        return {
            a: self.bad.get((self.t, a, "obs"), np.full(self.obs_shape, self.t, self.obs_dtype))
            for a in self.possible_agents
        }

    def reset(self, seed=None, options=None):
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.possible_agents}

    def step(self, actions):
        self.t += 1
        ags = self.possible_agents
        rewards = {a: self.bad.get((self.t, a, "reward"), 1.0) for a in ags}
        return self._obs(), rewards, {a: False for a in ags}, {a: False for a in ags}, {a: {} for a in ags}

    def state(self):
        return self.bad.get((self.t, None, "state"), np.full(self.state_space.shape, self.t, np.float32))

    def close(self):
        pass


def _run(env, n_steps):
    """Reset, then take n_steps steps; returns the last observation."""
    obs, _ = env.reset(seed=0)
    for _ in range(n_steps):
        obs = env.step({a: 0 for a in AGENTS})[0]
    return obs


def _raises(env, n_steps, agent, key, step):
    with pytest.raises(EnvOutputError) as info:
        _run(env, n_steps)
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.agent, err.key, err.step) == (agent, key, step)
    msg = str(err)
    if agent is not None:
        assert f"agent {agent!r}" in msg, msg
    assert f"('{key}'" in msg, msg
    assert f"episode step {step} " in msg, msg
    return msg


@pytest.mark.parametrize("pad", [False, True], ids=["as_is", "padded"])
def test_nan_observation_names_agent_key_and_step(pad):
    bad_obs = np.array([0.0, np.nan, 1.0], np.float32)
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(3, "a1", "obs"): bad_obs}),
                                   agent_id_in_obs=pad)
    msg = _raises(env, 5, "a1", "obs", 3)
    assert "[1]=nan" in msg and "finite" in msg
    # The rejected episode is over: no silent continuation from bad data.
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: 0 for a in AGENTS})


def test_nan_observation_at_reset_is_step_0():
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(0, "a0", "obs"): np.full(3, np.inf, np.float32)}))
    msg = _raises(env, 0, "a0", "obs", 0)
    assert "(3 of 3 entries)" in msg


def test_inf_global_state_names_key_and_step():
    state = np.array([0.0, 0.0, -np.inf, 0.0], np.float32)
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(2, None, "state"): state}))
    msg = _raises(env, 4, None, "state", 2)
    assert "[2]=-inf" in msg and "shared by all agents" in msg


@pytest.mark.parametrize("value", [np.inf, np.nan, None], ids=["inf", "nan", "none"])
def test_bad_reward_names_agent_key_and_step(value):
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(4, "a0", "reward"): value}))
    msg = _raises(env, 6, "a0", "reward", 4)
    assert ("not a number" in msg) if value is None else ("finite" in msg)


def test_team_reward_overflow_without_a_bad_agent_reward_is_reported():
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(1, a, "reward"): 1e308 for a in AGENTS}))
    msg = _raises(env, 1, None, "reward", 1)
    assert "_team_reward" in msg


@pytest.mark.parametrize("pad", [False, True], ids=["as_is", "padded"])
def test_wrong_observation_shape_names_agent_and_declared_shape(pad):
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(2, "a1", "obs"): np.zeros(4, np.float32)}),
                                   agent_id_in_obs=pad)
    msg = _raises(env, 3, "a1", "obs", 2)
    assert "shape (4,)" in msg and "declares (3,)" in msg


@pytest.mark.parametrize(
    "bad,expected",
    [
        (np.array(["x", "y", "z"]), "dtype <U1"),
        (np.zeros(3, np.complex64), "dtype complex64"),
        ([0.0, 1.0, 2.0], "is a list, not a numpy array"),
    ],
    ids=["str", "complex", "list"],
)
def test_observation_that_is_no_real_array_is_reported(bad, expected):
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(1, "a0", "obs"): bad}))
    msg = _raises(env, 2, "a0", "obs", 1)
    assert expected in msg


def test_observation_for_an_unknown_agent_is_reported():
    class Extra(FakeParallel):
        def _obs(self):
            return {**super()._obs(), "ghost": np.zeros(3, np.float32)}

    env = GlobalStateMultiAgentEnv(Extra())
    msg = _raises(env, 0, "ghost", "obs", 0)
    assert "possible_agents" in msg


def test_wrong_state_size_is_reported():
    env = GlobalStateMultiAgentEnv(FakeParallel(bad={(2, None, "state"): np.zeros(5, np.float32)}))
    msg = _raises(env, 2, None, "state", 2)
    assert "state_dim is 4" in msg


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_float32_overflow_is_reported_but_huge_finite_values_pass():
    big = np.finfo(np.float32).max
    # Finite float32 values whose sum overflows: the fast check's false alarm must clear.
    huge = {(1, a, "obs"): np.full(3, big, np.float32) for a in AGENTS}
    obs = _run(GlobalStateMultiAgentEnv(FakeParallel(bad=huge)), 1)
    assert obs["a0"]["obs"][0] == big
    # Finite in the env's float64, inf after the cast the adapter does.
    env = GlobalStateMultiAgentEnv(
        FakeParallel(obs_dtype=np.float64, bad={(1, "a1", "obs"): np.array([0.0, 1e39, 0.0])}))
    msg = _raises(env, 1, "a1", "obs", 1)
    assert "float32's range" in msg


def test_multi_dimensional_observations_and_state_are_flattened():
    env = GlobalStateMultiAgentEnv(FakeParallel(obs_shape=(2, 3), state_shape=(2, 2)))
    obs = _run(env, 1)
    for a in AGENTS:
        assert obs[a]["obs"].shape == (6,) and obs[a]["state"].shape == (4,)
        assert env.observation_spaces[a].contains(obs[a])


def test_error_survives_pickling_with_its_attributes():
    err = EnvOutputError("msg", "a1", "obs", 3)
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.agent, back.key, back.step) == ("msg", "a1", "obs", 3)


@pytest.mark.parametrize(
    "space,expected",
    [
        (gym.spaces.MultiBinary(3), "MultiBinary(3)"),
        (gym.spaces.MultiDiscrete([[2, 3], [2, 3]]), "Flatten it to MultiDiscrete([2, 3, 2, 3])"),
        (gym.spaces.MultiDiscrete([2, 3], start=[1, 0]), "one dimension starting at 0"),
        (gym.spaces.Discrete(3, start=1), "must start at 0"),
    ],
    ids=["multibinary", "multidiscrete_2d", "multidiscrete_start_1", "discrete_start_1"],
)
def test_unsupported_action_space_fails_at_construction(space, expected):
    with pytest.raises(ValueError, match="Discrete") as info:
        GlobalStateMultiAgentEnv(FakeParallel(action_space=space))
    msg = str(info.value)
    assert "'a0'" in msg and expected in msg, msg


def test_one_dimensional_multidiscrete_from_0_is_served():
    env = GlobalStateMultiAgentEnv(FakeParallel(action_space=gym.spaces.MultiDiscrete([5, 10])))
    assert env.action_spaces["a0"] == gym.spaces.MultiDiscrete([5, 10])


def test_observation_space_without_a_shape_fails_at_construction():
    class DictObs(FakeParallel):
        def observation_space(self, agent):
            return gym.spaces.Dict({"x": gym.spaces.Box(0, 1, (2,))})

    with pytest.raises(ValueError, match=r"'a0' .* no fixed shape.*flatten"):
        GlobalStateMultiAgentEnv(DictObs())


def _multibinary_env(env_config):
    return GlobalStateMultiAgentEnv(FakeParallel(action_space=gym.spaces.MultiBinary(3)))


register_env("test_base_multibinary", _multibinary_env)


def test_unsupported_action_space_fails_at_validate():
    # Before this check, validate passed and build_algo failed inside the actor's
    # setup, or (remote env runners) with an unrelated IndexError in RLlib.
    config = MAPPGConfig().environment("test_base_multibinary")
    with pytest.raises(ValueError, match=r"'a0' .* MultiBinary\(3\), which MAPPG's actor cannot serve"):
        config.validate()


def test_unsupported_action_space_fails_at_validate_with_explicit_multi_agent():
    # With multi_agent(...) set by the user, validate() used not to build the env, and
    # remote env runners then failed with RLlib's IndexError in get_spaces.
    config = (
        MAPPGConfig()
        .environment("test_base_multibinary")
        .env_runners(num_env_runners=1)
        .multi_agent(policies={"p"}, policy_mapping_fn=lambda aid, *args, **kwargs: "p")
    )
    with pytest.raises(ValueError, match=r"'a0' .* MultiBinary\(3\), which MAPPG's actor cannot serve"):
        config.validate()


def _nan_obs_at_step_3_env(env_config):
    bad = {(3, "a1", "obs"): np.array([0.0, np.nan, 0.0], np.float32)}
    return GlobalStateMultiAgentEnv(FakeParallel(bad=bad))


register_env("test_base_nan_obs", _nan_obs_at_step_3_env)


@pytest.mark.parametrize("num_env_runners,lean", [(0, True), (1, True), (1, False)],
                         ids=["local_runner", "remote_runner", "remote_stock_runner"])
def test_bad_env_output_stops_training_with_its_message(num_env_runners, lean):
    # Remote: RLlib's actor manager kills a runner on any error, so the driver saw only
    # "The actor died unexpectedly" and, with restart_failed_env_runners (RLlib's
    # default, kept here), trained on. The run must stop with the adapter's message.
    config = (
        MAPPGConfig()
        .environment("test_base_nan_obs")
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=1)
        .training(train_batch_size_per_learner=20, num_epochs=1, use_lean_env_runner=lean)
        .rl_module(model_config={"gru_hidden": 8, "hidden": [8], "input_size": 8})
    )
    algo = config.build_algo()
    try:
        with pytest.raises(Exception, match=r"\('obs'\) of agent 'a1' at episode step 3 "):
            algo.train()
        if num_env_runners:
            # Stopped at the runner's first reply: no runner died and was restarted
            # on the way (that path waited for sample_timeout_s before the message).
            group = algo.env_runner_group
            assert group.num_remote_worker_restarts() == 0
            assert group.foreach_env_runner(lambda r: r.env_output_errors_returned,
                                            local_env_runner=False) == [1]
    finally:
        algo.stop()
