"""Tuned examples: every file validates, MAPPO twins differ from their MAPPG file only
in the aux phase, the reproduction's task table reads the files it names, and a short
run of each MPE task's files trains with the task's agents and modules."""

from pathlib import Path

import numpy as np
import pytest

from rllib_mappg.cli import _algo_classes, load_experiments, validate_experiment
from rllib_mappg.experiments.spec import TASKS, tuned_file
from rllib_mappg.names import SHARED_POLICY_ID

ROOT = Path(__file__).resolve().parents[1]
TUNED = ROOT / "tuned_examples"
ALL_FILES = sorted(TUNED.rglob("*.yaml"))

#: The Table I tasks' own files (Spread-3's run in many other tests).
TASK_FILES = [f"{algo}_{task}.yaml" for task in ("speaker_listener", "reference", "spread6", "spread8")
              for algo in ("mappg", "mappo", "maddpg")]


def experiment(name: str) -> dict:
    (exp,) = load_experiments(str(TUNED / name)).values()
    return exp


def test_every_tuned_example_validates():
    assert len(ALL_FILES) >= 20
    for path in ALL_FILES:
        for exp in load_experiments(str(path)).values():
            validate_experiment(exp)


def test_mappo_twins_only_turn_the_aux_phase_off():
    twins = sorted(TUNED.glob("mappo_*.yaml"))
    assert len(twins) >= 6
    for mappo in twins:
        a = experiment(mappo.name)
        b = experiment(mappo.name.replace("mappo_", "mappg_"))
        assert a["run"] == "MAPPO" and b["run"] == "MAPPG"
        assert a["config"].pop("use_aux_phase") is False
        assert b["config"].pop("use_aux_phase") is True
        assert a["config"] == b["config"] and a["stop"] == b["stop"] and a["env"] == b["env"]


@pytest.mark.parametrize("task", [t for t in TASKS if "files" in TASKS[t]])
def test_the_task_table_and_the_task_files_agree(task):
    spec = TASKS[task]
    for algo in ("MAPPG", "MADDPG"):
        exp = experiment(tuned_file(task, algo))
        assert exp["env"] == spec["env"]
        env_config = exp["config"]["env_config"]
        assert {k: env_config.get(k) for k in spec["env_config"]} == spec["env_config"]
        if "share_policy" in spec:
            assert exp["config"]["share_policy"] is spec["share_policy"]


def test_the_official_scripts_differences_are_what_the_task_files_change():
    spread = experiment("mappg_spread.yaml")["config"]
    sl = experiment("mappg_speaker_listener.yaml")
    ref = experiment("mappg_reference.yaml")
    # train_mpe_comm.sh / train_mpe_reference.sh: 15 epochs, 2M / 3M steps; the
    # speaker and listener keep their own policies, Reference shares.
    assert sl["config"]["num_epochs"] == ref["config"]["num_epochs"] == 15
    assert sl["stop"]["num_env_steps_sampled_lifetime"] == sl["config"]["md_anneal_timesteps"] == 2_000_000
    assert ref["stop"]["num_env_steps_sampled_lifetime"] == ref["config"]["md_anneal_timesteps"] == 3_000_000
    assert sl["config"]["share_policy"] is False and ref["config"]["share_policy"] is True
    # The official Reference env's action: a move and a word, two categoricals.
    assert ref["config"]["env_config"]["factored_actions"] is True
    assert experiment("mappo_reference.yaml")["config"]["env_config"]["factored_actions"] is True
    same = ("lr", "train_batch_size_per_learner", "model_config", "clip_param", "entropy_coeff")
    for exp in (sl, ref, experiment("mappg_spread6.yaml"), experiment("mappg_spread8.yaml")):
        assert {k: exp["config"][k] for k in same} == {k: spread[k] for k in same}
        assert exp["config"]["env_config"]["time_in_state"] is True
    # MADDPG at a fifth of each on-policy budget.
    for task, steps in (("speaker_listener", 2_000_000), ("reference", 3_000_000), ("spread6", 20_000_000)):
        assert experiment(f"maddpg_{task}.yaml")["stop"]["num_env_steps_sampled_lifetime"] == steps // 5


def shrunk(exp: dict) -> dict:
    """The file's config at test size: one process, a few short updates."""
    config = dict(exp["config"], env=exp["env"], num_env_runners=0, num_envs_per_env_runner=2)
    model = dict(config.get("model_config") or {})
    if exp["run"] == "MADDPG":
        config.update(env_steps_per_iteration=100, updates_per_iteration=2,
                      train_batch_size_per_learner=32, learning_starts=50,
                      replay_buffer_capacity=1000)
        model.update(actor_hidden=[16, 16], critic_hidden=[16, 16])
    else:
        config.update(train_batch_size_per_learner=100, num_epochs=1, aux_interval=1,
                      aux_epochs=1, aux_critic_epochs=1, md_anneal_timesteps=200)
        model.update(hidden=[16], gru_hidden=16, critic_gru_hidden=16)
    config["model_config"] = model
    return config


@pytest.mark.parametrize("name", TASK_FILES)
def test_a_short_run_of_each_task_file_trains(name):
    exp = experiment(name)
    config = _algo_classes()[exp["run"]].get_default_config().update_from_dict(shrunk(exp))
    algo = config.build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        modules = set(algo.env_runner.module.keys())
    finally:
        algo.stop()
    team = results[-1]["env_runners"]["team_episode_return_mean"]
    assert np.isfinite(team) and team < 0
    # Every MPE task but Speaker-Listener shares one actor (paper V.B).
    shared = exp["config"]["share_policy"]
    assert shared is ("speaker_listener" not in name)
    assert modules == ({SHARED_POLICY_ID} if shared else {"speaker_0", "listener_0"})
    if exp["run"] == "MAPPG":
        assert results[-1]["mappg"]["aux_phase_ran"]


def test_from_tuned_example_gives_the_files_settings_in_python():
    from rllib_mappg import MADDPGConfig, MAPPGConfig

    config = MAPPGConfig.from_tuned_example("mappg_speaker_listener.yaml")
    exp = experiment("mappg_speaker_listener.yaml")
    assert config.env == "mpe" and config.env_config == exp["config"]["env_config"]
    assert config.num_epochs == 15 and config.adam_eps == 1e-5 and config.share_policy is False
    assert config.model_config["activation"] == "tanh" and config.model_config["critic_gru_hidden"] == 64
    config.validate()
    # MAPPGConfig() alone: the paper's literal network.
    plain = MAPPGConfig()
    assert plain.model_config.get("activation", "relu") == "relu" and plain.adam_eps == 1e-8
    assert MAPPGConfig.from_tuned_example("mappo_walker.yaml").use_aux_phase is False
    assert MADDPGConfig.from_tuned_example("maddpg_reference.yaml").env_config["scenario"] == "simple_reference_v3"
    with pytest.raises(ValueError, match=r"No tuned example 'mappg_sprad.yaml'; choose one of \[.*'mappg_spread.yaml'"):
        MAPPGConfig.from_tuned_example("mappg_sprad.yaml")
    with pytest.raises(ValueError, match="runs MADDPG; MAPPGConfig takes files that run MAPPG or MAPPO"):
        MAPPGConfig.from_tuned_example("maddpg_spread.yaml")
    with pytest.raises(ValueError, match="holds search spaces"):
        MAPPGConfig.from_tuned_example("sweeps/mappg_spread_aux_sweep.yaml")


def test_the_harl_walker_file_has_harls_two_shared_actor_minibatches_per_epoch():
    # RLlib's minibatch_size counts rows of each module's batch: a shared actor's
    # batch holds both agents' steps, so HARL's actor_num_mini_batch 2 is 2 x 4,000.
    cfg = experiment("mappo_walker_harl.yaml")["config"]
    assert cfg["share_policy"] is True and cfg["model_config"]["gru_hidden"] == 0
    n_agents, harl_minibatches = 2, 2
    assert cfg["minibatch_size"] * harl_minibatches == cfg["train_batch_size_per_learner"] * n_agents
    assert cfg["num_env_runners"] * cfg["num_envs_per_env_runner"] == 20
