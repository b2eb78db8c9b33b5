"""config_ranges: what each option may hold, and the message for what it may not."""

import math

import pytest

from rllib_mappg.config_ranges import COMMON_RANGES, Range, check_ranges, options_table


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
