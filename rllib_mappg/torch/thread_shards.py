"""One learner's gradient step on several cores: the minibatch's sequences split into
shards whose forward and backward passes run on threads of their own.

Why not torch's intra-op threads alone: MAPPG's networks are narrow (64 units), so a
learner step is thousands of small element-wise kernels (LayerNorm, tanh, the GRU's
gates over 10 steps) each parallelised and joined again across the threads. Two
threads that each run half of the sequences with one intra-op thread keep both cores
busy without those joins. On 2 cores (benchmarks/phase_limit.py, docs/throughput.md):
Spread-8's policy phase (3,200 env steps, 10 epochs) 3.12 -> 2.75 s and its aux phase
4.48 -> 3.99 s; Spread-3's within noise. More than two shards was slower (Python
overhead of each shard's pass).

Each shard returns its gradients (``torch.autograd.grad``) and the caller sums them in
shard order, so a run is reproducible for any shard count; the losses are written as
sums over the shard's rows divided by the whole minibatch's counts, so the summed
gradient is the whole minibatch's gradient up to float summation order.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Dict, List, Optional, Sequence

import torch
import tree

__all__ = ["ThreadShards", "split_rows"]


def split_rows(batch: Dict[str, Any], num_shards: int, min_rows: int) -> Optional[List[Dict[str, Any]]]:
    """``batch`` ({module id: {column: tensor [B, ...]}}) as ``num_shards`` contiguous
    row slices (views, no copies) of every module's batch.

    None when a module's batch has fewer than ``num_shards * min_rows`` rows or a
    column whose first axis is not the module's row axis (the caller then runs the
    whole minibatch in one pass).
    """
    per_module: Dict[str, List[Any]] = {}
    for mid, module_batch in batch.items():
        leaves = tree.flatten(module_batch)
        if not leaves or not all(torch.is_tensor(x) and x.dim() > 0 for x in leaves):
            return None
        rows = leaves[0].shape[0]
        if rows < num_shards * min_rows or any(x.shape[0] != rows for x in leaves):
            return None
        per_module[mid] = [tree.map_structure(lambda x, i=i: x.tensor_split(num_shards)[i],
                                              module_batch) for i in range(num_shards)]
    return [{mid: shards[i] for mid, shards in per_module.items()} for i in range(num_shards)]


class ThreadShards:
    """A pool of ``num_shards`` threads, each running torch with one intra-op thread.

    Args:
        num_shards: shards per minibatch (= threads), >= 2.
        min_rows (16): the fewest rows (sequences) a shard of each module may hold;
            smaller minibatches run in one pass, where splitting costs more than it
            saves.
    """

    def __init__(self, num_shards: int, min_rows: int = 16):
        if num_shards < 2:
            raise ValueError(f"ThreadShards needs num_shards >= 2, got {num_shards}.")
        self.num_shards = int(num_shards)
        self.min_rows = int(min_rows)
        # torch's intra-op thread count is per calling thread (OpenMP): setting it in
        # the pool's threads leaves the learner's own thread count alone.
        self._pool = ThreadPoolExecutor(
            max_workers=self.num_shards, thread_name_prefix="mappg-learner-shard",
            initializer=torch.set_num_threads, initargs=(1,))

    def split(self, batch: Dict[str, Any]) -> Optional[List[Dict[str, Any]]]:
        return split_rows(batch, self.num_shards, self.min_rows)

    def gradients(self, shards: Sequence[Dict[str, Any]],
                  loss_fn: Callable[[Dict[str, Any]], Dict[str, Any]],
                  params: Sequence[torch.Tensor]) -> tuple[List[Optional[torch.Tensor]], List[Any]]:
        """Runs ``loss_fn(shard)`` -> ``{"loss": scalar tensor, ...}`` on each shard in
        parallel; returns the gradients of the losses' sum w.r.t. ``params`` (None for
        a parameter no shard's loss depends on) and each shard's ``loss_fn`` output
        with ``"loss"`` detached."""

        def run(shard):
            out = loss_fn(shard)
            loss = out["loss"]
            grads = (torch.autograd.grad(loss, params, allow_unused=True)
                     if loss.requires_grad else [None] * len(params))
            out["loss"] = loss.detach()
            return grads, out

        results = list(self._pool.map(run, shards))
        summed: List[Optional[torch.Tensor]] = []
        for per_param in zip(*(grads for grads, _ in results)):
            present = [g for g in per_param if g is not None]
            summed.append(None if not present else
                          present[0] if len(present) == 1 else torch.stack(present).sum(0))
        return summed, [out for _, out in results]

    def shutdown(self) -> None:
        self._pool.shutdown(wait=False)
