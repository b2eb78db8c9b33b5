"""Collectives among the learners of one LearnerGroup (``num_learners >= 2``).

RLlib starts a torch process group (gloo on CPU, nccl on GPUs) for every learner
group with two or more learners. MAPPG synchronises through it explicitly instead
of through DDP (see :class:`ExplicitSyncLearnerMixin`). Every
function here is a no-op outside such a group, so the single-learner path keeps its
exact numbers; inside one, every learner must call the same functions in the same
order (each is a collective).
"""

from __future__ import annotations

from typing import Iterable, List, Optional, Sequence

import torch
import torch.distributed as dist

from rllib_mappg.rllib_internals import learner as rllib_learner


def world_size() -> int:
    """Number of learners in this process's group; 1 outside one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_world_size()
    return 1


def rank() -> int:
    """This learner's index in its group; 0 outside one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank()
    return 0


def collective_device() -> torch.device:
    """Where tensors must live for this group's collectives: the current GPU under
    nccl (RLlib's backend for GPU learners), the CPU under gloo."""
    if world_size() > 1 and dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")


def all_reduce_sum(values: torch.Tensor) -> torch.Tensor:
    """Element-wise sum of ``values`` over all learners; returns the result on
    ``values``' device (in place where that is the collective device)."""
    if world_size() > 1:
        on_device = values.to(collective_device())
        dist.all_reduce(on_device, op=dist.ReduceOp.SUM)
        if on_device is not values:
            values.copy_(on_device)
    return values


def all_reduce_max_int(value: int) -> int:
    """The largest ``value`` any learner passed."""
    if world_size() == 1:
        return int(value)
    t = torch.tensor([int(value)], dtype=torch.int64, device=collective_device())
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return int(t.item())


def broadcast_from_first(tensors: Iterable[torch.Tensor]) -> None:
    """Overwrites every learner's ``tensors`` with learner 0's (in place)."""
    if world_size() == 1:
        return
    device = collective_device()
    with torch.no_grad():
        for t in tensors:
            on_device = t.data.to(device)
            dist.broadcast(on_device, src=0)
            if on_device is not t.data:
                t.data.copy_(on_device)


def check_same_layout(params: Sequence[torch.Tensor], what: str) -> None:
    """Raises if the learners disagree on the number or sizes of ``params``.

    Gradient averaging flattens the parameters in their registration order, so
    learners built from different module specs would silently mix gradients of
    unrelated weights.
    """
    if world_size() == 1:
        return
    device = collective_device()
    local = torch.tensor([len(params), sum(p.numel() for p in params)],
                         dtype=torch.int64, device=device)
    lo, hi = local.clone(), local.clone()
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    if not torch.equal(lo, hi):
        raise RuntimeError(
            f"MAPPG: the learners hold different {what} (parameter count/size "
            f"{lo.tolist()} .. {hi.tolist()}). Every learner must build the same "
            "modules: check that the RLModule spec does not depend on the process.")


class ExplicitSyncLearnerMixin:
    """For a TorchLearner whose gradients are averaged by :func:`average_gradients`
    instead of DDP (put it before ``TorchLearner`` in the bases).

    DDP all-reduces only the gradients of passes through its own ``forward()``; MAPPG
    evaluates its critic inside ``compute_losses()`` and the actors' state branch and
    aux head in the aux phase, MADDPG calls its modules' own methods (``q_values``,
    ``raw_outputs``, ``target_outputs``): under DDP those gradients would stay
    per-learner and the learners' weights would drift apart silently. So no DDP
    wrappers, and learner 0's initial weights broadcast once (DDP's constructor did
    that; learners built without a seed start from different weights).

    Non-finite losses: a learner raising alone would leave the others waiting in the
    next all-reduce, so with several learners :meth:`_raise_or_defer_nonfinite`
    keeps the message and :meth:`_sync_gradients` raises on every learner at once,
    after the step's all-reduce and before any optimizer steps.
    """

    _nonfinite_loss: Optional[str] = None

    def _make_modules_ddp_if_necessary(self) -> None:
        return

    def _raise_or_defer_nonfinite(self, message: str) -> None:
        if world_size() == 1:
            raise FloatingPointError(message)
        self._nonfinite_loss = self._nonfinite_loss or message

    def _sync_gradients(self, params: List[torch.Tensor]) -> None:
        """Averages ``params``' gradients over the learners (see
        :func:`average_gradients`); raises if any learner's loss was not finite."""
        finite = average_gradients(params)
        pending, self._nonfinite_loss = self._nonfinite_loss, None
        if pending is not None or not finite:
            raise FloatingPointError(pending or (
                "Another learner's loss was not finite (that learner's error names the "
                "module and what to change); nothing was applied from this step."))

    def _sync_initial_weights(self) -> None:
        """Call at the end of ``build()``."""
        if world_size() == 1:
            return
        check_same_layout(list(rllib_learner.params_by_ref(self).values()), "parameters")
        broadcast_from_first(
            t for mid in sorted(self.module.keys(), key=str)
            for t in self.module[mid].state_dict().values())


def average_gradients(params: List[torch.Tensor]) -> bool:
    """Replaces each parameter's ``.grad`` by its mean over all learners.

    Returns whether the averaged gradients are all finite (the same answer on every
    learner, so all of them can stop at the same step).

    A parameter that received no gradient on a learner counts as a zero gradient
    there; one that received none on any learner keeps ``grad=None``, so the
    optimizer skips it as it would in a single learner (Adam would otherwise move
    it on its momentum). Two collectives: the presence flags, then one flat buffer.
    """
    n = world_size()
    if n == 1 or not params:
        return True
    device = collective_device()
    present = torch.tensor([p.grad is not None for p in params], dtype=torch.int32,
                           device=device)
    dist.all_reduce(present, op=dist.ReduceOp.MAX)
    chosen = [p for p, flag in zip(params, present.tolist()) if flag]
    if not chosen:
        return True
    flat = torch.cat([
        (p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1).to(device)
        for p in chosen
    ])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= n
    offset = 0
    for p in chosen:
        size = p.numel()
        p.grad = flat[offset:offset + size].view_as(p).to(p.device, copy=True)
        offset += size
    return bool(torch.isfinite(flat).all())
