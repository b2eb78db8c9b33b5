"""What a reproduction runs: tasks, algorithm variants and budget profiles.

Hyper-parameters come from the tuned examples (``tuned_examples/mappg_spread.yaml``
for MPE tasks, ``tuned_examples/mappg_walker.yaml`` for MaMuJoCo tasks), so a
reproduction trains exactly what ``rllib train file`` trains; a profile changes only
the budget (env steps, seeds, train batch size, evaluation cadence). The files are
package data (``rllib_mappg/tuned_examples/``; the repository's top-level
``tuned_examples/`` links there), so a wheel install reproduces as a clone does.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from importlib import resources
from typing import Any, Dict, List, Optional

import yaml

#: The packaged tuned examples (an importlib.resources Traversable, not always a Path:
#: the package may be imported from a zip).
TUNED_EXAMPLES = resources.files("rllib_mappg") / "tuned_examples"

#: Task name -> family, env, env_config and parameter sharing (paper V.B, V.C).
TASKS: Dict[str, Dict[str, Any]] = {
    "spread_3": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 3}},
    "spread_6": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 6}},
    "spread_8": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 8}},
    # Speaker and listener have different action spaces: no sharing possible.
    "speaker_listener": {"family": "mpe", "env": "mpe", "share_policy": False,
                         "env_config": {"scenario": "simple_speaker_listener_v4"}},
    "reference": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_reference_v3"}},
    "walker2d_2x3": {"family": "mamujoco", "env": "mamujoco",
                     "env_config": {"scenario": "Walker2d", "agent_conf": "2x3"}},
    "halfcheetah_2x3": {"family": "mamujoco", "env": "mamujoco",
                        "env_config": {"scenario": "HalfCheetah", "agent_conf": "2x3"}},
    "ant_4x2": {"family": "mamujoco", "env": "mamujoco",
                "env_config": {"scenario": "Ant", "agent_conf": "4x2"}},
}

FAMILY_BASE_FILE = {"mpe": "mappg_spread.yaml", "mamujoco": "mappg_walker.yaml"}

#: Algorithm variant -> config changes over MAPPG (paper Fig. 2 names the ablations).
ALGOS: Dict[str, Dict[str, Any]] = {
    "MAPPG": {},
    "MAPPO": {"use_aux_phase": False},
    "MAPPG-NV": {"aux_critic_epochs": 0},
    "MAPPG-NMD": {"aux_kl": "ppg"},
    "MAPPG-NA": {"aux_critic_epochs": 0, "aux_kl": "ppg"},
}


@dataclass(frozen=True)
class Study:
    """One table or figure: ``algos`` x ``tasks`` x ``seeds`` at one budget.

    Attributes:
        name: directory and report name (e.g. "mpe", "ablation").
        tasks, algos: keys of TASKS and ALGOS.
        seeds: number of seeds (0 .. seeds-1).
        timesteps: env steps per trial.
        eval_interval: training iterations between greedy evaluations.
        eval_episodes: episodes per evaluation.
        train_batch_size: env steps per iteration (None: the tuned example's).
        metric: what the report scores: "eval" (greedy evaluation team return) or
            "train" (the training iterations' team return, the convention of the
            official MAPPO code's logged "average episode rewards").
    """

    name: str
    tasks: List[str]
    algos: List[str]
    seeds: int
    timesteps: int
    eval_interval: int
    eval_episodes: int
    train_batch_size: Optional[int] = None
    metric: str = "eval"


PROFILES: Dict[str, List[Study]] = {
    # The paper's protocol: 10M env steps, 5 seeds, its MPE tasks and three MaMuJoCo tasks.
    "paper": [
        Study("mpe", ["spread_3", "spread_6", "spread_8", "speaker_listener", "reference"],
              ["MAPPG", "MAPPO"], 5, 10_000_000, 25, 32),
        Study("mamujoco", ["walker2d_2x3", "halfcheetah_2x3", "ant_4x2"],
              ["MAPPG", "MAPPO"], 5, 10_000_000, 25, 10),
        Study("ablation", ["walker2d_2x3"],
              ["MAPPG", "MAPPG-NV", "MAPPG-NMD", "MAPPG-NA"], 5, 10_000_000, 25, 10),
    ],
    # About 1 h on 2 cores (55 minutes measured, results/laptop/): Spread-3 MAPPG vs
    # MAPPO, 3 seeds, and the Walker2d ablation at a budget where learning has only
    # started.
    "laptop": [
        Study("mpe", ["spread_3"], ["MAPPG", "MAPPO"], 3, 150_000, 5, 20, train_batch_size=1600),
        Study("ablation", ["walker2d_2x3"], ["MAPPG", "MAPPG-NV", "MAPPG-NMD", "MAPPG-NA"],
              2, 100_000, 2, 4),
    ],
    # Parity with the official MAPPO code at 1M env steps (its curve measured on this
    # machine: README "Results"): Spread-3 with 3 seeds, Walker2d 2x3 with 2, scored
    # on the training iterations' team return as the official code logs it.
    "parity": [
        Study("parity_mpe", ["spread_3"], ["MAPPO", "MAPPG"], 3, 1_000_000, 50, 32,
              metric="train"),
        Study("parity_mamujoco", ["walker2d_2x3"], ["MAPPO", "MAPPG"], 2, 1_000_000, 50, 5,
              metric="train"),
    ],
    # Seconds: for tests and for checking an installation.
    "smoke": [
        Study("mpe", ["spread_3"], ["MAPPG", "MAPPO"], 2, 300, 1, 2, train_batch_size=100),
    ],
}


def select(profile: str, *, tasks: Optional[List[str]] = None, algos: Optional[List[str]] = None,
           seeds: Optional[int] = None, timesteps: Optional[int] = None) -> List[Study]:
    """The profile's studies, narrowed or resized by command-line choices."""
    if profile not in PROFILES:
        raise ValueError(f"Unknown profile {profile!r}; choose one of {sorted(PROFILES)}.")
    for name in tasks or []:
        if name not in TASKS:
            raise ValueError(f"Unknown task {name!r}; choose from {sorted(TASKS)}.")
    for name in algos or []:
        if name not in ALGOS:
            raise ValueError(f"Unknown algorithm {name!r}; choose from {sorted(ALGOS)}.")
    if seeds is not None and seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}.")
    if timesteps is not None and timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {timesteps}.")
    studies = []
    for study in PROFILES[profile]:
        study = replace(
            study,
            tasks=[t for t in study.tasks if not tasks or t in tasks],
            algos=[a for a in study.algos if not algos or a in algos],
            seeds=seeds or study.seeds,
            timesteps=timesteps or study.timesteps,
        )
        if study.tasks and study.algos:
            studies.append(study)
    if tasks and not studies:
        # Tasks outside the profile's studies still get a MAPPG-vs-MAPPO study.
        base = PROFILES[profile][0]
        studies.append(replace(base, name="custom", tasks=list(tasks),
                               algos=list(algos or ["MAPPG", "MAPPO"]),
                               seeds=seeds or base.seeds, timesteps=timesteps or base.timesteps))
    return studies


def _tuned_config(family: str) -> Dict[str, Any]:
    path = TUNED_EXAMPLES / FAMILY_BASE_FILE[family]
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: reproductions read their hyper-parameters from the "
            "package's tuned_examples/, which this installation lacks; reinstall "
            "rllib-mappg (from a clone: pip install -e .)."
        )
    (experiment,) = yaml.safe_load(path.read_text(encoding="utf-8")).values()
    return experiment["config"]


def trial_config(study: Study, task: str, algo: str) -> Dict[str, Any]:
    """The MAPPG config dict (Tune param_space, without the seed) of one cell."""
    spec = TASKS[task]
    config = copy.deepcopy(_tuned_config(spec["family"]))
    config["env"] = spec["env"]
    tuned_env_config = dict(config.get("env_config", {}))
    if spec["family"] == "mpe":
        # The tuned file's scenario and N belong to Spread-3; its other keys (e.g.
        # time_in_state) hold for every MPE task.
        tuned_env_config.pop("N", None)
    config["env_config"] = {**tuned_env_config, **spec["env_config"]}
    if "share_policy" in spec:
        config["share_policy"] = spec["share_policy"]
    config.update(ALGOS[algo])
    if study.train_batch_size:
        config["train_batch_size_per_learner"] = study.train_batch_size
        mb = config.get("minibatch_size")
        if mb and mb > study.train_batch_size:
            config["minibatch_size"] = study.train_batch_size
    config["md_anneal_timesteps"] = study.timesteps
    # One process per trial plus a mostly idle evaluation runner, 1 CPU together (Ray
    # rejects 0-CPU bundles): two trials at a time on 2 cores.
    config["num_env_runners"] = 0
    config["num_cpus_for_main_process"] = 0.9
    config["num_cpus_per_learner"] = 0.9  # the local learner's bundle is the larger of the two
    config["evaluation_interval"] = study.eval_interval
    config["evaluation_duration"] = study.eval_episodes
    config["evaluation_duration_unit"] = "episodes"
    config["evaluation_num_env_runners"] = 1
    config["evaluation_config"] = {"explore": False, "num_cpus_per_env_runner": 0.1}
    return config
