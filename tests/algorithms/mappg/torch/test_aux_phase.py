"""The actor's aux-phase loss (V_aux regression and both KL directions) against
values computed by hand."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing

from rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module import ValueNorm
from rllib_mappg.algorithms.mappg.torch.aux_phase import aux_policy_loss
from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule

OBS_DIM, STATE_DIM = 3, 4
MASK = torch.tensor([[True, True, False], [True, False, False]])
TARGETS = torch.tensor([[3.0, 5.0, 100.0], [-1.0, 100.0, 100.0]])  # masked ones are junk
V_AUX = 0.5
# ValueNorm with mean 1 and std 2, so the normalised targets are (R - 1) / 2.
NORM_TARGETS = [(3.0 - 1) / 2, (5.0 - 1) / 2, (-1.0 - 1) / 2]


def value_norm():
    norm = ValueNorm()
    norm.running_mean.fill_(1.0)
    norm.running_mean_sq.fill_(1.0 + 4.0)
    norm.debiasing_term.fill_(1.0)
    return norm


def actor_with_fixed_outputs(action_space, pi_bias, log_std=None):
    """An actor whose policy and aux value heads ignore their inputs."""
    obs_space = gym.spaces.Dict({
        "obs": gym.spaces.Box(-1, 1, (OBS_DIM,), np.float32),
        "state": gym.spaces.Box(-1, 1, (STATE_DIM,), np.float32),
    })
    actor = MAPPGActorTorchRLModule(observation_space=obs_space, action_space=action_space,
                                    model_config={"max_seq_len": 3})
    with torch.no_grad():
        actor._pi_head.weight.zero_()
        actor._pi_head.bias.copy_(torch.tensor(pi_bias))
        actor._aux_value_head.weight.zero_()
        actor._aux_value_head.bias.fill_(V_AUX)
        if log_std is not None:
            actor._log_std.copy_(torch.tensor(log_std))
    return actor


def tiny_batch():
    torch.manual_seed(1)
    return {
        Columns.OBS: {"obs": torch.randn(2, 3, OBS_DIM), "state": torch.randn(2, 3, STATE_DIM)},
        Columns.STATE_IN: {"h": torch.zeros(2, 64)},
        Columns.LOSS_MASK: MASK,
        Postprocessing.VALUE_TARGETS: TARGETS,
    }


def value_term():
    return sum((V_AUX - t) ** 2 for t in NORM_TARGETS) / 3


def categorical_kl(p_logits, q_logits):
    p = np.exp(p_logits) / np.exp(p_logits).sum()
    q = np.exp(q_logits) / np.exp(q_logits).sum()
    return float((p * np.log(p / q)).sum())


NEW_LOGITS = [0.0, 1.0, 2.0]
# pi_theta_k differs per timestep; masked steps carry a huge KL that must not count.
OLD_LOGITS = torch.tensor([
    [[2.0, 0.0, 0.0], [0.0, 0.0, 3.0], [9.0, -9.0, 0.0]],
    [[1.0, 1.0, 0.0], [9.0, -9.0, 0.0], [9.0, -9.0, 0.0]],
])
VALID = [(0, 0), (0, 1), (1, 0)]


@pytest.mark.parametrize("aux_kl", ["mirror_descent", "ppg"])
def test_aux_loss_categorical_by_hand(aux_kl):
    actor = actor_with_fixed_outputs(gym.spaces.Discrete(3), NEW_LOGITS)
    coeff = 2.5
    loss, v_loss, kl = aux_policy_loss(actor, tiny_batch(), OLD_LOGITS, value_norm(),
                                       kl_coeff=coeff, aux_kl=aux_kl)
    new = np.array(NEW_LOGITS)
    if aux_kl == "mirror_descent":  # KL(pi_theta || pi_theta_k)
        kls = [categorical_kl(new, OLD_LOGITS[i, t].numpy()) for i, t in VALID]
    else:  # PPG: KL(pi_old || pi_theta)
        kls = [categorical_kl(OLD_LOGITS[i, t].numpy(), new) for i, t in VALID]
    expected_kl = sum(kls) / 3
    assert v_loss.item() == pytest.approx(value_term(), rel=1e-5)
    assert kl.item() == pytest.approx(expected_kl, rel=1e-4)
    assert loss.item() == pytest.approx(value_term() + coeff * expected_kl, rel=1e-5)


def test_kl_directions_differ_on_this_batch():
    actor = actor_with_fixed_outputs(gym.spaces.Discrete(3), NEW_LOGITS)
    _, _, kl_md = aux_policy_loss(actor, tiny_batch(), OLD_LOGITS, value_norm(),
                                  kl_coeff=1.0, aux_kl="mirror_descent")
    _, _, kl_ppg = aux_policy_loss(actor, tiny_batch(), OLD_LOGITS, value_norm(),
                                   kl_coeff=1.0, aux_kl="ppg")
    assert abs(kl_md.item() - kl_ppg.item()) > 1e-2


def gaussian_kl(m1, s1, m2, s2):
    """KL(N(m1, s1^2) || N(m2, s2^2)), summed over independent dims."""
    return float(sum(math.log(b / a) + (a * a + (x - y) ** 2) / (2 * b * b) - 0.5
                     for x, a, y, b in zip(m1, s1, m2, s2)))


@pytest.mark.parametrize("aux_kl", ["mirror_descent", "ppg"])
def test_aux_loss_gaussian_by_hand(aux_kl):
    mean, log_std = [0.2, -0.4], [-0.5, 0.1]
    actor = actor_with_fixed_outputs(gym.spaces.Box(-1, 1, (2,), np.float32), mean, log_std)
    old_mean, old_log_std = [0.0, 0.3], [0.0, -0.2]
    old = torch.tensor(old_mean + old_log_std).expand(2, 3, 4).clone()
    loss, v_loss, kl = aux_policy_loss(actor, tiny_batch(), old, value_norm(),
                                       kl_coeff=0.5, aux_kl=aux_kl)
    s_new = [math.exp(x) for x in log_std]
    s_old = [math.exp(x) for x in old_log_std]
    if aux_kl == "mirror_descent":
        expected = gaussian_kl(mean, s_new, old_mean, s_old)
    else:
        expected = gaussian_kl(old_mean, s_old, mean, s_new)
    assert kl.item() == pytest.approx(expected, rel=1e-4)
    assert loss.item() == pytest.approx(value_term() + 0.5 * expected, rel=1e-5)


def test_aux_kl_is_zero_at_the_phase_start():
    """theta == theta_k at the first aux step: only the value term is left (eq. 7)."""
    actor = actor_with_fixed_outputs(gym.spaces.Discrete(3), NEW_LOGITS)
    old = torch.tensor(NEW_LOGITS).expand(2, 3, 3).clone()
    loss, v_loss, kl = aux_policy_loss(actor, tiny_batch(), old, value_norm(),
                                       kl_coeff=10.0, aux_kl="mirror_descent")
    assert kl.item() == pytest.approx(0.0, abs=1e-6)
    assert loss.item() == pytest.approx(v_loss.item())
