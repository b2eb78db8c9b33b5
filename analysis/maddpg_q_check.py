"""Does a MADDPG critic overestimate? Its logged Q against what any policy could be worth.

Usage (repository root):
    python analysis/maddpg_q_check.py <trial folder or study root> ... [--max-reward R]
e.g. python analysis/maddpg_q_check.py <worktree>/results/table1_s8maddpg1

For every MADDPG trial found (a folder with progress.csv and checkpoint_*), from the last
iteration's log and the last checkpoint's learner state (the running mean and std of the
team reward per step that the critic's targets are standardised by):
  Q          mean Q of the replayed actions (learners/shared_critic/q_mean)
  gap        the critic's Q at the actors' current actions (minus the actor loss, whose
             small logit penalty is ignored) less Q of the replayed actions
  gap fixed point  gamma / (1 - gamma) x gap: where a critic bootstrapping from the target
             actors' argmax actions settles if that gap persists
  bound      the most any policy can be worth: the largest standardised reward per step,
             (R - mean) / std with R = --max-reward (default 0: MPE's Spread and Reference
             never pay more than 0 per step), summed with gamma over an endless episode
  at rate    the value of going on at the actors' own rate: the last iteration's training
             team return per episode step, standardised, over (1 - gamma)
Q above "bound" is overestimation by definition; Q far above "at rate" is overestimation of
the policy actually played.
"""

from __future__ import annotations

import csv
import json
import math
import pickle
import sys
from pathlib import Path
from typing import Dict, List

PREFIX = "learners/shared_critic/"


def trial_dirs(root: Path) -> List[Path]:
    """Trial folders under ``root`` (or ``root`` itself) that hold a MADDPG critic's log."""
    found = [p.parent for p in sorted(root.rglob("progress.csv"))]
    return [d for d in found if any(d.glob("checkpoint_*"))]


def last_row(progress: Path) -> Dict[str, str]:
    with open(progress, newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r.get(PREFIX + "q_mean")]
    if not rows:
        raise SystemExit(f"{progress}: no {PREFIX}q_mean column with values (is this a MADDPG "
                         "trial, and did it log its learner? rllib_mappg's MADDPG writes it)")
    return rows[-1]


def reward_stats(trial: Path) -> Dict[str, float]:
    checkpoints = sorted(trial.glob("checkpoint_*"))
    state_file = checkpoints[-1] / "learner_group" / "learner" / "state.pkl"
    if not state_file.is_file():
        raise SystemExit(f"{state_file}: missing (the last checkpoint holds no learner state)")
    with open(state_file, "rb") as f:
        stats = pickle.load(f).get("maddpg_reward_stats")
    if not stats:
        raise SystemExit(f"{state_file}: no maddpg_reward_stats (a checkpoint of another "
                         "algorithm, or of a MADDPG without reward standardisation)")
    return stats


def check(trial: Path, max_reward: float = 0.0) -> Dict[str, float]:
    """The figures above for one trial folder."""
    row = last_row(trial / "progress.csv")
    gamma = float(json.loads((trial / "params.json").read_text())["gamma"])
    stats = reward_stats(trial)
    mean, std = float(stats["mean"]), math.sqrt(float(stats["var"]))
    q = float(row[PREFIX + "q_mean"])
    gap = -float(row[PREFIX + "actor_loss"]) - q
    per_step = (float(row["env_runners/team_episode_return_mean"])
                / float(row["env_runners/episode_len_mean"]))
    return {
        "env_steps": float(row["num_env_steps_sampled_lifetime"]),
        "q": q,
        "target": float(row[PREFIX + "target_mean"]),
        "critic_loss": float(row[PREFIX + "critic_loss"]),
        "gap": gap,
        "gap_fixed_point": gamma / (1.0 - gamma) * gap,
        "reward_mean": mean,
        "reward_std": std,
        "bound": (max_reward - mean) / std / (1.0 - gamma),
        "at_rate": (per_step - mean) / std / (1.0 - gamma),
    }


def main(argv: List[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    max_reward = 0.0
    if "--max-reward" in argv:
        i = argv.index("--max-reward")
        try:
            max_reward = float(argv[i + 1])
        except (IndexError, ValueError):
            raise SystemExit("--max-reward: give the most the task pays per step, e.g. "
                             "--max-reward 0") from None
        argv = argv[:i] + argv[i + 2:]
    for arg in argv:
        root = Path(arg)
        if not root.is_dir():
            raise SystemExit(f"{arg}: no such folder (give a MADDPG trial folder or the "
                             "--storage-path of its study)")
        trials = trial_dirs(root)
        if not trials:
            raise SystemExit(f"{arg}: no trial with progress.csv and a checkpoint under it")
        for trial in trials:
            c = check(trial, max_reward)
            verdict = "above the bound" if c["q"] > c["bound"] else "within the bound"
            print(f"{trial}: at {c['env_steps']:,.0f} env steps Q {c['q']:.1f} (target "
                  f"{c['target']:.1f}, critic loss {c['critic_loss']:.2f}), {verdict} "
                  f"{c['bound']:.1f}; at the actors' rate {c['at_rate']:.1f}; gap {c['gap']:.2f} "
                  f"-> fixed point {c['gap_fixed_point']:.1f}; reward per step mean "
                  f"{c['reward_mean']:.1f}, std {c['reward_std']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
