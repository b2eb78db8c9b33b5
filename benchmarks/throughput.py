"""Sampling and training throughput of rllib_mappg on this machine, in one run.

For each env (Spread-3, Spread-8, each with mpe2 and with the numpy MPE, and
Walker2d 2x3), on the same cores and in one run:

(a) raw   - the env limit: the package's env adapter stepped with pre-drawn random
            actions (resets included), one env per process, one process per env
            runner, all at once; also reported: the same with each process stepping
            ``num_envs_per_env_runner`` envs round-robin, as a vectorised sampler
            does (the many envs' state no longer fits the caches);
(b) stock - RLlib's ``MultiAgentEnvRunner`` sampling with MAPPG's GRU actor;
(c) lean  - this package's ``LeanMultiAgentEnvRunner`` with the same actor (same
            weights);
(d) train - end-to-end MAPPG and MAPPO ``train()`` iterations at the tuned batch
            sizes (tuned_examples/mappg_spread.yaml, mappg_walker.yaml; Spread-8
            uses Spread-3's), with the package's default resources;
(e) maddpg - MADDPG ``train()`` iterations at its tuned sizes (maddpg_spread.yaml,
            maddpg_walker.yaml): env steps/s and gradient updates/s;
(f) numpy MPE - raw env steps/s on one core of the numpy MPE (64 sub-envs in one
            vector env, and its bare world arrays) beside mpe2 for Spread-3/6/8,
            Speaker-Listener and Reference. The "numpy MPE" envs of (a)-(e) are
            Spread with ``backend: numpy``, whose (a) steps the runner's vector env
            as the lean runner does;
(g) limit - MAPPG's policy and aux phases on Spread-3 (mappg_spread.yaml) through
            RLlib's Learner against the same losses and Adam steps as a plain torch
            loop on the same batch (benchmarks/phase_limit.py), with the learner's
            default thread count (torch_threads_per_learner "auto");

(b) and (c) use the package defaults: ``num_env_runners`` remote runners x
``num_envs_per_env_runner`` envs, ``num_cpus_per_env_runner`` each. (a), (b) and
(c) are interleaved over the repeats (medians reported); (d) alternates MAPPG and
MAPPO iterations and reports env steps per wall second over whole aux cycles
(``aux_interval`` iterations hold exactly one aux phase), the share of wall time in
sampling / policy phase / aux phase, and MAPPG's wall time over MAPPO's. Peak RSS is
reported per process (raw workers, runner actors, the driver that hosts the
learners).

Usage (from the repository root, in the package's virtualenv)::

    python benchmarks/throughput.py                 # full run, ~10-15 min on 2 cores
    python benchmarks/throughput.py --quick         # smoke run, < 2 min (numbers not meaningful)
    python benchmarks/throughput.py --envs spread3 walker --json out.json

It prints Markdown tables and writes all numbers as JSON (``--json``, default
``throughput.json`` in the current directory). Other load on the machine lowers
every figure; the ratios come from measurements interleaved in the same run, and
the load averages before and after are recorded.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import resource
import statistics
import sys
import time
from typing import Any, Dict, List

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAY_DEDUP_LOGS", "0")

import phase_limit  # noqa: E402  (benchmarks/, the script's own folder)
from throughput_envs import ENVS, VECTOR_MPE_SCENARIOS  # noqa: E402
from throughput_report import ceilings, limits_by_agents, publish, rerender  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Keys of the tuned YAML configs that the benchmark replaces: resources come from
# the package defaults, the env from ENVS.
_RESOURCE_KEYS = ("num_env_runners", "num_envs_per_env_runner", "num_cpus_per_env_runner",
                  "env_config", "env")


# ----------------------------------------------------------------------- helpers
def _median(xs: List[float]) -> float:
    return float(statistics.median(xs)) if xs else float("nan")


def _maxrss_mb() -> float:
    """Peak RSS of this process in MB: VmHWM (ru_maxrss would include the RSS of
    the parent a spawned process was forked from)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _loadavg() -> List[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def machine_info() -> Dict[str, Any]:
    info: Dict[str, Any] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
    }
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        info["cpu_model"] = names[0] if names else platform.processor()
    except OSError:
        info["cpu_model"] = platform.processor()
    try:
        with open("/proc/meminfo") as f:
            kb = int(next(ln for ln in f if ln.startswith("MemTotal")).split()[1])
        info["memory_gb"] = round(kb / 2**20, 1)
    except (OSError, StopIteration):
        pass
    import numpy
    import ray
    import torch

    info.update(ray=ray.__version__, torch=torch.__version__, numpy=numpy.__version__)
    return info


def tuned_training(name: str, key: str = "tuned") -> Dict[str, Any]:
    """The tuned example's config (minus resources and env) for env ``name``."""
    from rllib_mappg.experiment_files import load_experiment_file

    (experiment,) = load_experiment_file(os.path.join(REPO, ENVS[name][key])).values()
    return {k: v for k, v in experiment["config"].items() if k not in _RESOURCE_KEYS}


def make_config(name: str, *, mappo: bool = False, quick: bool = False, **overrides):
    from rllib_mappg import MAPPGConfig, MAPPOConfig

    spec = ENVS[name]
    cfg = (MAPPOConfig if mappo else MAPPGConfig)()
    cfg.update_from_dict(tuned_training(name))
    if mappo:
        cfg.use_aux_phase = False
    cfg.environment(spec["env"], env_config=dict(spec["env_config"]))
    if quick:
        # Smoke run: tiny batches, and (d) samples in the driver (no runner start-up).
        cfg.training(train_batch_size_per_learner=640, num_epochs=1, minibatch_size=None,
                     aux_interval=2, aux_epochs=1, aux_critic_epochs=1)
        cfg.env_runners(num_env_runners=0)
    cfg.update_from_dict(overrides)
    cfg.debugging(seed=0)
    return cfg


# ------------------------------------------------------------- (a) raw env rate
def _raw_worker(name: str, seconds: float, seed: int, num_envs: int, barrier, queue) -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
    from rllib_mappg.envs import make_env

    spec = ENVS[name]
    if spec["env_config"].get("backend") == "numpy":
        queue.put(_raw_vector_worker(spec, seconds, seed, num_envs, barrier))
        return
    envs = [make_env(spec["env"], spec["env_config"]) for _ in range(num_envs)]
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    spaces = envs[0].action_spaces
    agents = envs[0].possible_agents
    for i, a in enumerate(agents):
        spaces[a].seed(seed + i)
    # Random actions drawn in advance: sampling a Box space costs ~25 us per agent.
    actions = [{a: spaces[a].sample() for a in agents} for _ in range(1000)]
    n = 0

    def run(limit_steps=None, deadline=None):
        nonlocal n
        while True:
            for env in envs:  # round-robin over the envs, as a vectorised sampler
                _, _, te, tr, _ = env.step(actions[n % 1000])
                n += 1
                if te["__all__"] or tr["__all__"]:
                    env.reset()
            if limit_steps is not None and n >= limit_steps:
                return
            if deadline is not None and n % 64 < num_envs and time.perf_counter() >= deadline:
                return

    run(limit_steps=200)  # warm-up
    barrier.wait()
    n = 0
    t0 = time.perf_counter()
    run(deadline=t0 + seconds)
    elapsed = time.perf_counter() - t0
    queue.put({"steps": n, "seconds": elapsed, "rss_mb": _maxrss_mb()})


def _raw_vector_worker(spec, seconds: float, seed: int, num_envs: int, barrier) -> Dict[str, Any]:
    """(a) for the numpy MPE: its vector env of ``num_envs`` sub-envs, stepped with one
    ``step_envs`` call per step (as the lean runner steps it), resets included."""
    import numpy as np

    from rllib_mappg.envs.vector_mpe_env import VectorMPEEnv

    vec = VectorMPEEnv(spec["env_config"], num_envs)
    vec.reset(seed=[seed + i for i in range(num_envs)])
    agents = vec.envs[0].possible_agents
    rng = np.random.default_rng(seed)
    n_act = {a: vec.envs[0].action_spaces[a].n for a in agents}
    actions = [{a: int(rng.integers(n_act[a])) for a in agents} for _ in range(1000)]
    done = [False] * num_envs
    n = 0

    def run(limit_steps=None, deadline=None):
        nonlocal n
        while True:
            requests = [None if done[i] else actions[(n + i) % 1000] for i in range(num_envs)]
            results = vec.step_envs(requests)
            for i, res in enumerate(results):
                if requests[i] is None:
                    done[i] = False
                    continue
                n += 1
                done[i] = res[2]["__all__"] or res[3]["__all__"]
            if limit_steps is not None and n >= limit_steps:
                return
            if deadline is not None and time.perf_counter() >= deadline:
                return

    run(limit_steps=200)
    barrier.wait()
    n = 0
    t0 = time.perf_counter()
    run(deadline=t0 + seconds)
    return {"steps": n, "seconds": time.perf_counter() - t0, "rss_mb": _maxrss_mb()}


def measure_raw(name: str, seconds: float, procs: int, seed: int, num_envs: int = 1) -> Dict[str, Any]:
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(procs)
    queue = ctx.Queue()
    workers = [ctx.Process(target=_raw_worker,
                           args=(name, seconds, seed + 1000 * i, num_envs, barrier, queue))
               for i in range(procs)]
    for w in workers:
        w.start()
    results = [queue.get(timeout=600) for _ in workers]
    for w in workers:
        w.join(timeout=60)
    rate = sum(r["steps"] / r["seconds"] for r in results)
    return {"steps_per_s": rate, "per_process": results}


# ----------------------------------------------------- (b), (c) runner sampling
class Sampler:
    """Remote env runners of one class, as the algorithm's EnvRunnerGroup makes them."""

    def __init__(self, runner_cls, cfg) -> None:
        import ray

        self.cfg = cfg
        n = max(1, int(cfg.num_env_runners))
        remote_cls = ray.remote(num_cpus=cfg.num_cpus_per_env_runner)(runner_cls)
        self.actors = [remote_cls.remote(config=cfg, worker_index=i + 1, num_workers=n)
                       for i in range(n)]
        ray.get([a.assert_healthy.remote() for a in self.actors])

    def set_module_state(self, state) -> None:
        import ray

        ray.get([a.set_state.remote(state) for a in self.actors])

    def module_state(self):
        import ray

        from ray.rllib.core import COMPONENT_RL_MODULE

        return ray.get(self.actors[0].get_state.remote(components=COMPONENT_RL_MODULE))

    def sample(self, steps_per_runner: int, calls: int) -> Dict[str, Any]:
        """``calls`` sample() calls of ``steps_per_runner`` env steps on every runner
        at once; env steps per wall second (episodes stay in the runners)."""
        import ray

        def run(runner, n=steps_per_runner, k=calls):
            total = 0
            for _ in range(k):
                total += sum(len(e) for e in runner.sample(num_timesteps=n, explore=True))
            return total

        t0 = time.perf_counter()
        steps = ray.get([a.apply.remote(run) for a in self.actors])
        wall = time.perf_counter() - t0
        return {"steps_per_s": sum(steps) / wall, "steps": sum(steps), "seconds": wall}

    def info(self) -> Dict[str, Any]:
        import ray

        def facts(runner):
            import torch as _t

            return {"rss_mb": _maxrss_mb(), "torch_threads": _t.get_num_threads(),
                    "num_envs": runner.num_envs}

        return {"runners": ray.get([a.apply.remote(facts) for a in self.actors])}

    def stop(self) -> None:
        import ray

        for a in self.actors:
            try:
                ray.get(a.stop.remote(), timeout=30)
            except Exception:
                pass
            ray.kill(a)


def measure_sampling(name: str, args) -> Dict[str, Any]:
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    from rllib_mappg.env_runners import LeanMultiAgentEnvRunner

    cfg = make_config(name)
    cfg.validate()
    procs = max(1, int(cfg.num_env_runners))
    steps = args.sample_steps
    lean = Sampler(LeanMultiAgentEnvRunner, cfg)
    stock = Sampler(MultiAgentEnvRunner, cfg)
    try:
        # Same actor weights everywhere (episode lengths depend on the policy).
        state = lean.module_state()
        lean.set_module_state(state)
        stock.set_module_state(state)
        # Warm-up: first resets, torch init.
        lean.sample(max(16, steps // 8), 1)
        stock.sample(max(16, steps // 8), 1)
        runs: Dict[str, List[Dict[str, Any]]] = {"raw": [], "raw_vec": [], "stock": [], "lean": []}
        order = ["raw", "stock", "lean", "raw_vec"]
        num_envs = int(cfg.num_envs_per_env_runner)
        for rep in range(args.repeats):
            for which in order[rep % 4:] + order[:rep % 4]:
                if which == "raw":
                    runs["raw"].append(measure_raw(name, args.raw_seconds, procs, seed=rep))
                elif which == "raw_vec":
                    runs["raw_vec"].append(
                        measure_raw(name, args.raw_seconds, procs, seed=rep, num_envs=num_envs))
                elif which == "stock":
                    runs["stock"].append(stock.sample(steps, args.sample_calls))
                else:
                    runs["lean"].append(lean.sample(steps, args.sample_calls))
            print(f"  [{name}] repeat {rep + 1}/{args.repeats}: " + ", ".join(
                f"{k} {runs[k][-1]['steps_per_s']:.0f}/s" for k in order), flush=True)
        out = {k: {"steps_per_s": _median([r["steps_per_s"] for r in v]),
                   "repeats": [round(r["steps_per_s"], 1) for r in v]} for k, v in runs.items()}
        for k in ("raw", "raw_vec"):
            out[k]["rss_mb"] = max(p["rss_mb"] for r in runs[k] for p in r["per_process"])
        out["stock"].update(stock.info())
        out["lean"].update(lean.info())
        out["num_env_runners"] = procs
        out["num_envs_per_env_runner"] = int(cfg.num_envs_per_env_runner)
        out["steps_per_runner_per_call"] = steps
        return out
    finally:
        lean.stop()
        stock.stop()


# ------------------------------------------------------------- (d) end to end
def measure_training(name: str, args) -> Dict[str, Any]:
    algos = {}
    try:
        for kind in ("mappg", "mappo"):
            cfg = make_config(name, mappo=(kind == "mappo"), quick=args.quick)
            algos[kind] = cfg.build_algo()
        k_aux = int(algos["mappg"].config.aux_interval)
        batch = int(algos["mappg"].config.total_train_batch_size)
        iters = {kind: [] for kind in algos}
        for kind, algo in algos.items():  # warm-up iteration
            algo.train()
        n = k_aux * args.cycles
        for i in range(n):
            kinds = list(algos) if i % 2 == 0 else list(algos)[::-1]
            for kind in kinds:
                algo = algos[kind]
                before = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"), default=0)
                t0 = time.perf_counter()
                result = algo.train()
                wall = time.perf_counter() - t0
                m = result["mappg"]
                iters[kind].append({
                    "wall_s": wall,
                    "env_steps": float(result["env_runners"]["num_env_steps_sampled_lifetime"] - before),
                    "sample_s": m["sample_time_s"],
                    "policy_s": m["policy_phase_time_s"],
                    "aux_s": m["aux_phase_time_s"],
                    "sync_s": m["sync_weights_time_s"],
                    "aux_ran": m["aux_phase_ran"],
                })
            print(f"  [{name}] train iteration {i + 1}/{n}: " + ", ".join(
                f"{k} {iters[k][-1]['wall_s']:.2f}s" for k in algos), flush=True)
        out: Dict[str, Any] = {"aux_interval": k_aux, "train_batch": batch,
                               "cycles": args.cycles}
        for kind, rows in iters.items():
            cycles = [rows[c * k_aux:(c + 1) * k_aux] for c in range(args.cycles)]
            rates = [sum(r["env_steps"] for r in c) / sum(r["wall_s"] for r in c) for c in cycles]
            wall = sum(r["wall_s"] for r in rows)
            out[kind] = {
                "steps_per_s": _median(rates),
                "cycle_steps_per_s": [round(x, 1) for x in rates],
                "wall_s_per_iter": wall / len(rows),
                "share_sampling": sum(r["sample_s"] for r in rows) / wall,
                "share_policy": sum(r["policy_s"] for r in rows) / wall,
                "share_aux": sum(r["aux_s"] for r in rows) / wall,
                "share_other": 1.0 - sum(r["sample_s"] + r["policy_s"] + r["aux_s"] for r in rows) / wall,
                "aux_phases": int(sum(r["aux_ran"] for r in rows)),
                "median_sample_s": _median([r["sample_s"] for r in rows]),
                "median_policy_s": _median([r["policy_s"] for r in rows]),
                "median_aux_s": _median([r["aux_s"] for r in rows if r["aux_ran"]]),
                "runner_rss_mb": algos[kind].env_runner_group.foreach_env_runner(
                    lambda er: _maxrss_mb(), local_env_runner=False) or [float("nan")],
            }
        out["mappg_over_mappo_wall"] = out["mappg"]["wall_s_per_iter"] / out["mappo"]["wall_s_per_iter"]
        return out
    finally:
        for algo in algos.values():
            algo.stop()


def measure_maddpg(name: str, args) -> Dict[str, Any]:
    """(e) MADDPG ``train()`` iterations at the tuned sizes, after the warm-up."""
    from rllib_mappg import MADDPGConfig

    spec = ENVS[name]
    cfg = MADDPGConfig().update_from_dict(tuned_training(name, "tuned_maddpg"))
    cfg.environment(spec["env"], env_config=dict(spec["env_config"]))
    if spec["env"] == "mpe":
        cfg.env_config["agent_id_in_obs"] = True
    cfg.training(learning_starts=0)
    if args.quick:
        cfg.training(env_steps_per_iteration=200, updates_per_iteration=4)
        cfg.env_runners(num_env_runners=0)
    cfg.debugging(seed=0)
    algo = cfg.build_algo()
    try:
        algo.train()  # warm-up (runner start, first buffer rows)
        rows = []
        for i in range(2 if args.quick else 4 * args.cycles):
            t0 = time.perf_counter()
            m = algo.train()["maddpg"]
            rows.append({"wall_s": time.perf_counter() - t0, **m})
            print(f"  [{name}] MADDPG iteration {i + 1}: {rows[-1]['wall_s']:.2f}s", flush=True)
        wall = sum(r["wall_s"] for r in rows)
        steps = cfg.env_steps_per_iteration * len(rows)
        updates = sum(r["updates"] for r in rows)
        return {
            "env_steps_per_iteration": cfg.env_steps_per_iteration,
            "updates_per_iteration": cfg.updates_per_iteration,
            "batch": cfg.train_batch_size_per_learner,
            "steps_per_s": steps / wall,
            "updates_per_s": updates / sum(r["update_time_s"] for r in rows),
            "share_sampling": sum(r["sample_time_s"] for r in rows) / wall,
            "share_updates": sum(r["update_time_s"] for r in rows) / wall,
        }
    finally:
        algo.stop()


# ------------------------------------------------------- (f) numpy MPE on one core
def measure_vector_mpe(args, num_envs: int = 64) -> Dict[str, Any]:
    """(f) raw env steps/s on one core (this process): the mpe2-backed ``mpe`` env
    stepped one env at a time, against the numpy MPE's vector env of ``num_envs``
    sub-envs (one ``step_envs`` call per step, full adapter outputs) and its bare
    world arrays; interleaved repeats, medians, random actions, resets included."""
    import numpy as np

    from rllib_mappg.envs import MPEEnv
    from rllib_mappg.envs.vector_mpe_env import VectorMPEEnv

    seconds = 0.5 if args.quick else 3.0

    def mpe2_rate(cfg, rng):
        env = MPEEnv({**cfg, "backend": "mpe2"})
        env.reset(seed=0)
        acts = [{a: int(rng.integers(env.action_spaces[a].n)) for a in env.possible_agents}
                for _ in range(100)]
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            _, _, te, tr, _ = env.step(acts[n % 100])
            n += 1
            if tr["__all__"] or te["__all__"]:
                env.reset()
        return n / (time.perf_counter() - t0)

    def vector_rate(cfg, rng, world_only):
        vec = VectorMPEEnv({**cfg, "backend": "numpy"}, num_envs)
        vec.reset(seed=list(range(num_envs)))
        env0 = vec.envs[0]
        acts = [{a: int(rng.integers(env0.action_spaces[a].n)) for a in env0.possible_agents}
                for _ in range(num_envs)]
        world, idx = vec.world, np.arange(num_envs)
        arr = np.array([[d[a] for a in env0.possible_agents] for d in acts])
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(env0.episode_limit):
                if world_only:
                    world.step(idx, arr)
                    world.observations(idx)
                else:
                    vec.step_envs(acts)
                n += num_envs
            if world_only:
                world.reset(idx)
            else:
                vec.step_envs([None] * num_envs)
        return n / (time.perf_counter() - t0)

    out: Dict[str, Any] = {"num_envs": num_envs, "seconds_per_measurement": seconds}
    for label, cfg in VECTOR_MPE_SCENARIOS.items():
        runs: Dict[str, List[float]] = {"mpe2": [], "vector_env": [], "world": []}
        for rep in range(args.repeats):
            rng = np.random.default_rng(rep)
            runs["mpe2"].append(mpe2_rate(cfg, rng))
            runs["vector_env"].append(vector_rate(cfg, rng, world_only=False))
            runs["world"].append(vector_rate(cfg, rng, world_only=True))
        row = {k: _median(v) for k, v in runs.items()}
        row["repeats"] = {k: [round(x) for x in v] for k, v in runs.items()}
        out[label] = row
        print(f"  [numpy MPE] {label}: mpe2 {row['mpe2']:.0f}/s, vector env {row['vector_env']:.0f}/s "
              f"({row['vector_env'] / row['mpe2']:.1f}x), world {row['world']:.0f}/s", flush=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", choices=sorted(ENVS), default=None,
                   help="envs to run (default: all; --quick: spread3)")
    p.add_argument("--quick", action="store_true", help="tiny smoke run (< 2 minutes)")
    p.add_argument("--from-json", default=None, metavar="RUN.json",
                   help="measure nothing: recompute the ceilings (h) and print the tables of a "
                        "saved run, writing them back into that file")
    p.add_argument("--repeats", type=int, default=None, help="interleaved repeats of (a)-(c) (3)")
    p.add_argument("--raw-seconds", type=float, default=None, help="seconds per raw measurement (5)")
    p.add_argument("--sample-steps", type=int, default=None,
                   help="env steps per runner per sample() call (default: train batch / runners)")
    p.add_argument("--sample-calls", type=int, default=None, help="sample() calls per measurement (2)")
    p.add_argument("--cycles", type=int, default=None, help="aux cycles of training measured (2)")
    p.add_argument("--skip-training", action="store_true", help="only (a)-(c) (and (f))")
    p.add_argument("--skip-vector-mpe", action="store_true", help="leave out (f)")
    p.add_argument("--skip-limit", action="store_true", help="leave out (g)")
    p.add_argument("--limit-agents", type=int, nargs="+", default=None,
                   help="Spread sizes N that (g) times (3 6 8; --quick: 3)")
    p.add_argument("--json", default="throughput.json", help="output file (throughput.json)")
    args = p.parse_args(argv)
    if args.from_json:
        return rerender(args.from_json)
    q = args.quick
    args.envs = args.envs or (["spread3"] if q else ["spread3", "spread8", "spread3_numpy",
                                                     "spread6_numpy", "spread8_numpy", "walker"])
    args.limit_agents = args.limit_agents or ([3] if q else [3, 6, 8])
    args.repeats = args.repeats or (1 if q else 3)
    args.raw_seconds = args.raw_seconds or (1.0 if q else 5.0)
    args.sample_calls = args.sample_calls or (1 if q else 2)
    args.cycles = args.cycles or (1 if q else 2)

    sys.path.insert(0, REPO)
    import ray

    from rllib_mappg import MAPPGConfig  # registers the envs

    defaults = MAPPGConfig()
    if args.sample_steps is None:
        args.sample_steps = 200 if q else max(
            64, int(defaults.train_batch_size_per_learner) // max(1, int(defaults.num_env_runners)))
    t_start = time.perf_counter()
    results: Dict[str, Any] = {
        "machine": machine_info(),
        "args": vars(args),
        "defaults": {k: getattr(defaults, k) for k in (
            "num_env_runners", "num_envs_per_env_runner", "num_cpus_per_env_runner",
            "torch_threads_per_learner")},
        "loadavg_before": _loadavg(),
        "envs": {},
    }
    from rllib_mappg.multi_agent_config import learner_torch_threads

    results["defaults"]["learner_threads"] = learner_torch_threads(defaults)
    # A fresh local instance, also when a cluster runs on this machine.
    ray.init(address="local", num_cpus=os.cpu_count() or 2, include_dashboard=False,
             log_to_driver=False, ignore_reinit_error=True)
    try:
        if not args.skip_vector_mpe:
            print("== numpy MPE, one core", flush=True)
            results["vector_mpe"] = measure_vector_mpe(args)
        for name in args.envs:
            print(f"== {ENVS[name]['label']}", flush=True)
            entry: Dict[str, Any] = {}
            entry["sampling"] = measure_sampling(name, args)
            if not args.skip_training:
                entry["training"] = measure_training(name, args)
                entry["maddpg"] = measure_maddpg(name, args)
            s, t = entry["sampling"], entry.get("training")
            a = s["raw"]["steps_per_s"]
            entry["ratios"] = {
                "lean_over_raw": s["lean"]["steps_per_s"] / a,
                "lean_over_raw_round_robin": s["lean"]["steps_per_s"] / s["raw_vec"]["steps_per_s"],
                "lean_over_stock": s["lean"]["steps_per_s"] / s["stock"]["steps_per_s"],
            }
            if t:
                entry["ratios"].update({
                    "mappg_train_over_raw": t["mappg"]["steps_per_s"] / a,
                    "mappo_train_over_raw": t["mappo"]["steps_per_s"] / a,
                    "mappg_over_mappo_wall": t["mappg_over_mappo_wall"],
                })
            results["envs"][name] = entry
        if not args.skip_limit:
            threads = results["defaults"]["learner_threads"] or 1
            print(f"== (g) phase limit, {threads} learner thread(s)", flush=True)
            results["phase_limit"] = {"runs": [
                phase_limit.measure(quick=q, repeats=1 if q else 3, threads=threads, n_agents=n)
                for n in args.limit_agents]}
            results["ceilings"] = ceilings(results["envs"], limits_by_agents(results))
    finally:
        ray.shutdown()
    results["driver_rss_mb"] = _maxrss_mb()
    results["loadavg_after"] = _loadavg()
    results["seconds"] = time.perf_counter() - t_start
    print()
    publish(results, args.json)
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
