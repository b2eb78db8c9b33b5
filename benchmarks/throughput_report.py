"""The tables of a ``throughput.py`` run (Markdown) from its JSON numbers, the
ceilings row (h) computed from them, and ``--from-json`` re-rendering of a saved run.
Measures nothing."""

from __future__ import annotations

import json
import os
import sys
from typing import Any, Dict

import phase_limit  # benchmarks/, the script's own folder
from throughput_envs import ENVS, VECTOR_MPE_SCENARIOS

def _fmt(x: float, nd: int = 0) -> str:
    return f"{x:,.{nd}f}" if x == x else "n/a"


# Issue 12's (d) targets, as shares of the raw rate (a): MAPPG and MAPPO training.
TARGETS = {"mappg": 0.40, "mappo": 0.50}


def limits_by_agents(results: Dict[str, Any]) -> Dict[int, Dict[str, Any]]:
    """Row (g)'s runs by Spread size N (a saved run from before N was a parameter
    holds one Spread-3 run)."""
    limit = results.get("phase_limit") or {}
    runs = limit.get("runs", [limit] if "medians" in limit else [])
    return {int(r.get("n_agents", 3)): r for r in runs}


def ceilings(envs: Dict[str, Any], limits: Dict[int, Dict[str, Any]]) -> Dict[str, Dict[str, float]]:
    """(h): the fastest a loop that samples, then trains, could run on the Spread envs
    whose size row (g) timed (the tuned example's batch and networks; mpe2 or the numpy
    MPE). Sampling runs at the faster of the two raw rates of (a) (one env per
    process, or the runner's envs round-robin: for the numpy MPE its vector env, which
    the lean runner outruns (a) with). Per aux cycle of K iterations of B env steps (B,
    K and the limits in seconds from (g)), MAPPG:
    K*B / (K*B / rate + K * policy limit + aux limit); MAPPO: B / (B / rate + policy
    limit). Shares are of (a), as the targets are."""
    out = {}
    for name, r in envs.items():
        s = r.get("sampling", {})
        raw = s.get("raw", {}).get("steps_per_s")
        spec = ENVS.get(name, {})
        limit = limits.get(spec.get("env_config", {}).get("N"))
        if not raw or limit is None or spec.get("env") != "mpe":
            continue
        med = limit["medians"]
        b, k = int(limit["train_batch"]), int(limit["aux_interval"])
        policy = phase_limit.policy_limit(limit)
        rate = max(raw, s.get("raw_vec", {}).get("steps_per_s", 0.0))
        mappo = b / (b / rate + policy)
        mappg = k * b / (k * b / rate + k * policy + med["aux_plain"])
        out[name] = {"mappg": mappg, "mappo": mappo, "mappg_over_raw": mappg / raw,
                     "mappo_over_raw": mappo / raw}
    return out


def tables(results: Dict[str, Any]) -> str:
    lines = []
    envs = results["envs"]
    lines.append("Sampling, env steps/s on all cores (median of %d interleaved repeats)\n"
                 % results["args"]["repeats"])
    lines.append("| env | (a) raw | (b) stock runner | (c) lean runner | (c)/(a) | (c)/(b) | "
                 "raw, runner's envs round-robin | (c)/that |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in envs.items():
        s = r.get("sampling")
        if not s:
            continue
        a, b, c, v = (s[k]["steps_per_s"] for k in ("raw", "stock", "lean", "raw_vec"))
        lines.append(f"| {ENVS[name]['label']} | {_fmt(a)} | {_fmt(b)} | {_fmt(c)} | "
                     f"{c / a:.0%} | {c / b:.1f}x | {_fmt(v)} | {c / v:.0%} |")
    lines.append("")
    lines.append("Training (d), env steps per wall second over whole aux cycles; share of "
                 "wall time sampling / policy phase / aux phase")
    lines.append("")
    lines.append("| env | batch | MAPPG (d) | (d)/(a) | MAPPG shares | MAPPO | MAPPO/(a) | MAPPO shares | "
                 "MAPPG/MAPPO wall |")
    lines.append("|---|---:|---:|---:|---|---:|---:|---|---:|")
    for name, r in envs.items():
        t = r.get("training")
        if not t:
            continue
        a = r.get("sampling", {}).get("raw", {}).get("steps_per_s", float("nan"))
        g, o = t["mappg"], t["mappo"]

        def shares(x):
            return f"{x['share_sampling']:.0%} / {x['share_policy']:.0%} / {x['share_aux']:.0%}"

        lines.append(f"| {ENVS[name]['label']} | {t['train_batch']} | {_fmt(g['steps_per_s'])} | "
                     f"{g['steps_per_s'] / a:.0%} | {shares(g)} | {_fmt(o['steps_per_s'])} | "
                     f"{o['steps_per_s'] / a:.0%} | {shares(o)} | {t['mappg_over_mappo_wall']:.2f} |")
    if any(r.get("maddpg") for r in envs.values()):
        lines.append("")
        lines.append("MADDPG (e), tuned sizes: env steps per wall second, gradient updates "
                     "(critic + actors + Polyak) per second of update time, shares of wall time")
        lines.append("")
        lines.append("| env | env steps / iteration | updates / iteration | batch | env steps/s | "
                     "(e)/(a) | updates/s | sampling / updates |")
        lines.append("|---|---:|---:|---:|---:|---:|---:|---|")
        for name, r in envs.items():
            e = r.get("maddpg")
            if not e:
                continue
            a = r.get("sampling", {}).get("raw", {}).get("steps_per_s", float("nan"))
            lines.append(f"| {ENVS[name]['label']} | {e['env_steps_per_iteration']} | "
                         f"{e['updates_per_iteration']} | {e['batch']} | {_fmt(e['steps_per_s'])} | "
                         f"{e['steps_per_s'] / a:.0%} | {_fmt(e['updates_per_s'], 1)} | "
                         f"{e['share_sampling']:.0%} / {e['share_updates']:.0%} |")
    v = results.get("vector_mpe")
    if v:
        lines.append("")
        lines.append(f"Numpy MPE (f): raw env steps/s on one core, {v['num_envs']} sub-envs in one "
                     "vector env against mpe2 stepped one env at a time (median of interleaved repeats)")
        lines.append("")
        lines.append("| scenario | mpe2 (`mpe` env) | numpy vector env | speed-up | numpy world arrays only | speed-up |")
        lines.append("|---|---:|---:|---:|---:|---:|")
        for label in VECTOR_MPE_SCENARIOS:
            r = v[label]
            lines.append(f"| {label} | {_fmt(r['mpe2'])} | {_fmt(r['vector_env'])} | "
                         f"{r['vector_env'] / r['mpe2']:.1f}x | {_fmt(r['world'])} | {r['world'] / r['mpe2']:.0f}x |")
    limits = limits_by_agents(results)
    for n in sorted(limits):
        lines.append("")
        lines.append("(g) limit: " + phase_limit.table(limits[n]))
    if len(limits) > 1:
        lines.append("")
        lines.append("(g) by number of agents: learner seconds per 1,000 agent steps per epoch")
        lines.append("")
        lines.append(phase_limit.scaling_table([limits[n] for n in sorted(limits)]))
    if results.get("ceilings"):
        lines.append("")
        lines.append("(h) ceiling of a sample-then-train iteration: env steps/s if sampling ran at "
                     "the raw rate (a) (the faster of its two columns) and both phases at their "
                     "plain-torch limits (g), nothing else (no GAE pass, no weight sync); "
                     "against the targets")
        lines.append("")
        lines.append("| env | MAPPG ceiling | /(a) | MAPPG (d) | target | MAPPO ceiling | /(a) | "
                     "MAPPO (d) | target |")
        lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for name, c in results["ceilings"].items():
            t = envs[name].get("training", {})
            d = {k: t.get(k, {}).get("steps_per_s", float("nan")) for k in ("mappg", "mappo")}
            lines.append(f"| {ENVS[name]['label']} | {_fmt(c['mappg'])} | {c['mappg_over_raw']:.0%} | "
                         f"{_fmt(d['mappg'])} | {TARGETS['mappg']:.0%} | {_fmt(c['mappo'])} | "
                         f"{c['mappo_over_raw']:.0%} | {_fmt(d['mappo'])} | {TARGETS['mappo']:.0%} |")
    lines.append("")
    lines.append("Peak RSS per process, MB")
    lines.append("")
    lines.append("| env | raw worker | stock runner | lean runner | MAPPG runner | driver (all learners) |")
    lines.append("|---|---:|---:|---:|---:|---:|")
    for name, r in envs.items():
        s, t = r.get("sampling", {}), r.get("training", {})

        def rss(x):
            vals = [v["rss_mb"] for v in x.get("runners", [])] if x else []
            return _fmt(max(vals)) if vals else "n/a"

        mappg_rss = max(t["mappg"]["runner_rss_mb"]) if t else float("nan")
        lines.append(f"| {ENVS[name]['label']} | {_fmt(s.get('raw', {}).get('rss_mb', float('nan')))} | "
                     f"{rss(s.get('stock'))} | {rss(s.get('lean'))} | {_fmt(mappg_rss)} | "
                     f"{_fmt(results['driver_rss_mb'])} |")
    m = results["machine"]
    lines.append("")
    lines.append(f"Machine: {m.get('cpu_model')}, {m.get('cpus')} CPUs, {m.get('memory_gb')} GB; "
                 f"{m.get('platform')}; Python {m.get('python')}, ray {m.get('ray')}, "
                 f"torch {m.get('torch')}. Load average before {results['loadavg_before']}, "
                 f"after {results['loadavg_after']}. Runners: "
                 f"{results['defaults']['num_env_runners']} x "
                 f"{results['defaults']['num_envs_per_env_runner']} envs, "
                 f"{results['defaults']['num_cpus_per_env_runner']} CPU each; learner threads "
                 f"{results['defaults'].get('learner_threads')}. "
                 f"Total {results['seconds']:.0f} s" + (" (--quick: not meaningful)" if results["args"]["quick"] else "") + ".")
    return "\n".join(lines)


def rerender(path: str) -> int:
    """--from-json: the tables of a saved run, with (h) computed from its numbers."""
    if not os.path.isfile(path):
        print(f"throughput.py: no saved run at {path!r}; give the JSON file a run wrote "
              "with --json.", file=sys.stderr)
        return 2
    with open(path) as f:
        results = json.load(f)
    if results.get("phase_limit"):
        results["ceilings"] = ceilings(results["envs"], limits_by_agents(results))
    publish(results, path)
    return 0


def publish(results: Dict[str, Any], path: str) -> None:
    """Prints the run's tables and writes the run, tables included, to ``path``."""
    results["table_markdown"] = tables(results)
    print(results["table_markdown"])
    with open(path, "w") as f:
        json.dump(results, f, indent=2, default=str)
