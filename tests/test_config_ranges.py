"""config_ranges: what each option may hold, and the message for what it may not."""

import math

import pytest

from rllib_mappg.config_ranges import (
    COMMON_RANGES,
    SEED_LIMIT,
    Range,
    check_ranges,
    check_seed,
    first_non_finite,
    options_table,
)


class Cfg:
    def __init__(self, **kwargs):
        self.__dict__.update(kwargs)


@pytest.mark.parametrize("rng,good,bad", [
    (Range("int", low=1), [1, 5, 10**9], [0, -1, 1.5, True, "3", None, math.inf]),
    (Range("float", low=0, high=1, low_open=True), [1e-9, 0.5, 1, 1.0], [0, 0.0, 1.01, math.nan, "0.5"]),
    (Range("int", low=1, none_ok=True), [None, 1], [0, "auto"]),
    (Range("int", low=1, also=("auto",)), ["auto", 3], ["Auto", 0]),
    (Range("bool"), [True, False], [0, 1, "true", None]),
    (Range("lr", low=0), [0, 7e-4, [[0, 1e-3], [1000, 0.0]]],
     [-1, [[5, 1e-3]], [[0, 1e-3], [10, -1.0]], [[0, 1e-3], [10, 1e-3], [5, 1e-4]], [], "7e-4"]),
])
def test_allows(rng, good, bad):
    assert all(rng.allows(v) for v in good), [v for v in good if not rng.allows(v)]
    assert not any(rng.allows(v) for v in bad), [v for v in bad if rng.allows(v)]


def test_message_names_key_value_and_range():
    with pytest.raises(ValueError) as info:
        check_ranges(Cfg(gamma=1.5), COMMON_RANGES, "MAPPGConfig")
    assert str(info.value) == "Invalid MAPPGConfig: gamma must be a finite number in (0, 1], got 1.5."


def test_yaml_text_number_gets_a_hint():
    # PyYAML reads 7e-4 (no dot) as the string "7e-4".
    with pytest.raises(ValueError, match=r"got '7e-4'\. Write it as a number, e.g\. 0\.0007"):
        check_ranges(Cfg(lr="7e-4"), COMMON_RANGES, "MAPPGConfig")


def test_options_the_config_lacks_are_skipped():
    check_ranges(Cfg(), COMMON_RANGES, "X")


def test_defaults_of_every_config_are_in_range():
    from rllib_mappg import MADDPGConfig, MAPPGConfig, MAPPOConfig
    from rllib_mappg.algorithms.maddpg.maddpg import MADDPG_RANGES
    from rllib_mappg.algorithms.mappg.mappg import MAPPG_RANGES

    for cfg, own in ((MAPPGConfig(), MAPPG_RANGES), (MAPPOConfig(), MAPPG_RANGES),
                     (MADDPGConfig(), MADDPG_RANGES)):
        check_ranges(cfg, COMMON_RANGES, type(cfg).__name__)
        check_ranges(cfg, own, type(cfg).__name__)
        assert all(hasattr(cfg, key) for key in own)


def test_options_table_reads_in_words():
    table = options_table({"n": Range("int", low=1, none_ok=True)})
    assert table == {"n": "an int >= 1 (or None)"}


def test_seed_is_below_numpys_limit():
    assert SEED_LIMIT == 2**32
    check_ranges(Cfg(seed=2**32 - 1), COMMON_RANGES, "X")
    with pytest.raises(ValueError) as info:
        check_ranges(Cfg(seed=2**32), COMMON_RANGES, "MAPPGConfig")
    # The bound as an exact int: ":g" would print 4.29497e+09.
    assert str(info.value) == ("Invalid MAPPGConfig: seed must be an int in [0, 4294967296) "
                               "(or None), got 4294967296.")


def test_seed_leaves_room_for_the_env_runner_offsets_rllib_adds():
    # RLlib seeds numpy with seed + k in env runner k, + 1_000_000 in evaluation runners.
    check_seed(Cfg(seed=2**32 - 1, num_env_runners=0), "X")
    check_seed(Cfg(seed=2**32 - 3, num_env_runners=2), "X")
    with pytest.raises(ValueError, match=r"^Invalid X: seed must be <= 4294967293 with this "
                                         r"config, got 4294967294: RLlib seeds numpy with "
                                         r"seed \+ 2 in its last env runner"):
        check_seed(Cfg(seed=2**32 - 2, num_env_runners=2), "X")
    evaluating = dict(num_env_runners=2, evaluation_interval=1, evaluation_num_env_runners=1)
    check_seed(Cfg(seed=2**32 - 1_000_002, **evaluating), "X")
    with pytest.raises(ValueError, match=r"seed \+ 1000001 in its last evaluation env runner"):
        check_seed(Cfg(seed=2**32 - 1_000_001, **evaluating), "X")
    # Without evaluation_interval nothing evaluates during training.
    check_seed(Cfg(seed=2**32 - 1_000_001, **{**evaluating, "evaluation_interval": None}), "X")
    # Not an int, or None: check_ranges' business.
    for seed in (None, "7", 1.5, True):
        check_seed(Cfg(seed=seed, num_env_runners=2), "X")


def test_first_non_finite_names_the_key_path():
    config = {"lr": 1e-3, "n": 2**70, "model_config": {"hidden": [64, 64], "act": "relu"},
              "env_config": {"weights": (1.0, {"w": math.nan})}, 3: [math.inf]}
    path, value = first_non_finite(config, "config")
    assert path == "config.env_config.weights[1].w" and math.isnan(value)
    assert first_non_finite({3: [-math.inf]}, "config") == ("config[3][0]", -math.inf)
    assert first_non_finite({"a": [1, 2.5, None, "inf", True]}, "config") is None


def test_validate_refuses_non_finite_numbers_in_model_and_env_config():
    from rllib_mappg import MADDPGConfig, MAPPGConfig

    for cfg in (MAPPGConfig(), MADDPGConfig()):
        name = type(cfg).__name__
        cfg.rl_module(model_config={"hidden": [math.inf]})
        with pytest.raises(ValueError, match=rf"^Invalid {name}: model_config\.hidden\[0\] is "
                                             r"inf; every number in a config must be finite\.$"):
            cfg.validate()
    cfg = MAPPGConfig().environment("mpe", env_config={"scenario": "simple_spread_v3",
                                                        "max_cycles": -math.inf})
    with pytest.raises(ValueError, match=r"env_config\.max_cycles is -inf"):
        cfg.validate()
