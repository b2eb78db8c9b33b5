"""CentralisedCriticGAE: advantages and targets of real sampled episodes, by hand.

GAE is recomputed here with a plain loop per episode from the critic's values,
then standardised over the real steps only (not the bootstrap row RLlib appends
to each episode, nor zero padding), and compared with what the learner's
connector pipeline puts into the train batch.
"""

import numpy as np
import pytest
import torch

from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing

from rllib_mappg.connectors.agent_order import ordered_single_agent_episodes
from rllib_mappg.names import CRITIC_MODULE_ID, CRITIC_ROWS
from tests.algorithms.mappg.test_mappg import tiny

GAMMA, LAMBDA = 0.9, 0.8


def hand_gae(rewards, values, bootstrap, gamma=GAMMA, lam=LAMBDA):
    """values has one more entry than rewards: V(s_T); bootstrap=False zeroes it."""
    v_next = list(values[1:])
    if not bootstrap:
        v_next[-1] = 0.0
    adv, running = [], 0.0
    for t in reversed(range(len(rewards))):
        delta = rewards[t] + gamma * v_next[t] - values[t]
        running = delta + gamma * lam * running
        adv.append(running)
    adv = np.array(adv[::-1])
    return adv, adv + np.array(values[:-1])


def learner_batch(learner, episodes):
    """The shared actor's train batch from the learner's own connector pipeline, and its
    loss mask (the real steps)."""
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=episodes, shared_data={},
        metrics=learner.metrics)
    module_batch = batch["shared_policy"]
    return module_batch, module_batch[Columns.LOSS_MASK].numpy().astype(bool)


def run_pipeline(bootstrap_time_limit, time_in_state):
    env_config = {"scenario": "simple_spread_v3", "N": 3, "time_in_state": time_in_state}
    # 2 envs x 40 steps: one finished (truncated at 25) and one unfinished chunk each.
    algo = tiny(config_cls=__import__("rllib_mappg").MAPPOConfig, env_config=env_config,
                gamma=GAMMA, lambda_=LAMBDA, train_batch_size_per_learner=80,
                bootstrap_time_limit=bootstrap_time_limit).build_algo()
    try:
        # A few updates so the critic's values and ValueNorm are not trivial.
        for _ in range(2):
            algo.train()
        learner = algo.learner_group._learner
        episodes = algo.env_runner.sample(num_timesteps=80, explore=True)
        critic = learner.module[CRITIC_MODULE_ID].unwrapped()
        expected_adv, expected_targets, env_truncated = [], [], []
        for sa in ordered_single_agent_episodes(episodes):
            states = np.asarray(sa.get_observations(slice(0, len(sa) + 1))["state"])
            with torch.no_grad():
                values = critic.denormalized_values(torch.as_tensor(states)).numpy()
            finished = sa.is_truncated and len(sa) + sa.t_started == 25
            bootstrap = bootstrap_time_limit or not finished
            adv, targets = hand_gae(sa.get_rewards(), values.tolist(), bootstrap)
            expected_adv.append(adv)
            expected_targets.append(targets)
            env_truncated.append(finished)
        module_batch, mask = learner_batch(learner, episodes)
        got_adv = module_batch[Postprocessing.ADVANTAGES].numpy()[mask]
        got_targets = module_batch[Postprocessing.VALUE_TARGETS].numpy()[mask]
    finally:
        algo.stop()
    return expected_adv, expected_targets, env_truncated, got_adv, got_targets, mask


@pytest.mark.parametrize("bootstrap_time_limit", [True, False])
def test_advantages_standardised_over_real_steps_and_time_limit_rule(bootstrap_time_limit):
    exp_adv, exp_targets, env_truncated, got_adv, got_targets, mask = run_pipeline(
        bootstrap_time_limit, time_in_state=not bootstrap_time_limit)
    # Both finished (time-limit) and unfinished episode chunks are in the batch.
    assert any(env_truncated) and not all(env_truncated)
    raw = np.concatenate(exp_adv)
    expected = (raw - raw.mean()) / max(1e-4, raw.std())
    assert got_adv.shape == expected.shape
    np.testing.assert_allclose(got_targets, np.concatenate(exp_targets), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(got_adv, expected, rtol=1e-4, atol=1e-4)
    # Padding and bootstrap rows exist, and the real steps have mean 0 / std 1.
    assert (~mask).sum() > 0
    assert abs(got_adv.mean()) < 1e-5 and abs(got_adv.std() - 1) < 1e-4


def test_time_in_state_appends_elapsed_fraction_of_the_limit():
    from rllib_mappg.envs.mpe import MPEEnv

    env = MPEEnv({"scenario": "simple_spread_v3", "N": 3, "time_in_state": True})
    plain = MPEEnv({"scenario": "simple_spread_v3", "N": 3})
    assert env.observation_spaces["agent_0"]["state"].shape == (plain.state_dim + 1,)
    obs, _ = env.reset(seed=3)
    obs_plain, _ = plain.reset(seed=3)
    np.testing.assert_array_equal(obs["agent_0"]["state"][:-1], obs_plain["agent_0"]["state"])
    assert obs["agent_0"]["state"][-1] == 0.0
    # The actors' local observation is unchanged.
    np.testing.assert_array_equal(obs["agent_1"]["obs"], obs_plain["agent_1"]["obs"])
    actions = {a: 0 for a in env.possible_agents}
    for t in range(1, 26):
        obs, _, _, trunc, _ = env.step(actions)
    assert obs["agent_0"]["state"][-1] == pytest.approx(1.0) and trunc["__all__"]
    with pytest.raises(ValueError, match="time_in_state"):
        MPEEnv({"scenario": "simple_spread_v3", "time_in_state": "yes"})


def test_bootstrap_time_limit_must_be_a_bool():
    with pytest.raises(ValueError, match="bootstrap_time_limit must be true or false"):
        tiny(bootstrap_time_limit="no").validate()


def _hand_recurrent_values(critic, states, h):
    """Normalised values of a recurrent critic stepped one state at a time from h."""
    values = []
    with torch.no_grad():
        for s in states:
            v, out = critic.sequence_values(torch.as_tensor(s)[None, None], h[None])
            values.append(float(v[0, 0]))
            h = out[0, 0]
    return np.array(values), h


def _shift_state(episodes, agent_id, by):
    # A different global state for one agent (as an env with agent-specific
    # states would give): a new array, the runner's are read-only. One feature
    # only: the critic's input LayerNorm would cancel a shift of all of them, and
    # then the values could not tell whose rows are whose.
    for e in episodes:
        sa = e.agent_episodes[agent_id]
        data = sa.observations.data
        state = np.array(data["state"], copy=True)
        state[..., 0] += by
        sa.observations.data = {**data, "state": state}


@pytest.mark.parametrize("agent_specific_state", [False, True])
def test_recurrent_critic_carries_its_state_through_episodes_and_chunks(agent_specific_state):
    # MAPPG with an aux phase every iteration: its critic epochs need the stored states.
    # With one agent's states shifted, its rows are its own: neither copied from
    # another agent's critic pass nor left out of the critic's training rows.
    algo = tiny(train_batch_size_per_learner=80, aux_interval=1).rl_module(
        model_config={"gru_hidden": 16, "hidden": [16], "input_size": 16,
                      "critic_gru_hidden": 8, "max_seq_len": 4}).build_algo()
    try:
        algo.train()
        learner = algo.learner_group._learner
        critic = learner.module[CRITIC_MODULE_ID].unwrapped()
        assert critic.is_recurrent
        h_end, continued = {}, 0
        # Two calls: 2 envs x 40 steps each, so episodes of 25 steps run on into the
        # second call's chunks, whose critic state comes from the first call.
        for call in range(2):
            episodes = algo.env_runner.sample(num_timesteps=80, explore=True,
                                              force_reset=call == 0)
            if agent_specific_state:
                _shift_state(episodes, "agent_1", 0.25)
            expected, agents = [], []
            # The batch's row order (agent_order), not RLlib's set order, which
            # follows PYTHONHASHSEED.
            for sa in ordered_single_agent_episodes(episodes):
                key = (sa.multi_agent_episode_id, sa.agent_id)
                h0 = torch.zeros(8) if sa.t_started == 0 else h_end[key]
                continued += sa.t_started > 0
                states = np.asarray(sa.get_observations(slice(0, len(sa) + 1))["state"])
                # The state after the last real step enters the next chunk.
                values, h_end[key] = _hand_recurrent_values(critic, states[:-1], h0)
                expected.append(values)
                agents += [sa.agent_id] * -(-len(sa) // 4)  # one per sequence
            module_batch, mask = learner_batch(learner, episodes)
            got = module_batch[Columns.VF_PREDS].numpy()[mask]
            np.testing.assert_allclose(got, np.concatenate(expected), rtol=1e-4, atol=1e-5)
            assert module_batch["critic_state_in"].shape == (mask.shape[0], 8)
            trained = np.asarray(agents)[module_batch[CRITIC_ROWS].numpy()]
            # One agent's copy of the shared states, plus the shifted agent's own.
            assert len(trained) * 3 == len(agents) * (2 if agent_specific_state else 1)
            assert len(set(trained)) == (2 if agent_specific_state else 1)
            if agent_specific_state:
                assert "agent_1" in trained
        assert continued > 0
        # The recurrent critic trains (with its stored states, also in the aux
        # phase's critic epochs) and stays finite.
        result = algo.train()
        assert result["mappg"]["aux_phase_ran"] == 1.0
        assert np.isfinite(result["learners"][CRITIC_MODULE_ID]["vf_loss"])
        assert np.isfinite(result["learners"][CRITIC_MODULE_ID]["aux_critic_loss"])
    finally:
        algo.stop()


def test_critic_trains_once_on_the_env_steps_that_a_shared_policy_repeats():
    # Spread-3 with one shared actor: every env step sits in the batch three times
    # (once per agent) with the same state and targets. The critic trains on one
    # copy: a third of the rows, the same loss as over all of them.
    algo = tiny(config_cls=__import__("rllib_mappg").MAPPOConfig).build_algo()
    try:
        algo.train()
        learner = algo.learner_group._learner
        episodes = algo.env_runner.sample(num_timesteps=100, explore=True)
        batch = learner._learner_connector(rl_module=learner.module, batch={}, episodes=episodes,
                                           shared_data={}, metrics=learner.metrics)
        rows = batch["shared_policy"][CRITIC_ROWS].numpy()
        assert rows.sum() * 3 == len(rows)
        fwd_out = {mid: learner.module[mid].unwrapped().forward_train(batch[mid])
                   for mid in batch if mid != CRITIC_MODULE_ID}
        # compute_losses updates ValueNorm first: both calls start from its state.
        value_norm = learner.module[CRITIC_MODULE_ID].unwrapped().value_norm
        norm_state = {k: v.clone() for k, v in value_norm.state_dict().items()}
        with torch.no_grad():
            once = learner.compute_losses(fwd_out=fwd_out, batch=batch)[CRITIC_MODULE_ID]
            value_norm.load_state_dict(norm_state)
            batch["shared_policy"][CRITIC_ROWS] = torch.ones(len(rows), dtype=torch.bool)
            every = learner.compute_losses(fwd_out=fwd_out, batch=batch)[CRITIC_MODULE_ID]
        assert float(once) > 0
        np.testing.assert_allclose(float(once), float(every), rtol=1e-5)
    finally:
        algo.stop()
