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
from dataclasses import dataclass, replace
from importlib import resources
from typing import Any, Dict, List, Optional

from rllib_mappg.experiment_files import load_packaged_experiment

#: The packaged tuned examples (an importlib.resources Traversable, not always a Path:
#: the package may be imported from a zip).
TUNED_EXAMPLES = resources.files("rllib_mappg") / "tuned_examples"

#: Task name -> family, env, env_config and parameter sharing (paper V.B, V.C), and
#: where a task has its own tuned examples, their files (on-policy: the MAPPG file,
#: whose MAPPO twin differs only in the aux phase; off-policy: the MADDPG file).
TASKS: Dict[str, Dict[str, Any]] = {
    "spread_3": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 3},
                 "files": ("mappg_spread.yaml", "maddpg_spread.yaml")},
    "spread_6": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 6},
                 "files": ("mappg_spread6.yaml", "maddpg_spread6.yaml")},
    "spread_8": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_spread_v3", "N": 8},
                 "files": ("mappg_spread8.yaml", "maddpg_spread8.yaml")},
    # Speaker and listener have different action spaces: no sharing possible.
    "speaker_listener": {"family": "mpe", "env": "mpe", "share_policy": False,
                         "env_config": {"scenario": "simple_speaker_listener_v4"},
                         "files": ("mappg_speaker_listener.yaml", "maddpg_speaker_listener.yaml")},
    "reference": {"family": "mpe", "env": "mpe", "env_config": {"scenario": "simple_reference_v3"},
                  "files": ("mappg_reference.yaml", "maddpg_reference.yaml")},
    "walker2d_2x3": {"family": "mamujoco", "env": "mamujoco",
                     "env_config": {"scenario": "Walker2d", "agent_conf": "2x3"},
                     "files": ("mappg_walker.yaml", "maddpg_walker.yaml")},
    "halfcheetah_2x3": {"family": "mamujoco", "env": "mamujoco",
                        "env_config": {"scenario": "HalfCheetah", "agent_conf": "2x3"}},
    "ant_4x2": {"family": "mamujoco", "env": "mamujoco",
                "env_config": {"scenario": "Ant", "agent_conf": "4x2"}},
}

#: Tasks without tuned examples of their own borrow their family's (env_config and
#: parameter sharing from TASKS laid over it).
FAMILY_BASE_FILE = {"mpe": "mappg_spread.yaml", "mamujoco": "mappg_walker.yaml"}
#: The off-policy algorithm's own tuned examples (its options differ from MAPPG's).
MADDPG_FAMILY_BASE_FILE = {"mpe": "maddpg_spread.yaml", "mamujoco": "maddpg_walker.yaml"}

#: Algorithm variant -> config changes over MAPPG (paper Fig. 2 names the ablations).
ALGOS: Dict[str, Dict[str, Any]] = {
    "MAPPG": {},
    "MAPPO": {"use_aux_phase": False},
    "MAPPG-NV": {"aux_critic_epochs": 0},
    "MAPPG-NMD": {"aux_kl": "ppg"},
    "MAPPG-NA": {"aux_critic_epochs": 0, "aux_kl": "ppg"},
    "MADDPG": {},
}
#: Variants that are not MAPPG configs: their trainable (by registered name).
OFF_POLICY_ALGOS = {"MADDPG": "MADDPG"}


def trainable_name(algo: str) -> str:
    """The registered trainable that runs variant ``algo`` ("MAPPG" or "MADDPG")."""
    return OFF_POLICY_ALGOS.get(algo, "MAPPG")


@dataclass(frozen=True)
class Study:
    """One table or figure: ``algos`` x ``tasks`` x ``seeds`` at one budget.

    Attributes:
        name: directory and report name (e.g. "mpe", "ablation").
        tasks, algos: keys of TASKS and ALGOS.
        seeds: number of seeds per cell (first_seed .. first_seed + seeds - 1).
        timesteps: env steps per trial.
        eval_interval: training iterations between greedy evaluations.
        eval_episodes: episodes per evaluation.
        train_batch_size: env steps per iteration (None: the tuned example's).
        metric: what the report scores: "eval" (greedy evaluation team return) or
            "train" (the training iterations' team return, the convention of the
            official MAPPO code's logged "average episode rewards").
        off_policy_fraction: off-policy variants (MADDPG) train for this share of
            ``timesteps`` (paper V.C: 2M against the on-policy 10M on MaMuJoCo).
        task_timesteps: env steps per trial by task, where tasks differ (None: every
            task trains ``timesteps``).
        algo_seeds: seeds by variant, where variants differ (None: every variant
            runs ``seeds``).
        first_seed: the lowest seed of every cell (default 0). A study run in parts,
            on machines that do not keep each other's trial folders, names the seeds
            a part still lacks with it.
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
    off_policy_fraction: float = 1.0
    task_timesteps: Optional[Dict[str, int]] = None
    algo_seeds: Optional[Dict[str, int]] = None
    first_seed: int = 0

    def on_policy_timesteps(self, task: Optional[str] = None) -> int:
        """Env steps per on-policy trial of ``task``."""
        return (self.task_timesteps or {}).get(task, self.timesteps)

    def timesteps_of(self, algo: str, task: Optional[str] = None) -> int:
        """Env steps per trial of variant ``algo`` on ``task``."""
        timesteps = self.on_policy_timesteps(task)
        if algo in OFF_POLICY_ALGOS:
            return max(1, int(round(timesteps * self.off_policy_fraction)))
        return timesteps

    def seeds_of(self, algo: str) -> int:
        """Number of seeds of variant ``algo``."""
        return (self.algo_seeds or {}).get(algo, self.seeds)

    def seed_list(self, algo: str) -> List[int]:
        """The seeds variant ``algo`` runs, lowest first."""
        return list(range(self.first_seed, self.first_seed + self.seeds_of(algo)))


PROFILES: Dict[str, List[Study]] = {
    # The paper's protocol: 10M env steps, 5 seeds, its MPE tasks and three MaMuJoCo tasks.
    "paper": [
        Study("mpe", ["spread_3", "spread_6", "spread_8", "speaker_listener", "reference"],
              ["MAPPG", "MAPPO", "MADDPG"], 5, 10_000_000, 25, 32),
        Study("mamujoco", ["walker2d_2x3", "halfcheetah_2x3", "ant_4x2"],
              ["MAPPG", "MAPPO", "MADDPG"], 5, 10_000_000, 25, 10, off_policy_fraction=0.2),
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
    # machine: docs/results.md): Spread-3 with 3 seeds, Walker2d 2x3 with 2, scored
    # on the training iterations' team return as the official code logs it.
    "parity": [
        Study("parity_mpe", ["spread_3"], ["MAPPO", "MAPPG", "MADDPG"], 3, 1_000_000, 50, 32,
              metric="train"),
        Study("parity_mamujoco", ["walker2d_2x3"], ["MAPPO", "MAPPG", "MADDPG"], 2, 1_000_000,
              50, 5, metric="train", off_policy_fraction=0.5),
    ],
    # The paper's Table I on this machine: its five MPE tasks, MAPPG and MAPPO over 3
    # seeds, MADDPG over 2 at a fifth of each budget. Speaker-Listener and Reference at
    # the official scripts' full budgets, the Spreads at 3M (the official 20M would take
    # ~100 h here). Greedy evaluation of 32 episodes every 10 iterations (32k env steps
    # on-policy); the table scores the last 10.
    "table1": [
        Study("table1", ["speaker_listener", "reference", "spread_3", "spread_6", "spread_8"],
              ["MAPPG", "MAPPO", "MADDPG"], 3, 3_000_000, 10, 32, off_policy_fraction=0.2,
              task_timesteps={"speaker_listener": 2_000_000},
              algo_seeds={"MADDPG": 2}),
    ],
    # Seconds: for tests and for checking an installation.
    "smoke": [
        Study("mpe", ["spread_3"], ["MAPPG", "MAPPO", "MADDPG"], 2, 300, 1, 2,
              train_batch_size=100),
    ],
}


def select(profile: str, *, tasks: Optional[List[str]] = None, algos: Optional[List[str]] = None,
           seeds: Optional[int] = None, timesteps: Optional[int] = None,
           first_seed: int = 0, studies: Optional[List[str]] = None) -> List[Study]:
    """The profile's studies, narrowed or resized by command-line choices.

    ``studies`` keeps only the named studies of the profile: the paper profile's
    ablation repeats the MaMuJoCo study's Walker2d MAPPG cell, so ``--algos MAPPG``
    alone runs that cell twice.
    """
    if profile not in PROFILES:
        raise ValueError(f"Unknown profile {profile!r}; choose one of {sorted(PROFILES)}.")
    names = [study.name for study in PROFILES[profile]]
    for name in studies or []:
        if name not in names:
            raise ValueError(f"The {profile!r} profile has no study {name!r}; choose from {names}.")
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
    if first_seed < 0:
        raise ValueError(f"--first-seed must be >= 0, got {first_seed}.")
    chosen = []
    for study in PROFILES[profile]:
        if studies and study.name not in studies:
            continue
        study = replace(
            study,
            tasks=[t for t in study.tasks if not tasks or t in tasks],
            algos=[a for a in study.algos if not algos or a in algos],
            seeds=seeds or study.seeds,
            timesteps=timesteps or study.timesteps,
            # A budget or seed count named on the command line holds for every cell.
            task_timesteps=None if timesteps else study.task_timesteps,
            algo_seeds=None if seeds else study.algo_seeds,
            first_seed=first_seed,
        )
        if study.tasks and study.algos:
            chosen.append(study)
    if tasks and not chosen and not studies:
        # Tasks outside the profile's studies still get a MAPPG-vs-MAPPO study.
        base = PROFILES[profile][0]
        chosen.append(replace(base, name="custom", tasks=list(tasks),
                               algos=list(algos or ["MAPPG", "MAPPO"]),
                               seeds=seeds or base.seeds, timesteps=timesteps or base.timesteps,
                               first_seed=first_seed))
    if not chosen and studies:
        raise ValueError(
            f"The {profile!r} profile's studies {list(studies)} have no cell of tasks "
            f"{list(tasks or [])} x algorithms {list(algos or [])}: drop --studies, or "
            "name tasks and algorithms those studies run."
        )
    if not chosen:
        having = sorted({a for study in PROFILES[profile] for a in study.algos})
        raise ValueError(
            f"The {profile!r} profile runs none of {sorted(algos or [])} (it runs {having}); "
            "choose another --profile (e.g. parity or paper), or name --tasks to run them "
            "on those tasks at this profile's budget."
        )
    return chosen


def tuned_file(task: str, algo: str = "MAPPG") -> str:
    """The packaged tuned example (a name under ``tuned_examples/``) that a cell of
    ``task`` x ``algo`` reads its settings from."""
    spec = TASKS[task]
    off_policy = algo in OFF_POLICY_ALGOS
    if "files" in spec:
        return spec["files"][1 if off_policy else 0]
    return (MADDPG_FAMILY_BASE_FILE if off_policy else FAMILY_BASE_FILE)[spec["family"]]


def _tuned_config(name: str) -> Dict[str, Any]:
    if not (TUNED_EXAMPLES / name).is_file():
        raise FileNotFoundError(
            f"tuned_examples/{name} not found: reproductions read their hyper-parameters "
            "from the package's tuned_examples/, which this installation lacks; reinstall "
            "rllib-mappg (from a clone: pip install -e .)."
        )
    return load_packaged_experiment(TUNED_EXAMPLES, name)["config"]


def trial_config(study: Study, task: str, algo: str) -> Dict[str, Any]:
    """The config dict (Tune param_space, without the seed) of one cell: a MAPPG
    config, or for MADDPG a MADDPG config from its own tuned example."""
    spec = TASKS[task]
    off_policy = algo in OFF_POLICY_ALGOS
    config = copy.deepcopy(_tuned_config(tuned_file(task, algo)))
    config["env"] = spec["env"]
    if "files" not in spec:
        # A family file's scenario and N belong to its own task; its other keys (e.g.
        # time_in_state) hold for every task of the family.
        tuned_env_config = dict(config.get("env_config", {}))
        if spec["family"] == "mpe":
            tuned_env_config.pop("N", None)
        config["env_config"] = {**tuned_env_config, **spec["env_config"]}
        if "share_policy" in spec:
            config["share_policy"] = spec["share_policy"]
    config.update(ALGOS[algo])
    if off_policy:
        # A study's train_batch_size is the on-policy sample per iteration; MADDPG's
        # counterpart is env_steps_per_iteration (its batch is drawn from the buffer).
        if study.train_batch_size:
            config["env_steps_per_iteration"] = study.train_batch_size
    else:
        if study.train_batch_size:
            config["train_batch_size_per_learner"] = study.train_batch_size
            mb = config.get("minibatch_size")
            if mb and mb > study.train_batch_size:
                config["minibatch_size"] = study.train_batch_size
        config["md_anneal_timesteps"] = study.on_policy_timesteps(task)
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
