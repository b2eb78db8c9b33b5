"""memory_estimate: the lower bound against hand-computed values."""

import gymnasium as gym
import numpy as np
import pytest

from rllib_mappg.memory_estimate import (
    LEARNER_BATCH_COPIES,
    RUNNER_SAMPLE_COPIES,
    check_trial_fits_memory,
    estimate_trial_bytes,
    space_bytes,
)


def test_space_bytes():
    space = gym.spaces.Dict({"obs": gym.spaces.Box(-1, 1, (18,), np.float32),
                             "state": gym.spaces.Box(-1, 1, (3, 10), np.float64)})
    assert space_bytes(space) == 18 * 4 + 30 * 8
    assert space_bytes(gym.spaces.Discrete(5)) == 8


def test_estimate_by_hand():
    est = estimate_trial_bytes(agent_obs_bytes=[100, 100, 100], batch_env_steps=1000,
                               learner_buffer_bytes=4000 * 300, num_learners=0,
                               num_env_runners=2, num_envs_per_env_runner=8, env_bytes=50)
    step = 300
    assert LEARNER_BATCH_COPIES == 4 and RUNNER_SAMPLE_COPIES == 2
    assert est["learner"] == step * (4 * 1000 + 4000)
    assert est["env_runners"] == 2 * step * 1000 + 2 * 8 * 50
    assert est["total"] == est["learner"] + est["env_runners"]
    # Two learners hold two batches; no remote runner still means one local one.
    two = estimate_trial_bytes(agent_obs_bytes=[300], batch_env_steps=1000,
                               learner_buffer_bytes=0, num_learners=2,
                               num_env_runners=0, num_envs_per_env_runner=8, env_bytes=50)
    assert two["learner"] == 2 * 300 * 4000 and two["env_runners"] == 2 * 300 * 2000 + 8 * 50


def test_refusal_says_what_to_lower():
    est = {"learner": 30 * 2**30, "env_runners": 2**30, "total": 31 * 2**30}
    check_trial_fits_memory(est, 32 * 2**30, what="x", name="MAPPGConfig")
    with pytest.raises(ValueError, match=r"needs at least 31\.0 GiB .*more than the 16\.0 GiB .*env_config N"):
        check_trial_fits_memory(est, 16 * 2**30, what="x", name="MAPPGConfig")


def test_mpe_agent_count_is_bounded_by_memory_not_by_a_fixed_number(monkeypatch):
    from rllib_mappg import MAPPGConfig
    import rllib_mappg.multi_agent_config as mac

    def config(n):
        return MAPPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": n})

    config(8).validate()
    with pytest.raises(ValueError, match="100 agents"):
        config(100).validate()
    # The same N=20 that fits here is refused on a machine with 1 GiB available.
    config(20).validate()
    monkeypatch.setattr(mac, "available_bytes", lambda: 2**30)
    with pytest.raises(ValueError, match="more than the 1.0 GiB"):
        config(20).validate()


def test_maddpg_buffer_counts_the_state_once_per_transition():
    from rllib_mappg import MADDPGConfig

    config = MADDPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 8})
    config.validate()  # Spread-8 with the default 1.25M-transition buffer fits
    from rllib_mappg.envs import make_env

    env = make_env("mpe", {"scenario": "simple_spread_v3", "N": 8})
    spaces = {a: env.get_observation_space(a) for a in env.possible_agents}
    env.close()
    local = space_bytes(spaces["agent_0"]["obs"])
    state = space_bytes(spaces["agent_0"]["state"])
    steps, buffered = config._memory_sizes(spaces)
    assert steps == config.env_steps_per_iteration
    assert buffered == 2 * config.replay_buffer_capacity * (8 * local + state)


def test_available_memory_is_the_kernels_memavailable_without_psutil(tmp_path, monkeypatch):
    import sys

    import rllib_mappg.memory_estimate as me

    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24681184 kB\nMemFree:        1 kB\n"
                       "MemAvailable:   19904524 kB\n")
    monkeypatch.setattr(me, "MEMINFO", meminfo)
    # The package does not depend on psutil: it must not be needed where /proc is.
    monkeypatch.setitem(sys.modules, "psutil", None)
    assert me.available_bytes() == 19904524 * 1024
    # No /proc/meminfo and no psutil: unknown, and the memory check is skipped.
    monkeypatch.setattr(me, "MEMINFO", tmp_path / "missing")
    assert me.available_bytes() is None
    check_trial_fits_memory({"learner": 1, "env_runners": 1, "total": 2**60}, None,
                            what="x", name="MAPPGConfig")


def test_the_real_meminfo_agrees_with_psutil():
    import os

    import rllib_mappg.memory_estimate as me

    psutil = pytest.importorskip("psutil")
    if not os.path.exists(me.MEMINFO):
        pytest.skip("no /proc/meminfo on this system")
    # Two reads a moment apart: equal up to what other processes did in between.
    assert abs(me.available_bytes() - psutil.virtual_memory().available) < 2**28


# The networks: Spread-3's spaces (obs 18, state 54, Discrete(5)) and a small model,
# hidden [16, 16], gru_hidden 16, input_size 16, critic_hidden [16, 16], feature_norm.
SMALL = {"hidden": [16, 16], "gru_hidden": 16, "input_size": 16, "critic_hidden": [16, 16]}
#: Actor by part: inputs LayerNorm(18) 36 + 18x16+16 = 340 and LayerNorm(54) 108 +
#: 54x16+16 = 988; hidden 2 x (16x16+16); GRU 3 x (16x16 + 16x16 + 2x16); heads
#: policy 16x5+5 and aux value 16+1.
SMALL_ACTOR = {"input": 340 + 988, "hidden": 2 * 272, "gru": 3 * 544, "heads": 85 + 17}
#: Critic: LayerNorm(54) 108, 54x16+16 = 880, 16x16+16 = 272, value head 17; no GRU.
SMALL_CRITIC = {"layers": 108 + 880 + 272 + 17, "gru": 0}


def spread_spaces():
    obs = gym.spaces.Dict({"obs": gym.spaces.Box(-np.inf, np.inf, (18,), np.float32),
                           "state": gym.spaces.Box(-np.inf, np.inf, (54,), np.float32)})
    return obs, gym.spaces.Discrete(5)


def test_mappg_parameter_counts_by_hand_and_as_torch_builds_them():
    import torch  # noqa: F401

    from rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module import (
        CentralisedCriticTorchRLModule,
    )
    from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule
    from rllib_mappg.algorithms.mappg.torch.model_config import (
        actor_model_config,
        critic_model_config,
    )
    from rllib_mappg.memory_estimate import mappg_actor_params, mappg_critic_params

    obs, act = spread_spaces()
    assert mappg_actor_params(18, 54, act, actor_model_config(SMALL)) == SMALL_ACTOR
    assert mappg_critic_params(54, critic_model_config(SMALL)) == SMALL_CRITIC

    def numel(module):
        return sum(p.numel() for p in module.parameters())

    # Every switch that changes a layer's shape, against the built modules: a Box
    # action's log-std, layer_norm, no GRU, no feature_norm, a recurrent critic.
    box = gym.spaces.Box(-1, 1, (2,), np.float32)
    for space, extra in [(act, {}), (box, {"layer_norm": True}),
                         (act, {"gru_hidden": 0, "feature_norm": False}),
                         (box, {"critic_gru_hidden": 8, "layer_norm": True})]:
        cfg = {**SMALL, **extra}
        actor = MAPPGActorTorchRLModule(observation_space=obs, action_space=space, model_config=cfg)
        critic = CentralisedCriticTorchRLModule(observation_space=obs["state"], action_space=space,
                                                model_config=cfg, learner_only=True)
        assert sum(mappg_actor_params(18, 54, space, actor_model_config(cfg)).values()) == numel(actor), extra
        assert sum(mappg_critic_params(54, critic_model_config(cfg)).values()) == numel(critic), extra


def test_maddpg_parameter_counts_by_hand_and_as_torch_builds_them():
    from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import (
        MADDPGActorTorchRLModule,
        MADDPGCriticTorchRLModule,
    )
    from rllib_mappg.memory_estimate import mlp_params

    obs, act = spread_spaces()
    # Actor: 18x16+16 = 304, 16x16+16 = 272, 16x5+5 = 85. Critic on state 54 + 3
    # one-hot actions of 5 + a 3-wide agent id = 72: 72x16+16, 16x16+16, 16+1.
    assert mlp_params(18, [16, 16], 5) == 304 + 272 + 85
    assert mlp_params(72, [16, 16], 1) == 1168 + 272 + 17
    cfg = {"actor_hidden": [16, 16], "critic_hidden": [16, 16]}
    actor = MADDPGActorTorchRLModule(observation_space=obs, action_space=act, model_config=cfg)
    critic = MADDPGCriticTorchRLModule(observation_space=obs["state"], action_space=act,
                                       model_config={**cfg, "state_dim": 54,
                                                     "action_dims": [5, 5, 5], "num_agents": 3})
    # The learner's modules hold the target networks too.
    assert sum(p.numel() for p in actor.parameters()) == 2 * (304 + 272 + 85)
    assert sum(p.numel() for p in critic.parameters()) == 2 * (1168 + 272 + 17)


def test_network_bytes_by_hand():
    from rllib_mappg.memory_estimate import ACTIVATION_COPIES, NetworkPart

    assert LEARNER_BATCH_COPIES == 4 and ACTIVATION_COPIES == 2
    actor = NetworkPart("the actor's hidden layers [16, 16]", 544, 6, "x", True, "model_config hidden")
    critic = NetworkPart("the critic's layers", 1277, 4, "x", False, "model_config critic_hidden")
    est = estimate_trial_bytes(agent_obs_bytes=[100], batch_env_steps=10, learner_buffer_bytes=0,
                               num_learners=2, num_env_runners=2, num_envs_per_env_runner=1,
                               env_bytes=0, networks=[actor, critic], module_runners=3,
                               minibatch_floats=1000)
    # Per learner: 6 float32 copies of the actor, 4 of the critic, 2 x 1000 floats;
    # each of the 3 env runners one copy of the actor only.
    data = 2 * 100 * 4 * 10
    assert est["learner"] == data + 2 * (6 * 544 + 4 * 1277) * 4 + 2 * 2 * 1000 * 4
    assert est["env_runners"] == 2 * 100 * 2 * 10 + 3 * 544 * 4
    assert est["total"] == est["learner"] + est["env_runners"]
    assert [t.bytes for t in est["terms"]] == sorted((t.bytes for t in est["terms"]), reverse=True)


def small_spread(cls, n=3, **model_config):
    return cls().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": n}) \
        .rl_module(model_config={**SMALL, **model_config})


def spread_env_spaces(n=3):
    from rllib_mappg.envs import make_env

    env = make_env("mpe", {"scenario": "simple_spread_v3", "N": n})
    try:
        return ({a: env.get_observation_space(a) for a in env.possible_agents},
                {a: env.get_action_space(a) for a in env.possible_agents})
    finally:
        env.close()


def test_mappg_config_counts_its_actors_critic_copies_and_minibatch():
    from rllib_mappg import MAPPGConfig, MAPPOConfig

    obs, act = spread_env_spaces()
    config = small_spread(MAPPGConfig).training(train_batch_size_per_learner=100)
    parts, floats, what = config._network_sizes(obs, act)
    by_name = {p.what: p for p in parts}
    assert by_name["the actor's hidden layers [16, 16]"].params == SMALL_ACTOR["hidden"]
    assert by_name["the actor's input layers (input_size 16)"].params == SMALL_ACTOR["input"]
    assert by_name["the actor's GRU (gru_hidden 16)"].params == SMALL_ACTOR["gru"]
    assert by_name["the critic's layers (critic_hidden [16, 16])"].params == SMALL_CRITIC["layers"]
    # The aux phase's own Adam: two more moments of every actor parameter.
    assert {p.learner_copies for p in parts if p.acts} == {6}
    assert {p.learner_copies for p in parts if not p.acts} == {4}
    # One shared actor, whole-batch minibatches of 3 agents x 100 steps. Per row
    # the policy phase puts 18 + (16 + 32 + 64 + 1) + 5 floats through the actor
    # and 54 + 32 + 1 through the critic; the aux phase 18 + 113 + 5 + 54 + 113.
    assert floats == 300 * (18 + 113 + 5 + 54 + 113) and what == "300 rows of the aux phase"
    mappo_parts, mappo_floats, _ = small_spread(MAPPOConfig).training(
        train_batch_size_per_learner=100, minibatch_size=50)._network_sizes(obs, act)
    assert {p.learner_copies for p in mappo_parts} == {4}
    assert mappo_floats == 50 * (18 + 113 + 5 + 54 + 32 + 1)
    # One actor per agent: three of each actor part.
    own, _, _ = small_spread(MAPPOConfig).training(share_policy=False)._network_sizes(obs, act)
    assert {p.what: p.params for p in own}["the 3 actors' hidden layers [16, 16]"] == 3 * 544


def test_modules_are_counted_on_every_env_runner_that_holds_them():
    from rllib_mappg import MAPPOConfig

    config = MAPPOConfig()
    assert config.env_runners(num_env_runners=2)._acting_module_runners() == 3  # + the local one
    assert config.env_runners(num_env_runners=0)._acting_module_runners() == 1
    config.evaluation(evaluation_interval=1, evaluation_num_env_runners=2)
    assert config._acting_module_runners() == 1 + 3


def test_maddpg_config_counts_targets_and_the_joint_critic():
    from rllib_mappg import MADDPGConfig

    obs, act = spread_env_spaces()
    config = MADDPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3}) \
        .rl_module(model_config={"actor_hidden": [16, 16], "critic_hidden": [16, 16]}) \
        .training(train_batch_size_per_learner=10)
    parts, floats, what = config._network_sizes(obs, act)
    assert [(p.what, p.params, p.learner_copies, p.acts) for p in parts] == [
        ("the actor's layers (actor_hidden [16, 16])", 661, 5, True),
        ("the critic's layers (critic_hidden [16, 16])", 1457, 5, False)]
    # 10 transitions x 3 agents through the actor (18 + 32 + 5) and the critic (72 + 32 + 1).
    assert floats == 30 * (18 + 32 + 5) + 30 * (72 + 32 + 1) and what == "30 rows of 10 joint transitions"


def test_wide_networks_are_refused_naming_the_layers_that_do_not_fit(monkeypatch):
    from rllib_mappg import MADDPGConfig, MAPPOConfig
    import rllib_mappg.multi_agent_config as mac

    def mappo(**model_config):
        return small_spread(MAPPOConfig, **model_config).training(train_batch_size_per_learner=100)

    # The data of this trial is ~2 MB; 16x4096+4096 + 4096x4096+4096 = 16,850,944 parameters,
    # 64 MiB per copy, x4 on the learner and x1 on each of 3 env runners: 450 MiB.
    monkeypatch.setattr(mac, "available_bytes", lambda: 300 * 2**20)
    mappo().validate()
    with pytest.raises(ValueError) as e:
        mappo(hidden=[4096, 4096]).validate()
    msg = str(e.value)
    assert "\n" not in msg
    assert ("more than the 0.3 GiB this machine has available; the largest part is the "
            "actor's hidden layers [4096, 4096]: about 0.4 GiB (16,850,944 parameters") in msg
    assert msg.endswith("x1 on each of 3 env runners). Lower model_config hidden.")
    with pytest.raises(ValueError, match=r"the critic's layers \(critic_hidden \[8192, 8192\]\).*"
                                         r"Lower model_config critic_hidden\.$"):
        mappo(critic_hidden=[8192, 8192]).validate()
    with pytest.raises(ValueError, match=r"the actor's layers \(actor_hidden \[4096, 4096\]\).*"
                                         r"target network.*Lower model_config actor_hidden\.$"):
        MADDPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3}) \
            .training(replay_buffer_capacity=1000) \
            .rl_module(model_config={"actor_hidden": [4096, 4096]}).validate()


def test_hundred_thousand_wide_hidden_layers_are_refused(monkeypatch):
    from rllib_mappg import MAPPGConfig
    import rllib_mappg.multi_agent_config as mac

    # 64 x 100000 + 100000 x 100000 weights and 2 x 100000 biases: 37.3 GiB of float32,
    # x6 on the learner (weights, gradients, two Adams' moments), x1 on 3 env runners.
    monkeypatch.setattr(mac, "available_bytes", lambda: 64 * 2**30)
    with pytest.raises(ValueError, match=r"the actor's hidden layers \[100000, 100000\]: about "
                                         r"335\.5 GiB \(10,006,600,000 parameters, 37\.3 GiB of "
                                         r"float32 weights; x6 on the learner"):
        MAPPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3", "N": 3}) \
            .rl_module(model_config={"hidden": [100000, 100000]}).validate()
