"""MAPPG's policy and aux phases through RLlib's Learner against a plain torch loop.

Both sides run the same modules, the same losses and the same number of Adam steps on
the same data, on one core, in the same process:

- policy phase, RLlib: ``LearnerGroup.update`` on one iteration's episodes
  (Spread-3, ``mappg_spread.yaml``: 3200 env steps, 10 epochs, one minibatch) - the
  learner connector pipeline (GAE from the critic included), batch conversion,
  minibatch iterator, metrics, ``compute_gradients``/``apply_gradients``;
- policy phase, plain torch ("limit"): the learner connector's output batch, taken
  from RLlib's first epoch, then per epoch ``forward_train`` of every actor, the
  package's loss (``compute_losses``), one backward, a global-norm clip per module and
  ``torch.optim.Adam.step``. The GAE pass is not in the limit: it is reported on its
  own (the learner connector timed alone);
- aux phase, RLlib path: ``MAPPGTorchLearner.run_aux_phase`` on ``aux_interval``
  buffered iterations;
- aux phase, plain torch: the same buffered data, the same m epochs x minibatches of
  the actor's aux loss (``aux_policy_loss``) and the critic's extra epochs
  (``critic_error_sum``), stepped with plain Adam.

With ``--threads 2`` the RLlib path runs the learner's default thread shards
(``learner_thread_shards: auto``) and the plain loop is timed both in one pass on two
intra-op threads and in two thread shards; the limit is the faster of the two.
``--agents 3 6 8`` repeats everything for Spread-6 and Spread-8 (numpy MPE, the same
tuned settings with N changed) and prints the scaling table.

Usage (repository root, package virtualenv, quiet cores)::

    python benchmarks/phase_limit.py --threads 2 --agents 3 6 8 --json phase_limit.json
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time
from typing import Any, Dict, List

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench_common import tuned_mappg_config, write_json  # noqa: E402


def build(quick: bool, threads: int = 1, n_agents: int = 3, shards="auto"):
    config = tuned_mappg_config("mappg_spread.yaml")
    config.environment(env_config={**config.env_config, "N": int(n_agents), "backend": "numpy"})
    # "auto": the learner's default sharding for this thread count.
    config.training(torch_threads_per_learner=threads, learner_thread_shards=shards)
    config.env_runners(num_env_runners=0, num_envs_per_env_runner=64 if not quick else 4)
    if quick:
        config.training(train_batch_size_per_learner=200, num_epochs=2)
    config.debugging(seed=0)
    return config.build_algo()


def plain_policy_phase(learner, batch: Dict[str, Any], num_epochs: int, optims) -> float:
    import torch

    from rllib_mappg.names import CRITIC_MODULE_ID

    cfg = learner.config
    actor_ids = [mid for mid in batch if mid != CRITIC_MODULE_ID]
    t0 = time.perf_counter()
    for _ in range(num_epochs):
        fwd_out = {mid: learner.module[mid].unwrapped().forward_train(batch[mid])
                   for mid in actor_ids}
        losses = learner.compute_losses(fwd_out=fwd_out, batch=batch)
        for optim in optims.values():
            optim.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        for mid, optim in optims.items():
            params = [p for g in optim.param_groups for p in g["params"]]
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            optim.step()
    return time.perf_counter() - t0


def plain_sharded_policy_phase(learner, batch: Dict[str, Any], num_epochs: int, optims,
                               pool) -> float:
    """plain_policy_phase with each epoch's forward and backward passes split over the
    thread shards of ``pool`` (rllib_mappg/torch/thread_shards.py), gradients summed."""
    import torch

    from rllib_mappg.names import CRITIC_MODULE_ID

    cfg = learner.config
    actor_ids = [mid for mid in batch if mid != CRITIC_MODULE_ID]
    shards = pool.split(batch)
    params = {mid: [p for g in optim.param_groups for p in g["params"]]
              for mid, optim in optims.items()}
    flat = [p for ps in params.values() for p in ps]

    def shard_loss(shard, counts):
        fwd = {mid: learner.module[mid].unwrapped().forward_train(shard[mid]) for mid in actor_ids}
        losses, _ = learner._policy_phase_terms(fwd, shard, counts)
        return {"loss": sum(losses.values())}

    t0 = time.perf_counter()
    for _ in range(num_epochs):
        learner._update_value_norm(batch, actor_ids)
        counts = learner._loss_counts(batch, actor_ids)
        grads, _ = pool.gradients(shards, lambda sh: shard_loss(sh, counts), flat)
        for p, g in zip(flat, grads):
            p.grad = g
        for mid, optim in optims.items():
            torch.nn.utils.clip_grad_norm_(params[mid], cfg.grad_clip)
            optim.step()
    return time.perf_counter() - t0


def plain_aux_phase(learner, buffer, optims, kl_coeff: float) -> float:
    import torch
    import tree

    from ray.rllib.core.columns import Columns

    from rllib_mappg.names import CRITIC_MODULE_ID
    from rllib_mappg.algorithms.mappg.torch.aux_phase import aux_policy_loss
    from rllib_mappg.algorithms.mappg.torch.losses import critic_error_sum

    cfg = learner.config
    critic = learner.module[CRITIC_MODULE_ID].unwrapped()
    t0 = time.perf_counter()
    data = {mid: tree.map_structure(lambda *xs: torch.cat([torch.as_tensor(x) for x in xs]),
                                    *chunks) for mid, chunks in buffer.items()}
    num = max(len(chunks) for chunks in buffer.values())  # one iteration per minibatch
    actors = {mid: learner.module[mid].unwrapped() for mid in data}
    with torch.no_grad():
        old = {mid: actors[mid].forward_train(d)[Columns.ACTION_DIST_INPUTS]
               for mid, d in data.items()}
    take = lambda d, idx: tree.map_structure(lambda x: x[idx], d)  # noqa: E731
    for _ in range(int(cfg.aux_epochs)):
        splits = {mid: torch.randperm(d[Columns.LOSS_MASK].shape[0]).tensor_split(num)
                  for mid, d in data.items()}
        for j in range(num):
            loss = sum(aux_policy_loss(actors[mid], take(d, splits[mid][j]),
                                       old[mid][splits[mid][j]], critic.value_norm,
                                       kl_coeff=kl_coeff, aux_kl=cfg.aux_kl)[0]
                       for mid, d in data.items())
            for mid in data:
                optims[mid].zero_grad(set_to_none=True)
            loss.backward()
            for mid in data:
                torch.nn.utils.clip_grad_norm_(actors[mid].parameters(), cfg.grad_clip)
                optims[mid].step()
    for _ in range(int(cfg.aux_critic_epochs)):
        splits = {mid: torch.randperm(d[Columns.LOSS_MASK].shape[0]).tensor_split(num)
                  for mid, d in data.items()}
        for j in range(num):
            sums = [critic_error_sum(critic, take(d, splits[mid][j]), use_huber=cfg.use_huber,
                                     huber_delta=cfg.huber_delta) for mid, d in data.items()]
            loss = sum(s for s, _ in sums) / sum(c for _, c in sums).clamp(min=1.0)
            optims[CRITIC_MODULE_ID].zero_grad(set_to_none=True)
            (cfg.vf_loss_coeff * loss).backward()
            torch.nn.utils.clip_grad_norm_(critic.parameters(), cfg.grad_clip)
            optims[CRITIC_MODULE_ID].step()
    return time.perf_counter() - t0


def measure(quick: bool = False, repeats: int = 3, threads: int = 1,
            n_agents: int = 3, shards="auto") -> Dict[str, Any]:
    """Times both phases through RLlib and as plain torch loops (Ray must be running)."""
    import torch

    from rllib_mappg.torch.thread_shards import ThreadShards

    algo = build(quick, threads, n_agents, shards)
    learner = algo.learner_group._learner  # the local learner (num_learners=0)
    cfg = algo.config
    captured: List[Dict[str, Any]] = []
    rllib_update = learner._possibly_compiled_update

    # The first minibatch RLlib updates on (the learner connector's output as
    # tensors), in one pass or in thread shards alike.
    def capturing(batch, **kwargs):
        if not captured:
            captured.append(batch)
        return rllib_update(batch, **kwargs)

    learner._possibly_compiled_update = capturing
    optims = {mid: torch.optim.Adam(learner.module[mid].unwrapped().parameters(), lr=cfg.lr,
                                    eps=cfg.adam_eps) for mid in learner.module.keys()}
    rows: Dict[str, List[float]] = {"policy_rllib": [], "policy_plain": [], "connector": [],
                                    "aux_rllib": [], "aux_plain": []}
    pool = ThreadShards(threads) if threads > 1 else None
    if pool is not None:
        rows["policy_plain_shards"] = []
    try:
        for cycle in range(repeats + 1):  # the first cycle warms up
            for _ in range(cfg.aux_interval):
                episodes = algo.env_runner.sample(num_timesteps=cfg.train_batch_size_per_learner)
                captured.clear()
                # The copies (the connector changes the episodes it is given) are made
                # outside the timed spans: training hands the runner's episodes over as
                # they are.
                update_copy, connector_copy = copy.deepcopy(episodes), copy.deepcopy(episodes)
                t0 = time.perf_counter()
                algo.learner_group.update(episodes=update_copy, num_epochs=cfg.num_epochs,
                                          minibatch_size=cfg.minibatch_size)
                policy_rllib = time.perf_counter() - t0
                t0 = time.perf_counter()
                learner._learner_connector(rl_module=learner.module, batch={},
                                           episodes=connector_copy, shared_data={}, metrics=None)
                connector = time.perf_counter() - t0
                batch = {mid: captured[0][mid] for mid in captured[0]}
                policy_plain = plain_policy_phase(learner, batch, cfg.num_epochs, optims)
                if pool is not None and pool.split(batch) is not None:
                    sharded = plain_sharded_policy_phase(learner, batch, cfg.num_epochs, optims, pool)
                    if cycle:
                        rows["policy_plain_shards"].append(sharded)
                if cycle:
                    rows["policy_rllib"].append(policy_rllib)
                    rows["policy_plain"].append(policy_plain)
                    rows["connector"].append(connector)
            buffer = learner.aux_buffer_state()
            t0 = time.perf_counter()
            learner.run_aux_phase(kl_coeff=1.0)
            aux_rllib = time.perf_counter() - t0
            aux_plain = plain_aux_phase(learner, buffer, optims, kl_coeff=1.0)
            if cycle:
                rows["aux_rllib"].append(aux_rllib)
                rows["aux_plain"].append(aux_plain)
    finally:
        algo.stop()
        if pool is not None:
            pool.shutdown()
    return {"quick": quick, "repeats": repeats, "threads": threads, "n_agents": n_agents,
            "thread_shards": learner._thread_shards.num_shards if learner._thread_shards else 1,
            "train_batch": cfg.train_batch_size_per_learner, "num_epochs": cfg.num_epochs,
            "aux_interval": cfg.aux_interval, "aux_epochs": cfg.aux_epochs,
            "aux_critic_epochs": cfg.aux_critic_epochs, "seconds": rows,
            "medians": {k: statistics.median(v) for k, v in rows.items() if v}}


def policy_limit(result: Dict[str, Any]) -> float:
    """The plain-torch policy phase: the faster of one pass and thread shards."""
    med = result["medians"]
    return min(med["policy_plain"], med.get("policy_plain_shards", float("inf")))


def table(result: Dict[str, Any]) -> str:
    """Markdown: each phase through RLlib against its plain-torch limit."""
    med = result["medians"]
    limit = policy_limit(result)
    less = med["policy_rllib"] - med["connector"]
    lines = [
        f"MAPPG Spread-{result.get('n_agents', 3)} ({result['train_batch']} env steps x "
        f"{result['num_epochs']} epochs per policy phase; aux phase on "
        f"{result['aux_interval']} iterations), medians of {result['repeats']} cycles, "
        f"{result['threads']} learner thread(s), {result.get('thread_shards', 1)} thread "
        f"shard(s) through RLlib",
        "",
        "| phase | through RLlib (s) | plain torch limit (s) | ratio |",
        "|---|---:|---:|---:|",
        f"| policy phase | {med['policy_rllib']:.3f} | {limit:.3f} | "
        f"{med['policy_rllib'] / limit:.2f}x |",
        f"| policy phase less the learner connector (GAE) | {less:.3f} | "
        f"{limit:.3f} | {less / limit:.2f}x |",
        f"| aux phase | {med['aux_rllib']:.3f} | {med['aux_plain']:.3f} | "
        f"{med['aux_rllib'] / med['aux_plain']:.2f}x |",
        "",
        f"learner connector alone (episodes to the padded batch, GAE with the recurrent "
        f"critic): {med['connector']:.3f} s; plain-torch policy phase in one pass on "
        f"{result['threads']} intra-op thread(s): {med['policy_plain']:.3f} s",
    ]
    if "policy_plain_shards" in med:
        lines[-1] += f", in {result['threads']} thread shards: {med['policy_plain_shards']:.3f} s"
    return "\n".join(lines)


def scaling_table(results: List[Dict[str, Any]]) -> str:
    """Markdown: learner seconds per 1,000 agent steps per epoch, by number of agents.

    Agent steps: env steps x agents (the shared actor's rows, padding excluded). Policy
    phase: one epoch = one pass over the iteration's batch. Aux phase: one epoch = one
    pass of the actors' aux loss plus one of the critic's extra epochs over the
    ``aux_interval`` buffered iterations.
    """
    lines = ["| agents | policy, RLlib | policy, plain limit | aux, RLlib | aux, plain | "
             "connector (GAE) per 1,000 agent steps |",
             "|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        med = r["medians"]
        k_steps = r["train_batch"] * r["n_agents"] / 1000.0
        epochs = max(1, max(r["aux_epochs"], r["aux_critic_epochs"]))
        aux_k = k_steps * r["aux_interval"] * epochs
        lines.append(
            f"| {r['n_agents']} | {med['policy_rllib'] / (k_steps * r['num_epochs']):.4f} | "
            f"{policy_limit(r) / (k_steps * r['num_epochs']):.4f} | "
            f"{med['aux_rllib'] / aux_k:.4f} | {med['aux_plain'] / aux_k:.4f} | "
            f"{med['connector'] / k_steps:.4f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="aux cycles timed (3)")
    parser.add_argument("--quick", action="store_true", help="tiny batch (numbers not meaningful)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the learner (1)")
    parser.add_argument("--agents", type=int, nargs="+", default=[3],
                        help="Spread sizes N to measure (3), e.g. --agents 3 6 8")
    parser.add_argument("--shards", default="auto",
                        help="learner_thread_shards of the RLlib path (auto)")
    parser.add_argument("--json", default="phase_limit.json", help="output file")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()

    import ray

    # A fresh local instance, also when a cluster runs on this machine.
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        shards = args.shards if args.shards == "auto" else int(args.shards)
        results = [measure(args.quick, args.repeats, args.threads, n, shards) for n in args.agents]
    finally:
        ray.shutdown()
    for result in results:
        print(table(result) + "\n")
    print("Learner seconds per 1,000 agent steps per epoch\n\n" + scaling_table(results))
    write_json(args.json, {"runs": results}, load_before=load_before)


if __name__ == "__main__":
    main()
