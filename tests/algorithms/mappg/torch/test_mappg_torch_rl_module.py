"""The actor reads only local observations when acting; shapes of every output."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns

from rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module import (
    CentralisedCriticTorchRLModule,
    ValueNorm,
)
from rllib_mappg.names import AUX_VALUES
from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule

OBS_DIM, STATE_DIM, B, T = 5, 9, 4, 3


def obs_space():
    return gym.spaces.Dict({
        "obs": gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        "state": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
    })


def make_actor(action_space, **model_config):
    torch.manual_seed(0)
    return MAPPGActorTorchRLModule(
        observation_space=obs_space(), action_space=action_space,
        model_config={"max_seq_len": T, **model_config},
    )


def batch(state_scale=1.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        Columns.OBS: {
            "obs": torch.randn(B, T, OBS_DIM, generator=g),
            "state": state_scale * torch.randn(B, T, STATE_DIM, generator=g),
        },
        Columns.STATE_IN: {"h": torch.randn(B, 64, generator=g)},
    }


ACTION_SPACES = [gym.spaces.Discrete(5), gym.spaces.Box(-1.0, 1.0, (3,), np.float32)]


@pytest.mark.parametrize("action_space", ACTION_SPACES, ids=["discrete", "box"])
@pytest.mark.parametrize("method", ["forward_inference", "forward_exploration", "forward_train"])
def test_action_distribution_ignores_global_state(action_space, method):
    actor = make_actor(action_space)
    b1 = batch()
    b2 = {Columns.OBS: {"obs": b1[Columns.OBS]["obs"].clone(),
                        "state": torch.randn(B, T, STATE_DIM) * 100.0},
          Columns.STATE_IN: {"h": b1[Columns.STATE_IN]["h"].clone()}}
    with torch.no_grad():
        out1 = getattr(actor, method)(b1)
        out2 = getattr(actor, method)(b2)
    torch.testing.assert_close(out1[Columns.ACTION_DIST_INPUTS], out2[Columns.ACTION_DIST_INPUTS])
    torch.testing.assert_close(out1[Columns.STATE_OUT]["h"], out2[Columns.STATE_OUT]["h"])


@pytest.mark.parametrize("method", ["forward_inference", "forward_exploration"])
def test_acting_runs_in_eval_mode_and_keeps_the_modules_mode(method):
    # RLlib's contract for acting: eval mode during the pass, the caller's mode after.
    # The package skips RLlib's per-call eval() walk where the module is in eval mode
    # already; both paths give the same outputs.
    actor = make_actor(ACTION_SPACES[0], layer_norm=True)
    seen = []
    actor._trunk.register_forward_hook(lambda mod, i, o: seen.append(mod.training))
    with torch.no_grad():
        actor.train()
        from_train = getattr(actor, method)(batch())
        assert actor.training and all(m.training for m in actor.modules())
        actor.eval()
        from_eval = getattr(actor, method)(batch())
        assert not any(m.training for m in actor.modules())
    assert seen == [False, False]
    torch.testing.assert_close(from_train[Columns.ACTION_DIST_INPUTS],
                               from_eval[Columns.ACTION_DIST_INPUTS])


def test_action_distribution_follows_local_observation():
    actor = make_actor(ACTION_SPACES[0])
    b1, b2 = batch(seed=0), batch(seed=0)
    # Not a constant shift: the input LayerNorm removes those.
    b2[Columns.OBS]["obs"] = b2[Columns.OBS]["obs"] + torch.randn(B, T, OBS_DIM)
    with torch.no_grad():
        a = actor.forward_inference(b1)[Columns.ACTION_DIST_INPUTS]
        b = actor.forward_inference(b2)[Columns.ACTION_DIST_INPUTS]
    assert not torch.allclose(a, b)


@pytest.mark.parametrize("action_space,dist_dim", [(ACTION_SPACES[0], 5), (ACTION_SPACES[1], 6)],
                         ids=["discrete", "box"])
def test_output_shapes(action_space, dist_dim):
    actor = make_actor(action_space)
    out = actor.forward_train(batch())
    assert out[Columns.ACTION_DIST_INPUTS].shape == (B, T, dist_dim)
    assert out[Columns.STATE_OUT]["h"].shape == (B, 64)
    aux = actor.compute_aux_outputs(batch())
    assert aux[AUX_VALUES].shape == (B, T)
    assert aux[Columns.ACTION_DIST_INPUTS].shape == (B, T, dist_dim)
    assert actor.get_initial_state()["h"].shape == (64,)


def test_aux_value_depends_on_state_and_own_hidden_state():
    actor = make_actor(ACTION_SPACES[0])
    base = batch()
    with torch.no_grad():
        v = actor.compute_aux_outputs(base)[AUX_VALUES]
        other_state = batch()
        other_state[Columns.OBS]["state"] = torch.randn(B, T, STATE_DIM)
        v_state = actor.compute_aux_outputs(other_state)[AUX_VALUES]
        other_h = batch()
        other_h[Columns.STATE_IN]["h"] = other_h[Columns.STATE_IN]["h"] + 1.0
        v_h = actor.compute_aux_outputs(other_h)[AUX_VALUES]
    assert not torch.allclose(v, v_state)
    # Only the first step of each chunk starts from STATE_IN; the later ones start
    # from the observation branch's hidden states, which also depend on STATE_IN.
    assert not torch.allclose(v[:, 0], v_h[:, 0])


def test_aux_gru_step_uses_previous_observation_hidden_state():
    """V_aux at step t == head(GRU(f(s_t), h_{t-1}^obs)), computed step by step."""
    actor = make_actor(ACTION_SPACES[0])
    b = batch()
    with torch.no_grad():
        v = actor.compute_aux_outputs(b)[AUX_VALUES]
        h = b[Columns.STATE_IN]["h"]
        for t in range(T):
            x_s = actor._trunk(actor._state_in(b[Columns.OBS]["state"][:, t]))
            h_aux, _ = actor._gru(x_s.unsqueeze(1), h.unsqueeze(0))
            torch.testing.assert_close(v[:, t], actor._aux_value_head(h_aux[:, 0]).squeeze(-1))
            x_o = actor._trunk(actor._obs_in(b[Columns.OBS]["obs"][:, t]))
            _, h = actor._gru(x_o.unsqueeze(1), h.unsqueeze(0))
            h = h.squeeze(0)


def test_compute_actions_greedy_follows_the_sequence_forward_pass_step_by_step():
    actor = make_actor(gym.spaces.Discrete(5))
    seq = batch()
    with torch.no_grad():
        logits = actor.forward_inference(seq)[Columns.ACTION_DIST_INPUTS]
    h = seq[Columns.STATE_IN]["h"].numpy()
    state = {"h": h}
    for t in range(T):
        actions, state = actor.compute_actions(seq[Columns.OBS]["obs"][:, t].numpy(), state)
        assert actions.shape == (B,)
        np.testing.assert_array_equal(actions, logits[:, t].argmax(-1).numpy())
    # After T single steps the GRU state is the sequence pass's final state.
    with torch.no_grad():
        final = actor.forward_inference(seq)[Columns.STATE_OUT]["h"].numpy()
    np.testing.assert_allclose(state["h"], final, atol=1e-5)


def test_compute_actions_scales_box_actions_and_samples_when_exploring():
    space = gym.spaces.Box(np.array([0.0, -2.0, 10.0], np.float32),
                           np.array([1.0, 2.0, 20.0], np.float32))
    actor = make_actor(space)
    obs = np.random.default_rng(0).normal(size=(B, OBS_DIM)).astype(np.float32)
    h0 = np.zeros((B, 64), np.float32)
    with torch.no_grad():
        mean = actor.forward_inference(
            {Columns.OBS: {"obs": torch.from_numpy(obs)[:, None]},
             Columns.STATE_IN: {"h": torch.from_numpy(h0)}})[Columns.ACTION_DIST_INPUTS][:, 0, :3]
    greedy, _ = actor.compute_actions(obs, {"h": h0})
    expected = np.clip(space.low + (mean.numpy() + 1.0) * (space.high - space.low) / 2.0,
                       space.low, space.high)
    np.testing.assert_allclose(greedy, expected, rtol=1e-6)
    raw, _ = actor.compute_actions(obs, {"h": h0}, normalize_actions=False)
    np.testing.assert_allclose(raw, mean.numpy(), rtol=1e-6)
    torch.manual_seed(1)
    sampled, _ = actor.compute_actions(obs, {"h": h0}, explore=True)
    assert np.all(sampled >= space.low) and np.all(sampled <= space.high)
    assert not np.allclose(sampled, greedy)


def test_compute_actions_names_the_shapes_it_needs():
    actor = make_actor(gym.spaces.Discrete(5))
    with pytest.raises(ValueError, match=r"local_obs \[B, obs_dim\]"):
        actor.compute_actions(np.zeros(OBS_DIM), {"h": np.zeros((1, 64))})


def test_actor_rejects_observations_without_state():
    with pytest.raises(ValueError, match="Dict"):
        MAPPGActorTorchRLModule(
            observation_space=gym.spaces.Box(-1, 1, (3,), np.float32),
            action_space=gym.spaces.Discrete(2), model_config={"max_seq_len": 10},
        )


def test_critic_reads_global_state_only():
    critic = CentralisedCriticTorchRLModule(
        observation_space=obs_space()["state"], action_space=gym.spaces.Discrete(5),
        model_config={}, learner_only=True,
    )
    b = batch()
    v = critic.compute_values(b)
    assert v.shape == (B, T)
    b[Columns.OBS]["obs"] = b[Columns.OBS]["obs"] * 0
    torch.testing.assert_close(critic.compute_values(b), v)


def test_recurrent_critic_values_depend_on_state_history():
    critic = CentralisedCriticTorchRLModule(
        observation_space=obs_space()["state"], action_space=gym.spaces.Discrete(5),
        model_config={"critic_gru_hidden": 6}, learner_only=True,
    )
    b = batch()
    b["critic_state_in"] = torch.zeros(B, 6)
    v = critic.compute_values(b)
    assert v.shape == (B, T)
    # Changing the first state changes later values (memory); the last state's
    # change leaves earlier values alone (causal).
    original = b[Columns.OBS]["state"].clone()
    # (Not a constant shift: the input LayerNorm removes those.)
    b[Columns.OBS]["state"][:, 0] += torch.linspace(-1.0, 1.0, STATE_DIM)
    v_first = critic.compute_values(b)
    assert not torch.allclose(v_first[:, 1:], v[:, 1:])
    b[Columns.OBS]["state"] = original.clone()
    b[Columns.OBS]["state"][:, -1] += torch.linspace(-1.0, 1.0, STATE_DIM)
    torch.testing.assert_close(critic.compute_values(b)[:, :-1], v[:, :-1])
    # A sequence run in two halves from the carried state gives the same values.
    state = original
    v1, out1 = critic.sequence_values(state[:, :2], torch.zeros(B, 6))
    v2, _ = critic.sequence_values(state[:, 2:], out1[:, -1])
    torch.testing.assert_close(torch.cat([v1, v2], dim=1), v)
    with pytest.raises(ValueError, match="sequence_values"):
        critic.values_from_state(state)


@pytest.mark.parametrize("key", ["gru_hidden", "critic_gru_hidden"])
@pytest.mark.parametrize("bad", [-1, 2.5, True, "64"])
def test_gru_widths_are_validated(key, bad):
    from rllib_mappg.algorithms.mappg.torch.model_config import check_model_config

    with pytest.raises(ValueError, match=rf"model_config\['{key}'\] must be an int >= 0"):
        check_model_config({key: bad})


def mlp_batch(seed=0):
    b = batch(seed=seed)
    b[Columns.STATE_IN] = {"h": torch.zeros(B, 1)}
    return b


@pytest.mark.parametrize("action_space,dist_dim", [(ACTION_SPACES[0], 5), (ACTION_SPACES[1], 6)],
                         ids=["discrete", "box"])
def test_mlp_actor_is_each_row_through_the_trunk_with_a_placeholder_state(action_space, dist_dim):
    # gru_hidden 0: no recurrence, so every row's output is the trunk's on that row
    # alone, whatever the rows before it; the 1-wide state passes through.
    actor = make_actor(action_space, gru_hidden=0, hidden=[32, 16], layer_norm=True)
    assert actor._gru is None and actor.get_initial_state()["h"].shape == (1,)
    b = mlp_batch()
    with torch.no_grad():
        out = actor.forward_train(b)
        aux = actor.compute_aux_outputs(b)
        feats = actor._trunk(actor._obs_in(b[Columns.OBS]["obs"][:, -1]))
        state_feats = actor._trunk(actor._state_in(b[Columns.OBS]["state"][:, 1]))
    assert out[Columns.ACTION_DIST_INPUTS].shape == (B, T, dist_dim)
    n_head = actor._pi_head.out_features
    torch.testing.assert_close(out[Columns.ACTION_DIST_INPUTS][:, -1, :n_head], actor._pi_head(feats))
    torch.testing.assert_close(out[Columns.STATE_OUT]["h"], b[Columns.STATE_IN]["h"])
    torch.testing.assert_close(aux[AUX_VALUES][:, 1], actor._aux_value_head(state_feats).squeeze(-1))
    torch.testing.assert_close(aux[Columns.ACTION_DIST_INPUTS], out[Columns.ACTION_DIST_INPUTS])


def test_mlp_actor_ignores_global_state_when_acting():
    actor = make_actor(ACTION_SPACES[1], gru_hidden=0)
    b1, b2 = mlp_batch(), mlp_batch()
    b2[Columns.OBS]["state"] = torch.randn(B, T, STATE_DIM) * 100.0
    with torch.no_grad():
        torch.testing.assert_close(actor.forward_inference(b1)[Columns.ACTION_DIST_INPUTS],
                                   actor.forward_inference(b2)[Columns.ACTION_DIST_INPUTS])
        actions, state = actor.compute_actions(b1[Columns.OBS]["obs"][:, 0].numpy(),
                                               {"h": np.zeros((B, 1), np.float32)})
    assert actions.shape == (B, 3) and state["h"].shape == (B, 1)


def test_value_norm_matches_running_moments_and_round_trips():
    norm = ValueNorm(beta=0.9)
    x1, x2 = torch.tensor([1.0, 3.0]), torch.tensor([10.0, 14.0])
    norm.update(x1)
    norm.update(x2)
    # Debiased EMA of the batch means: (0.9*0.1*2 + 0.1*12) / (1 - 0.81).
    mean = (0.9 * 0.1 * 2.0 + 0.1 * 12.0) / (1 - 0.81)
    mean_sq = (0.9 * 0.1 * 5.0 + 0.1 * 148.0) / (1 - 0.81)
    m, var = norm.mean_var()
    assert m.item() == pytest.approx(mean, rel=1e-5)
    assert var.item() == pytest.approx(mean_sq - mean**2, rel=1e-4)
    y = torch.tensor([0.5, 7.0, -2.0])
    torch.testing.assert_close(norm.denormalize(norm.normalize(y)), y)
    assert "value_norm.running_mean" in CentralisedCriticTorchRLModule(
        observation_space=obs_space()["state"], action_space=gym.spaces.Discrete(2),
        model_config={}, learner_only=True).state_dict()


def test_sigmoid_std_starts_at_log_std_init_and_stays_below_its_bound():
    # HARL's DiagGaussian: std = 0.5 * sigmoid(x), here started at exp(-1.0) as the exp form.
    actor = make_actor(ACTION_SPACES[1], std_sigmoid_max=0.5, log_std_init=-1.0)
    with torch.no_grad():
        log_std = actor.forward_inference(batch())[Columns.ACTION_DIST_INPUTS][..., 3:]
        torch.testing.assert_close(log_std, torch.full_like(log_std, -1.0))
        actor._log_std.fill_(2.0)
        log_std = actor.forward_inference(batch())[Columns.ACTION_DIST_INPUTS][..., 3:]
    want = float(np.log(0.5 / (1.0 + np.exp(-2.0))))
    torch.testing.assert_close(log_std, torch.full_like(log_std, want))
    with torch.no_grad():
        actor._log_std.fill_(50.0)
        log_std = actor.forward_inference(batch())[Columns.ACTION_DIST_INPUTS][..., 3:]
    assert torch.all(log_std <= float(np.log(0.5)))


@pytest.mark.parametrize("model_config,match", [
    ({"std_sigmoid_max": 0.0}, "std_sigmoid_max'\\] must be None"),
    ({"std_sigmoid_max": "0.5"}, "std_sigmoid_max'\\] must be None"),
    ({"std_sigmoid_max": 0.3, "log_std_init": -1.0}, "initial std of 0.368, not below std_sigmoid_max"),
])
def test_std_sigmoid_max_is_validated(model_config, match):
    from rllib_mappg.algorithms.mappg.torch.model_config import check_model_config

    with pytest.raises(ValueError, match=match):
        check_model_config(model_config)
