"""Prints the aux-phase ablation of results/parity/aux_ablation/ (why MAPPG trails MAPPO
early on Spread-3): MAPPG variants at 100k and 250k env steps beside MAPPG and MAPPO of
the recurrent-critic study with the same seeds (training team return, mean of the 9
iterations around each point).

    python analysis/parity_aux_ablation_table.py
"""
import glob
import json
from pathlib import Path

import numpy as np

# The data: results/parity/ of the repository.
HERE = Path(__file__).resolve().parent.parent / "results" / "parity"
STUDY = HERE / "study_rcritic" / "parity_mpe" / "spread_3"
VARIANTS = {
    "nv": "no extra critic epochs (aux_critic_epochs 0: NV)",
    "noactoraux": "no actor aux epochs (aux_epochs 0; the critic's extra epochs kept)",
    "kl10": "KL weight 10 from the start (t_k = 0.1 constant)",
    "sepadam": "separate Adam for the actors' aux steps (aux_optimizer separate)",
}
POINTS = (100_000, 150_000, 200_000, 250_000)


def curve(files):
    rows = {}
    for f in files:
        for line in open(f):
            try:
                r = json.loads(line)
            except ValueError:
                continue
            rows[r["num_env_steps_sampled_lifetime"]] = r["env_runners"]["team_episode_return_mean"]
    steps = np.array(sorted(rows))
    return steps, np.array([rows[s] for s in steps], float)


def at(steps, values, point):
    i = int(np.searchsorted(steps, point))
    if i >= len(steps) or abs(steps[min(i, len(steps) - 1)] - point) > 3200 * 5:
        return None
    return float(values[max(0, i - 4):i + 5].mean())


def fmt(xs):
    if not xs or any(x is None for x in xs):
        return "-"
    return " / ".join(f"{x:.1f}" for x in xs) + (f" (mean {np.mean(xs):.1f})" if len(xs) > 1 else "")


def study_curve(algo, seed):
    return curve(glob.glob(str(STUDY / algo / f"*seed={seed}_*" / "result.json")))


seeds = sorted({int(p.name.rsplit("_s", 1)[1]) for p in (HERE / "aux_ablation").glob("*_s*")})
print("| variant (Spread-3, MAPPG, seeds " + ", ".join(map(str, seeds)) + ") | "
      + " | ".join(f"{p // 1000}k" for p in POINTS) + " |")
print("|---|" + "---:|" * len(POINTS))
for algo, text in (("MAPPO", "MAPPO (study)"),
                   ("MAPPG", "MAPPG with the shared Adam, the previous default (study)")):
    curves = [study_curve(algo, s) for s in seeds]
    print(f"| {text} | " + " | ".join(fmt([at(*c, p) for c in curves]) for p in POINTS) + " |")
for name, text in VARIANTS.items():
    curves, used = [], []
    for s in seeds:
        files = glob.glob(str(HERE / "aux_ablation" / f"{name}_s{s}" / "**" / "result.json"),
                          recursive=True)
        c = curve(files)
        if len(c[0]) and c[0][-1] >= POINTS[-1]:  # finished runs only
            curves.append(c)
            used.append(s)
    if curves:
        label = f"MAPPG, {text}, seed{'s' if len(used) > 1 else ''} {', '.join(map(str, used))}"
        print(f"| {label} | " + " | ".join(fmt([at(*c, p) for c in curves]) for p in POINTS)
              + " |")
