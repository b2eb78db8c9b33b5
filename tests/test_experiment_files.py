"""Tuned-example files with ``base:``: what a child file inherits, replaces and merges,
and the messages for files that cannot be read."""

from pathlib import Path

import pytest
import yaml

from rllib_mappg.experiment_files import (
    ExperimentFileError,
    deep_update,
    is_search_space,
    load_experiment_file,
    load_packaged_experiment,
)

ROOT = Path(__file__).resolve().parents[1]
TUNED = ROOT / "rllib_mappg" / "tuned_examples"

BASE = {
    "base-run": {
        "run": "MAPPG",
        "env": "mpe",
        "stop": {"num_env_steps_sampled_lifetime": 1000, "training_iteration": 9},
        "config": {
            "lr": 0.001,
            "env_config": {"scenario": "simple_spread_v3", "N": 3, "time_in_state": True},
            "model_config": {"hidden": [64], "gru_hidden": 64},
            "aux_interval": {"grid_search": [2, 4]},
        },
    }
}


def write(path: Path, data) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def test_child_merges_config_key_by_key_and_replaces_the_rest(tmp_path):
    write(tmp_path / "base.yaml", BASE)
    child = write(tmp_path / "sub" / "child.yaml", {"child-run": {
        "base": "../base.yaml",
        "run": "MAPPO",
        "stop": {"training_iteration": 2},
        "config": {"env_config": {"N": 6}, "model_config": {"hidden": [128]},
                   "lr": {"choice": [0.1, 0.2]}, "aux_interval": 8, "seed": 3},
    }})
    (name, exp), = load_experiment_file(child).items()
    assert name == "child-run" and exp["run"] == "MAPPO" and exp["env"] == "mpe"
    assert "base" not in exp
    # stop is one unit: the child's replaces the base's whole.
    assert exp["stop"] == {"training_iteration": 2}
    assert exp["config"] == {
        "lr": {"choice": [0.1, 0.2]},
        "env_config": {"scenario": "simple_spread_v3", "N": 6, "time_in_state": True},
        "model_config": {"hidden": [128], "gru_hidden": 64},
        "aux_interval": 8,
        "seed": 3,
    }
    # The base file itself is read as it was.
    assert load_experiment_file(tmp_path / "base.yaml") == BASE


def test_bases_chain_and_a_search_space_is_replaced_not_merged(tmp_path):
    write(tmp_path / "a.yaml", BASE)
    write(tmp_path / "b.yaml", {"b": {"base": "a.yaml", "config": {"lr": 0.5}}})
    c = write(tmp_path / "c.yaml", {"c": {"base": "b.yaml",
                                          "config": {"aux_interval": {"grid_search": [16]},
                                                     "env_config": {"N": 4}}}})
    (exp,) = load_experiment_file(c).values()
    assert exp["config"]["lr"] == 0.5
    assert exp["config"]["aux_interval"] == {"grid_search": [16]}
    assert exp["config"]["env_config"] == {"scenario": "simple_spread_v3", "N": 4,
                                           "time_in_state": True}


def test_deep_update_leaves_its_inputs_alone():
    base = {"a": {"b": 1, "c": {"grid_search": [1, 2]}}}
    out = deep_update(base, {"a": {"b": 2, "c": {"d": 1}}})
    assert out == {"a": {"b": 2, "c": {"d": 1}}}
    assert base == {"a": {"b": 1, "c": {"grid_search": [1, 2]}}}
    assert is_search_space({"uniform": [0, 1]}) and not is_search_space({"uniform": 1, "x": 2})


@pytest.mark.parametrize("child, needle", [
    ({"x": {"base": "missing.yaml"}}, "No such file: "),
    ({"x": {"base": 3}}, "give the base file's path relative to this file"),
    ({"x": {"base": "/etc/passwd"}}, "outside the folder"),
    ({"x": {"base": "base.yaml", "bsae": 1}}, "unknown key(s) ['bsae']"),
    ({"x": {"base": "two.yaml"}}, "a base file must hold one"),
    ({"x": {"base": "base.yaml", "config": [1, 2]}}, "it must be a mapping of option: value"),
])
def test_bad_base_files_say_what_to_change(tmp_path, child, needle):
    write(tmp_path / "base.yaml", BASE)
    write(tmp_path / "two.yaml", {**BASE, "other": BASE["base-run"]})
    path = write(tmp_path / "child.yaml", child)
    with pytest.raises(ExperimentFileError) as e:
        load_experiment_file(path)
    assert needle in str(e.value)
    assert "child.yaml" in str(e.value)


def test_a_missing_base_names_both_files(tmp_path):
    path = write(tmp_path / "child.yaml", {"x": {"base": "gone.yaml"}})
    with pytest.raises(ExperimentFileError, match=r"No such file: .*gone\.yaml \(the base of "
                                                  r"experiment 'x' in .*child\.yaml\)"):
        load_experiment_file(path)


def test_base_loops_are_refused(tmp_path):
    write(tmp_path / "a.yaml", {"a": {"base": "b.yaml"}})
    write(tmp_path / "b.yaml", {"b": {"base": "a.yaml"}})
    with pytest.raises(ExperimentFileError, match="base files form a loop"):
        load_experiment_file(tmp_path / "a.yaml")
    write(tmp_path / "self.yaml", {"s": {"base": "self.yaml"}})
    with pytest.raises(ExperimentFileError, match="base files form a loop"):
        load_experiment_file(tmp_path / "self.yaml")


def test_invalid_yaml_and_empty_files(tmp_path):
    with pytest.raises(ExperimentFileError, match="is not valid YAML"):
        load_experiment_file(write(tmp_path / "bad.yaml", "a: [1,\n"))
    with pytest.raises(ExperimentFileError, match="or name a base file"):
        load_experiment_file(write(tmp_path / "empty.yaml", ""))


def test_packaged_reader_resolves_bases_like_the_file_reader():
    for name in ("mappo_spread.yaml", "sweeps/mappg_spread_seeds.yaml", "cluster/mappg_walker_32cpu.yaml"):
        (from_disk,) = load_experiment_file(TUNED / name).values()
        assert load_packaged_experiment(TUNED, name) == from_disk


@pytest.mark.parametrize("text, needle", [
    ("x:\n  run: MAPPG\n  config:\n    lr: 0.1\n    gamma: 0.9\n    lr: 0.2\n",
     "key 'lr' appears twice in one mapping (lines 4 and 6); only the last would count. "
     "Remove one of them."),
    ("x:\n  run: MAPPG\n  config:\n    env_config:\n      N: 3\n      N: 6\n",
     "key 'N' appears twice in one mapping (lines 5 and 6)"),
    ("x:\n  run: MAPPG\n  run: MAPPO\n", "key 'run' appears twice in one mapping (lines 2 and 3)"),
    ("x:\n  config: {lr: 0.1, lr: 0.2}\n",
     "key 'lr' appears twice in one mapping (line 2, columns 12 and 21)"),
    ("a:\n  run: MAPPG\nb:\n  run: MAPPG\na:\n  run: MAPPO\n",
     "experiment name 'a' is used twice (lines 1 and 5); only the last would run. Give each "
     "experiment its own name."),
])
def test_duplicate_keys_and_experiment_names_are_refused_with_their_lines(tmp_path, text, needle):
    path = write(tmp_path / "dup.yaml", text)
    with pytest.raises(ExperimentFileError) as e:
        load_experiment_file(path)
    assert str(e.value).startswith(f"{path}: {needle}")
    assert "\n" not in str(e.value)


def test_a_duplicate_key_in_a_base_file_names_the_base(tmp_path):
    write(tmp_path / "base.yaml", "b:\n  run: MAPPG\n  config:\n    lr: 1\n    lr: 2\n")
    child = write(tmp_path / "child.yaml", {"c": {"base": "base.yaml"}})
    with pytest.raises(ExperimentFileError, match=r"base\.yaml: key 'lr' appears twice in one "
                                                  r"mapping \(lines 4 and 5\).*\(the base of "
                                                  r"experiment 'c' in .*child\.yaml\)"):
        load_experiment_file(child)


def test_yaml_merge_keys_still_override_without_an_error(tmp_path):
    # `<<: *anchor` then the same key is YAML's way to override a merged value.
    path = write(tmp_path / "merge.yaml", "x:\n  run: MAPPG\n  stop: &s {training_iteration: 2}\n"
                                          "  config:\n    <<: *s\n    training_iteration: 3\n")
    (exp,) = load_experiment_file(path).values()
    assert exp["config"] == {"training_iteration": 3}
