"""The issue-12 rerun (seed 0, parity profile) against the studies' seed 0, iteration by iteration.

Usage: python analysis/parity_rerun_compare.py
"""
import csv, glob, os

os.chdir(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "parity"))
pairs = {"MAPPO": ("study_rcritic/parity_mpe/spread_3/MAPPO/*seed=0*/progress.csv", "rerun_issue12/MAPPO/*/spread_3/MAPPO/*/progress.csv"),
         "MAPPG": ("study_sepadam/*/spread_3/MAPPG/*seed=0*/progress.csv", "rerun_issue12/MAPPG/*/spread_3/MAPPG/*/progress.csv")}
for algo, (old, new) in pairs.items():
    fo, fn = glob.glob(old), glob.glob(new)
    if not fo or not fn:
        print(algo, "missing", fo, fn); continue
    ro = {int(r["training_iteration"]): float(r["env_runners/team_episode_return_mean"]) for r in csv.DictReader(open(fo[0]))}
    rn = {int(r["training_iteration"]): float(r["env_runners/team_episode_return_mean"]) for r in csv.DictReader(open(fn[0]))}
    common = sorted(set(ro) & set(rn))
    same = sum(ro[i] == rn[i] for i in common)
    diff = max(abs(ro[i] - rn[i]) for i in common)
    print(algo, f"{len(common)} common iterations, {same} bit-identical, max |diff| {diff:.3g}")
