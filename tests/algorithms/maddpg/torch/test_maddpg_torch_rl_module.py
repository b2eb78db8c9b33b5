"""MADDPG's actor: decentralised (ignores the global state), greedy/explore, Box scaling."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns

from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import MADDPGActorTorchRLModule

OBS, STATE = 4, 7


def actor(space, inference_only=False):
    torch.manual_seed(0)
    obs_space = gym.spaces.Dict({"obs": gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32),
                                 "state": gym.spaces.Box(-np.inf, np.inf, (STATE,), np.float32)})
    return MADDPGActorTorchRLModule(observation_space=obs_space, action_space=space,
                                    inference_only=inference_only,
                                    model_config={"actor_hidden": [8, 8]})


SPACES = [gym.spaces.Discrete(5), gym.spaces.Box(-2.0, 2.0, (3,), np.float32)]


@pytest.mark.parametrize("space", SPACES, ids=["discrete", "box"])
@pytest.mark.parametrize("method", ["forward_inference", "forward_exploration"])
def test_actions_ignore_the_global_state(space, method):
    m = actor(space)
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(6, OBS, generator=g)
    outs = [getattr(m, method)({Columns.OBS: {"obs": obs, "state": scale * torch.randn(6, STATE, generator=g)}})
            [Columns.ACTION_DIST_INPUTS] for scale in (0.0, 100.0)]
    torch.testing.assert_close(outs[0], outs[1])


def test_greedy_discrete_is_the_argmax_and_box_is_the_scaled_tanh_mean():
    d = actor(SPACES[0])
    obs = np.random.default_rng(0).normal(size=(6, OBS)).astype(np.float32)
    acts, state = d.compute_actions(obs)
    assert state == {}
    np.testing.assert_array_equal(acts, d.raw_outputs(torch.from_numpy(obs)).argmax(-1).numpy())
    b = actor(SPACES[1])
    acts, _ = b.compute_actions(obs)
    mean = torch.tanh(b.raw_outputs(torch.from_numpy(obs))).detach().numpy()
    np.testing.assert_allclose(acts, 2.0 * mean, rtol=1e-5, atol=1e-6)  # [-1, 1] -> [-2, 2]
    b.noise_log_std.fill_(np.log(0.5))
    torch.manual_seed(0)
    noisy, _ = b.compute_actions(obs, explore=True)
    assert not np.allclose(noisy, acts) and np.all(np.abs(noisy) <= 2.0)


def test_inference_only_copy_has_no_target_network_and_takes_the_learner_weights():
    learner_side = actor(SPACES[1])
    runner_side = actor(SPACES[1], inference_only=True)
    assert not hasattr(runner_side, "_target_pi")
    state = learner_side.get_state(inference_only=True)
    assert not any("_target_pi" in k for k in state) and "noise_log_std" in state
    runner_side.set_state(state)
    obs = torch.randn(3, OBS)
    torch.testing.assert_close(runner_side.raw_outputs(obs), learner_side.raw_outputs(obs))
