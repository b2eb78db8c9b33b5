"""The YAML search-space reader: what Tune gets, what is validated, how many trials."""

import pytest

from rllib_mappg.cli.search_space import (
    count_trials,
    find_search_spaces,
    first_variant,
    resolve_search_spaces,
    variants_to_validate,
)
from rllib_mappg.cli_common import CLIError

CONFIG = {
    "lr": {"loguniform": [1e-4, 1e-3]},
    "aux_interval": {"choice": [2, 4, 8]},
    "env_config": {"N": {"grid_search": [3, 6]}, "scenario": "simple_spread_v3"},
    "model_config": {"hidden": [64, 64]},
    "seed": {"randint": [0, 10]},
    "gamma": 0.99,
}


def test_every_form_is_found_once_at_its_path_in_key_order():
    spaces = find_search_spaces(CONFIG)
    assert [(s.path, s.kind) for s in spaces] == [
        (("lr",), "loguniform"), (("aux_interval",), "choice"),
        (("env_config", "N"), "grid_search"), (("seed",), "randint")]


def test_first_variant_takes_first_values_and_low_bounds():
    assert first_variant(CONFIG) == {
        "lr": 1e-4, "aux_interval": 2, "env_config": {"N": 3, "scenario": "simple_spread_v3"},
        "model_config": {"hidden": [64, 64]}, "seed": 0, "gamma": 0.99}
    assert CONFIG["env_config"]["N"] == {"grid_search": [3, 6]}  # the input is not edited


def test_variants_change_one_search_space_at_a_time():
    variants = variants_to_validate(CONFIG)
    changed = [(path, v) for path, v in variants]
    assert changed[0][0] == ()
    assert [(p, v["lr"], v["aux_interval"], v["env_config"]["N"], v["seed"])
            for p, v in changed[1:]] == [
        (("lr",), 1e-3, 2, 3, 0), (("aux_interval",), 1e-4, 4, 3, 0),
        (("aux_interval",), 1e-4, 8, 3, 0), (("env_config", "N"), 1e-4, 2, 6, 0),
        # randint's high is exclusive: its largest value is 9.
        (("seed",), 1e-4, 2, 3, 9)]


def test_tune_gets_domains_for_samplers_and_the_grid_as_written():
    from ray.tune.search.sample import Domain

    out = resolve_search_spaces(CONFIG)
    assert all(isinstance(out[k], Domain) for k in ("lr", "aux_interval", "seed"))
    assert out["env_config"] == {"N": {"grid_search": [3, 6]}, "scenario": "simple_spread_v3"}
    assert out["gamma"] == 0.99 and out["model_config"] == {"hidden": [64, 64]}


def test_trial_count_multiplies_grids_and_counts_samplers_as_many():
    assert count_trials({"a": {"grid_search": [1, 2, 3]}, "b": {"c": {"grid_search": [1, 2]}}}) == 6
    assert count_trials({"a": 1}) == 1
    assert count_trials({"lr": {"uniform": [0.1, 0.2]}}) == 2


def test_a_sampler_without_two_bounds_names_its_key():
    with pytest.raises(CLIError, match=r"config\.model_config\.lr: \{uniform: \[low, high\]\} needs two numbers"):
        find_search_spaces({"model_config": {"lr": {"uniform": [0.1]}}})


def test_resolved_and_first_variant_configs_share_no_dict_with_the_input():
    config = {"env_config": {"N": 3, "extra": {"a": 1}}, "lr": {"grid_search": [1, 2]}}
    for out in (resolve_search_spaces(config), first_variant(config)):
        out["env_config"]["extra"]["a"] = 2
        out["env_config"]["N"] = 6
    assert config == {"env_config": {"N": 3, "extra": {"a": 1}}, "lr": {"grid_search": [1, 2]}}
