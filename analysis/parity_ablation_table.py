"""Prints the single-seed ablation table of results/parity/abl_*_s1 (training team return).

    python analysis/parity_ablation_table.py
"""
import glob
import json
from pathlib import Path

import numpy as np

# The data: results/parity/ of the repository.
HERE = Path(__file__).resolve().parent.parent / "results" / "parity"
RUNS = {
    "abl_base_s1": "old defaults (ReLU, no LayerNorm, PyTorch init, 3 layers before the GRU, Adam eps 1e-8, bootstrap at the time limit)",
    "abl_timeterm_s1": "old defaults + time limit terminal + time in the critic's state",
    "abl_offnet_s1": "official network (Tanh, LayerNorm, orthogonal, 2 layers) + Adam eps 1e-5, bootstrap",
    "abl_offnet_timeterm_s1": "official network + Adam eps 1e-5 + time limit terminal + time in state (the previous MPE default: MLP critic)",
    "abl_offnet_timeterm_noln_s1": "previous default without LayerNorm",
    "abl_offnet_timeterm_relu_s1": "previous default with ReLU instead of Tanh",
    "rcritic_s1": "previous default + recurrent critic (critic_gru_hidden 64): today's MPE default",
}
POINTS = (100_000, 250_000, 500_000, 750_000, 1_000_000)


def curve(run):
    rows = []
    for f in glob.glob(str(HERE / run / "**" / "result.json"), recursive=True):
        for line in open(f):
            r = json.loads(line)
            rows.append((r["num_env_steps_sampled_lifetime"],
                         r["env_runners"]["team_episode_return_mean"]))
    rows.sort()
    return np.array([s for s, _ in rows]), np.array([v for _, v in rows], float)


print("| variant (Spread-3, MAPPO, seed 1) | " + " | ".join(f"{p // 1000}k" for p in POINTS) + " |")
print("|---|" + "---:|" * len(POINTS))
print("| official MAPPO code, seeds 1 / 2 | -176.9 / -176.2 | -161.1 / -158.0 | -147.2 / -146.0 "
      "| -137.6 / -139.6 | -132.6 / -130.6 |")
for run, text in RUNS.items():
    steps, values = curve(run)
    cells = []
    for p in POINTS:
        if not len(steps) or steps[-1] < p - 10_000:
            cells.append("-")
            continue
        i = int(np.argmin(np.abs(steps - p)))
        cells.append(f"{values[max(0, i - 4): i + 5].mean():.1f}")  # 9 iterations around p
    print(f"| {text} | " + " | ".join(cells) + " |")
