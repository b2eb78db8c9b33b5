"""Why does a recurrent actor's greedy policy fail where its sampled one works?

Usage (repository root):
    python analysis/recurrent_greedy.py CHECKPOINT [--episodes N] [--action-noise S ...]
        [--obs-noise S ...] [--seed SEED] [--json FILE]

Plays whole episodes one after another (as ``rllib evaluate`` does) with a Box-action
MAPPG/MAPPO checkpoint, each agent's GRU state carried from step to step, under
several kinds of injected noise:
- ``--action-noise s``: the env gets mean + s * std * N(0, 1) (s = 0: greedy, the
  distribution's mean; s = 1: the policy's own samples, as in training);
- ``--obs-noise s``: the actor reads its observation plus s * N(0, 1) (the observations
  are standardised, so s is in units of their std) and acts greedily; the env and the
  rest of the episode are unchanged.
If observation noise rescues the greedy policy as action noise does, the failure sits in
what the actor computes from noiseless inputs (its recurrent state), not in the control
loop itself.

For each setting: team returns and lengths per episode, and the GRU state over each
episode: mean |h|, the share of entries with |h| > 0.99 (a saturated state stops
responding to its input), the mean step-to-step change ||h_t - h_{t-1}|| / sqrt(H) (near
0: a fixed point), the distance of each step's state from the mean state under the
policy's own samples (s = 1) in units of that distribution's per-unit std (an
out-of-distribution state reads high), and the policy's mean action magnitude.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Dict, List, Optional

import numpy as np


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="Algorithm checkpoint directory (.../checkpoint_00000N)")
    p.add_argument("--episodes", type=int, default=5, help="Episodes per setting (default 5)")
    p.add_argument("--action-noise", type=float, nargs="*", default=[0.0, 0.1, 0.25, 1.0],
                   help="Action-noise scales s (std multiples; default 0 0.1 0.25 1)")
    p.add_argument("--obs-noise", type=float, nargs="*", default=[0.1],
                   help="Observation-noise scales with greedy actions (default 0.1)")
    p.add_argument("--seed", type=int, default=0, help="Episode i resets the env with seed + i")
    p.add_argument("--json", help="Write the figures to this JSON file")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    if any(s < 0 for s in args.action_noise + args.obs_noise):
        p.error("noise scales must be >= 0")
    return args


def play(env, modules, agent_module, config, *, episodes: int, seed: int, action_noise: float,
         obs_noise: float) -> Dict[str, Any]:
    """Episodes one after another; per episode its return, length and GRU-state trace."""
    import torch
    from ray.rllib.core.columns import Columns

    from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import to_env_actions

    rng = np.random.default_rng(seed)
    out = {"returns": [], "lengths": [], "h": [], "mean_abs_action": []}
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        states = {a: modules[m].get_initial_state()["h"] for a, m in agent_module.items()}
        total, length, trace, act_mag = 0.0, 0, [], []
        while True:
            actions, h_step = {}, []
            for agent, mid in agent_module.items():
                module = modules[mid]
                local = np.asarray(obs[agent]["obs"], dtype=np.float32)
                if obs_noise:
                    local = local + obs_noise * rng.standard_normal(local.shape).astype(np.float32)
                batch = {Columns.OBS: {"obs": torch.as_tensor(local)[None, None]},
                         Columns.STATE_IN: {"h": torch.as_tensor(states[agent])[None]}}
                with torch.no_grad():
                    fwd = module.forward_inference(batch)
                inputs = fwd[Columns.ACTION_DIST_INPUTS][0, 0].numpy()
                d = inputs.shape[-1] // 2
                mean, std = inputs[:d], np.exp(inputs[d:])
                action = mean + action_noise * std * rng.standard_normal(d)
                actions[agent] = to_env_actions(
                    action[None].astype(np.float32), module.action_space,
                    normalize_actions=getattr(config, "normalize_actions", True),
                    clip_actions=getattr(config, "clip_actions", False))[0]
                states[agent] = fwd[Columns.STATE_OUT]["h"][0].numpy()
                h_step.append(states[agent])
                act_mag.append(float(np.abs(mean).mean()))
            trace.append(np.concatenate(h_step))
            obs, rewards, terms, truncs, _ = env.step(actions)
            total += float(np.mean(list(rewards.values())))
            length += 1
            if terms.get("__all__") or truncs.get("__all__"):
                break
        out["returns"].append(total)
        out["lengths"].append(length)
        out["h"].append(np.stack(trace))
        out["mean_abs_action"].append(float(np.mean(act_mag)))
    return out


def state_figures(traces: List[np.ndarray], ref_mean: np.ndarray, ref_std: np.ndarray) -> Dict[str, float]:
    h = np.concatenate(traces)
    steps = np.concatenate([np.linalg.norm(np.diff(t, axis=0), axis=1) / np.sqrt(t.shape[1])
                            for t in traces if len(t) > 1] or [np.zeros(1)])
    z = np.abs(h - ref_mean) / np.maximum(ref_std, 1e-6)
    return {"mean_abs_h": float(np.abs(h).mean()), "saturated_share": float((np.abs(h) > 0.99).mean()),
            "mean_step_change": float(steps.mean()), "mean_z_vs_sampled": float(z.mean()),
            "late_step_change": float(np.mean([np.linalg.norm(np.diff(t[-50:], axis=0), axis=1).mean()
                                               / np.sqrt(t.shape[1]) for t in traces if len(t) > 51] or [np.nan]))}


def main(argv: Optional[List[str]] = None) -> int:
    args = parse_args(argv)
    from rllib_mappg.checkpoints import load_modules, read_checkpoint
    from rllib_mappg.envs import make_env

    path, _, config = read_checkpoint(args.checkpoint)
    modules = load_modules(path)
    env = make_env(config.env, dict(config.env_config or {}))
    agent_module = {a: config.policy_mapping_fn(a, None) for a in env.possible_agents}
    if not all(getattr(m, "_gru", None) is not None for m in modules.values()):
        print("note: an actor without a GRU; the state figures describe its placeholder state")
    settings = [("action", s) for s in args.action_noise] + [("obs", s) for s in args.obs_noise]
    if ("action", 1.0) not in settings:
        settings.append(("action", 1.0))  # the reference state distribution
    runs = {}
    for kind, s in settings:
        runs[(kind, s)] = play(env, modules, agent_module, config, episodes=args.episodes, seed=args.seed,
                               action_noise=s if kind == "action" else 0.0,
                               obs_noise=s if kind == "obs" else 0.0)
    ref = np.concatenate(runs[("action", 1.0)]["h"])
    ref_mean, ref_std = ref.mean(axis=0), ref.std(axis=0)
    rows = []
    print(f"{'noise':>14} | {'team return':>11} | {'lengths':>11} | {'|h|':>5} | {'sat.':>5} | "
          f"{'dh':>6} | {'dh late':>7} | {'z vs s=1':>8} | {'|mean a|':>8}")
    for (kind, s), run in runs.items():
        fig = state_figures(run["h"], ref_mean, ref_std)
        row = {"noise": kind, "scale": s, "returns": run["returns"], "lengths": run["lengths"],
               "team_return_mean": float(np.mean(run["returns"])),
               "mean_abs_action": float(np.mean(run["mean_abs_action"])), **fig}
        rows.append(row)
        print(f"{kind + ' x' + format(s, 'g'):>14} | {row['team_return_mean']:11.1f} | "
              f"{min(run['lengths']):>5}-{max(run['lengths']):<5} | {fig['mean_abs_h']:5.3f} | "
              f"{fig['saturated_share']:5.3f} | {fig['mean_step_change']:6.4f} | {fig['late_step_change']:7.4f} | "
              f"{fig['mean_z_vs_sampled']:8.2f} | {row['mean_abs_action']:8.3f}")
    env.close()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"checkpoint": str(path), "episodes": args.episodes, "seed": args.seed,
                       "settings": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
