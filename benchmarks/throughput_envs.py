"""The envs ``throughput.py`` measures and reports, by key: label, env, env_config and
the tuned examples whose sizes it trains at; and the MPE scenarios of row (f)."""

from typing import Any, Dict

ENVS: Dict[str, Dict[str, Any]] = {
    "spread3": {
        "label": "Spread-3, mpe2",
        "env": "mpe",
        "env_config": {"scenario": "simple_spread_v3", "N": 3, "backend": "mpe2"},
        "tuned": "tuned_examples/mappg_spread.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_spread.yaml",
    },
    "spread8": {
        "label": "Spread-8, mpe2",
        "env": "mpe",
        "env_config": {"scenario": "simple_spread_v3", "N": 8, "backend": "mpe2"},
        "tuned": "tuned_examples/mappg_spread8.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_spread8.yaml",
    },
    "spread3_numpy": {
        "label": "Spread-3, numpy MPE",
        "env": "mpe",
        "env_config": {"scenario": "simple_spread_v3", "N": 3, "backend": "numpy"},
        "tuned": "tuned_examples/mappg_spread.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_spread.yaml",
    },
    "spread6_numpy": {
        "label": "Spread-6, numpy MPE",
        "env": "mpe",
        "env_config": {"scenario": "simple_spread_v3", "N": 6, "backend": "numpy"},
        "tuned": "tuned_examples/mappg_spread6.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_spread6.yaml",
    },
    "spread8_numpy": {
        "label": "Spread-8, numpy MPE",
        "env": "mpe",
        "env_config": {"scenario": "simple_spread_v3", "N": 8, "backend": "numpy"},
        "tuned": "tuned_examples/mappg_spread8.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_spread8.yaml",
    },
    "walker": {
        "label": "Walker2d 2x3",
        "env": "mamujoco",
        "env_config": {"scenario": "Walker2d", "agent_conf": "2x3", "agent_obsk": 1,
                       "max_episode_steps": 1000},
        "tuned": "tuned_examples/mappg_walker.yaml",
        "tuned_maddpg": "tuned_examples/maddpg_walker.yaml",
    },
}


VECTOR_MPE_SCENARIOS = {
    "Spread-3": {"scenario": "simple_spread_v3", "N": 3},
    "Spread-6": {"scenario": "simple_spread_v3", "N": 6},
    "Spread-8": {"scenario": "simple_spread_v3", "N": 8},
    "Speaker-Listener": {"scenario": "simple_speaker_listener_v4"},
    "Reference": {"scenario": "simple_reference_v3"},
}
