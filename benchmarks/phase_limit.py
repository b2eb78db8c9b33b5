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

Usage (repository root, package virtualenv, quiet cores)::

    python benchmarks/phase_limit.py --json results/throughput/phase_limit.json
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


def build(quick: bool, threads: int = 1):
    config = tuned_mappg_config("mappg_spread.yaml")
    config.training(torch_threads_per_learner=threads)
    config.env_runners(num_env_runners=0, num_envs_per_env_runner=64 if not quick else 4)
    if quick:
        config.training(train_batch_size_per_learner=200, num_epochs=2)
    config.debugging(seed=0)
    return config.build_algo()


def plain_policy_phase(learner, batch: Dict[str, Any], num_epochs: int, optims) -> float:
    import torch

    from rllib_mappg.mappg import CRITIC_MODULE_ID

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


def plain_aux_phase(learner, buffer, optims, kl_coeff: float) -> float:
    import torch
    import tree

    from ray.rllib.core.columns import Columns

    from rllib_mappg.mappg import CRITIC_MODULE_ID
    from rllib_mappg.torch.mappg_torch_learner import aux_policy_loss, critic_error_sum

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


def measure(quick: bool = False, repeats: int = 3, threads: int = 1) -> Dict[str, Any]:
    """Times both phases through RLlib and as plain torch loops (Ray must be running)."""
    import torch

    algo = build(quick, threads)
    learner = algo.learner_group._learner  # the local learner (num_learners=0)
    cfg = algo.config
    captured: List[Dict[str, Any]] = []
    rllib_compute_losses = learner.compute_losses

    def capturing(*, fwd_out, batch):
        if not captured:
            captured.append(batch)
        return rllib_compute_losses(fwd_out=fwd_out, batch=batch)

    learner.compute_losses = capturing
    optims = {mid: torch.optim.Adam(learner.module[mid].unwrapped().parameters(), lr=cfg.lr,
                                    eps=cfg.adam_eps) for mid in learner.module.keys()}
    rows: Dict[str, List[float]] = {"policy_rllib": [], "policy_plain": [], "connector": [],
                                    "aux_rllib": [], "aux_plain": []}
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
    return {"quick": quick, "repeats": repeats, "threads": threads,
            "train_batch": cfg.train_batch_size_per_learner, "num_epochs": cfg.num_epochs,
            "aux_interval": cfg.aux_interval, "seconds": rows,
            "medians": {k: statistics.median(v) for k, v in rows.items()}}


def table(result: Dict[str, Any]) -> str:
    """Markdown: each phase through RLlib against its plain-torch limit."""
    med = result["medians"]
    less = med["policy_rllib"] - med["connector"]
    return "\n".join([
        f"MAPPG Spread-3 ({result['train_batch']} env steps x {result['num_epochs']} epochs per "
        f"policy phase; aux phase on {result['aux_interval']} iterations), medians of "
        f"{result['repeats']} cycles, {result['threads']} learner thread(s)",
        "",
        "| phase | through RLlib (s) | plain torch limit (s) | ratio |",
        "|---|---:|---:|---:|",
        f"| policy phase | {med['policy_rllib']:.3f} | {med['policy_plain']:.3f} | "
        f"{med['policy_rllib'] / med['policy_plain']:.2f}x |",
        f"| policy phase less the learner connector (GAE) | {less:.3f} | "
        f"{med['policy_plain']:.3f} | {less / med['policy_plain']:.2f}x |",
        f"| aux phase | {med['aux_rllib']:.3f} | {med['aux_plain']:.3f} | "
        f"{med['aux_rllib'] / med['aux_plain']:.2f}x |",
        "",
        f"learner connector alone (episodes to the padded batch, GAE with the recurrent "
        f"critic): {med['connector']:.3f} s",
    ])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="aux cycles timed (3)")
    parser.add_argument("--quick", action="store_true", help="tiny batch (numbers not meaningful)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the learner (1)")
    parser.add_argument("--json", default="phase_limit.json", help="output file")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()

    import ray

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        result = measure(args.quick, args.repeats, args.threads)
    finally:
        ray.shutdown()
    print(table(result))
    write_json(args.json, result, load_before=load_before)


if __name__ == "__main__":
    main()
