"""Torch learner of MAPPG: MAPPO policy-phase losses and the auxiliary phase."""

from __future__ import annotations

import contextlib
import math
from typing import Any, Dict, Iterator, Optional, Tuple

import numpy as np
import torch
import tree

from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import ALL_MODULES
from ray.rllib.utils.torch_utils import clip_gradients
from ray.rllib.utils.typing import ModuleID

from rllib_mappg.mappg_learner import MAPPGLearner
from rllib_mappg.multi_agent_config import learner_thread_shards, learner_torch_threads
from rllib_mappg.names import AUX_VALUES, CRITIC_MODULE_ID, CRITIC_ROWS, CRITIC_STATE_IN
from rllib_mappg.torch import distributed
from rllib_mappg.torch.centralised_critic_torch_rl_module import ValueNorm
from rllib_mappg.torch.thread_shards import ThreadShards


def masked_mean(x: torch.Tensor, mask: torch.Tensor,
                count: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Mean of ``x`` over ``mask``; 0 for an all-masked batch instead of 0/0 = NaN.

    RLlib turns the bootstrap step of an episode whose length is a multiple of
    max_seq_len into a chunk of its own with nothing unmasked in it.

    ``count``: the denominator to use instead of this mask's count: the whole
    minibatch's (see :func:`mask_count`) when ``x`` is one thread shard of it, so the
    shards' terms add up to the minibatch's mean.
    """
    mask = mask.to(x.dtype)
    return (x * mask).sum() / (mask_count(mask) if count is None else count)


def mask_count(mask: torch.Tensor) -> torch.Tensor:
    """The number of unmasked steps, at least 1 (masked_mean's denominator)."""
    return mask.to(torch.float32).sum().clamp(min=1.0)


def value_error_loss(err: torch.Tensor, use_huber: bool, huber_delta: float) -> torch.Tensor:
    """MAPPO's element-wise value loss: Huber(delta), or err^2 / 2."""
    if use_huber:
        abs_err = err.abs()
        quadratic = (abs_err <= huber_delta).to(err.dtype)
        return quadratic * err**2 / 2 + (1 - quadratic) * huber_delta * (abs_err - huber_delta / 2)
    return err**2 / 2


def critic_part(batch: Dict[str, Any]) -> Dict[str, Any]:
    """The part of an actor module's (mini)batch that the critic trains on.

    The rows ``CentralisedCriticGAE`` marked in ``critic_rows``: with a shared
    policy every agent's rows repeat the same V(s) regression (Spread-3: three
    copies of every env step), and the critic's mean loss over one copy is the
    same number at a third of the forward and backward passes. The whole batch
    where nothing repeats (or the column is absent).
    """
    rows = batch.get(CRITIC_ROWS)
    if rows is None or bool(rows.all()):
        return batch
    view = {col: batch[col][rows] for col in (
        Columns.LOSS_MASK, Postprocessing.VALUE_TARGETS, Columns.VF_PREDS, CRITIC_STATE_IN)
        if col in batch}
    view[Columns.OBS] = {"state": batch[Columns.OBS]["state"][rows]}
    return view


def critic_loss_mask(batch: Dict[str, Any]) -> torch.Tensor:
    """The loss mask of the rows :func:`critic_part` keeps, without gathering the
    other columns (to count the critic's steps)."""
    rows = batch.get(CRITIC_ROWS)
    mask = batch[Columns.LOSS_MASK]
    return mask if rows is None or bool(rows.all()) else mask[rows]


def critic_error_sum(critic, batch: Dict[str, Any], *, use_huber: bool,
                     huber_delta: float) -> Tuple[torch.Tensor, torch.Tensor]:
    """The critic's aux-phase value loss on one module's minibatch: the sum of the
    element-wise loss against the ValueNorm-normalised targets over the unmasked
    steps (of the rows in ``critic_rows``), and the number of those steps."""
    batch = critic_part(batch)
    mask = batch[Columns.LOSS_MASK].float()
    target = critic.value_norm.normalize(batch[Postprocessing.VALUE_TARGETS])
    values = critic.batch_values(batch)
    err = value_error_loss(target - values, use_huber, huber_delta)
    return (err * mask).sum(), mask.sum()


def aux_policy_loss(
    module,
    batch: Dict[str, Any],
    old_dist_inputs: torch.Tensor,
    value_norm: ValueNorm,
    *,
    kl_coeff: float,
    aux_kl: str,
    count: Optional[torch.Tensor] = None,
) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The actor's aux-phase loss (paper eq. 6, observation-based KL as in IV.C).

    ``mirror_descent``: mean (V_aux(s) - R)^2 + kl_coeff * KL(pi_theta || pi_theta_k);
    ``ppg``:            mean (V_aux(s) - R)^2 + kl_coeff * KL(pi_old || pi_theta) (eq. 3),
    with R the critic's value targets in ValueNorm's normalised scale (the scale
    the critic regresses on), means over unmasked steps (over ``count`` steps
    when ``batch`` is one thread shard of the minibatch, see :func:`masked_mean`).

    Returns (total loss, value term, mean KL).
    """
    mask = batch[Columns.LOSS_MASK]
    out = module.compute_aux_outputs(batch)
    target = value_norm.normalize(batch[Postprocessing.VALUE_TARGETS])
    value_loss = masked_mean((out[AUX_VALUES] - target) ** 2, mask, count)
    dist_cls = module.get_train_action_dist_cls()
    new = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
    old = dist_cls.from_logits(old_dist_inputs)
    kl = new.kl(old) if aux_kl == "mirror_descent" else old.kl(new)
    kl = masked_mean(kl, mask, count)
    return value_loss + kl_coeff * kl, value_loss, kl


#: Learner state key of the aux phase's own Adam states (``aux_optimizer="separate"``).
AUX_OPTIMIZER_COMPONENT = "mappg_aux_optimizers"


#: Aux-phase minibatch column: pi_theta_k's action distribution inputs of each row.
OLD_DIST_INPUTS = "mappg_old_dist_inputs"


def _take(batch: Dict[str, Any], idx: torch.Tensor) -> Dict[str, Any]:
    return tree.map_structure(lambda x: x[idx], batch)


class MAPPGTorchLearner(distributed.ExplicitSyncLearnerMixin, MAPPGLearner, TorchLearner):
    """Policy phase: per actor module the clipped surrogate and entropy bonus; one
    critic loss pooled over every actor module's batch (all agents' steps score
    the same V(s)). Aux phase: :meth:`run_aux_phase`."""

    @override(TorchLearner)
    def build(self) -> None:
        # config.torch_threads_per_learner, "auto" by default: the CPUs this learner
        # has to itself while it updates (see learner_torch_threads).
        threads = learner_torch_threads(self.config)
        if threads and torch.get_num_threads() != int(threads):
            torch.set_num_threads(int(threads))
        super().build()
        shards = learner_thread_shards(self.config)
        self._thread_shards = ThreadShards(shards) if shards > 1 else None
        # The aux phase's own Adam per actor (aux_optimizer="separate"), made on first use.
        self._aux_optimizers: Dict[str, torch.optim.Optimizer] = {}
        self._sync_initial_weights()

    @override(TorchLearner)
    def _uncompiled_update(self, batch: Dict, **kwargs):
        # TorchLearner's version, less its DDP `no_sync()` contexts around the
        # optimizer step, which assume DDP-wrapped modules when num_learners > 1
        # (there are none: see ExplicitSyncLearnerMixin; compute_gradients() averages).
        self._compute_off_policyness(batch)
        shards = self._shards_of(batch)
        if shards is not None:
            return self._sharded_update(batch, shards)
        fwd_out = self.module.forward_train(batch)
        loss_per_module = self.compute_losses(fwd_out=fwd_out, batch=batch)
        gradients = self.compute_gradients(loss_per_module)
        self.apply_gradients(self.postprocess_gradients(gradients))
        return fwd_out, loss_per_module, {}

    @override(TorchLearner)
    def compute_gradients(self, loss_per_module, **kwargs):
        grads = super().compute_gradients(loss_per_module, **kwargs)
        if distributed.world_size() > 1:
            # Also where this learner had no loss (super() returned early): the
            # all-reduce is a collective every learner must join.
            self._sync_gradients(list(self._params.values()))
            grads = {ref: p.grad for ref, p in self._params.items()}
        return grads

    @override(TorchLearner)
    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        # RLlib's default builds Adam with torch's eps (1e-8); MAPPO uses 1e-5
        # (config.adam_eps), which damps steps on parameters with tiny second moments.
        config = config or self.config
        params = self.get_parameters(self._module[module_id])
        self.register_optimizer(
            module_id=module_id,
            optimizer=torch.optim.Adam(params, eps=float(config.adam_eps)),
            params=params,
            lr_or_lr_schedule=config.lr,
        )

    def _to_tensor(self, array):
        return torch.as_tensor(array, device=self._device)

    def _aux_optimizer(self, module_id) -> torch.optim.Optimizer:
        """The aux phase's own Adam for one actor (``aux_optimizer="separate"``).

        PPG keeps one optimizer per phase: sharing the policy phase's Adam would
        carry the aux loss's momentum into the next policy steps and mix the aux
        gradients' scale into the second moments the policy steps are divided by.
        """
        if module_id not in self._aux_optimizers:
            # Its step size is set at the start of every phase (_set_aux_optimizer_lr).
            params = list(self.get_parameters(self._module[module_id]))
            self._aux_optimizers[module_id] = torch.optim.Adam(
                params, eps=float(self.config.adam_eps))
        return self._aux_optimizers[module_id]

    def _aux_actor_step(self, losses: Dict[str, torch.Tensor], module_ids,
                        grads: Optional[Dict[str, list]] = None) -> None:
        """One aux-phase gradient step of the actors in ``losses``.

        ``module_ids``: the actors this phase trains. With several learners all of
        them step on every learner (a learner without rows of a module in this
        minibatch contributes zeros), so the learners stay identical. ``grads``:
        per actor, the gradients of its parameters (in ``parameters()`` order)
        already computed by the thread shards, in place of ``losses``' backward.
        """
        if self.config.aux_optimizer == "shared":
            if grads is None:
                self._gradient_step(losses)
            else:
                self._apply_computed_gradients(grads)
            return
        synced = distributed.world_size() > 1
        optims = {mid: self._aux_optimizer(mid) for mid in (module_ids if synced else losses)}
        for optim in optims.values():
            optim.zero_grad(set_to_none=True)
        if grads is not None:
            for mid, module_grads in grads.items():
                for p, g in zip(self._module[mid].parameters(), module_grads):
                    p.grad = g
        elif losses:
            sum(losses.values()).backward()
        if synced:
            self._sync_gradients([
                p for optim in optims.values()
                for group in optim.param_groups for p in group["params"]])
        for mid, optim in optims.items():
            params = [p for group in optim.param_groups for p in group["params"]]
            if self.config.grad_clip is not None:
                clip_gradients({i: p.grad for i, p in enumerate(params) if p.grad is not None},
                               grad_clip=self.config.grad_clip,
                               grad_clip_by=self.config.grad_clip_by)
            optim.step()
            # The policy phase's compute_gradients() zeroes only its own optimizers.
            optim.zero_grad(set_to_none=True)

    def _set_aux_optimizer_lr(self, module_ids) -> None:
        # aux_lr, or the actor's current policy-phase step size (it may follow a
        # schedule).
        for mid in module_ids:
            lr = self.config.aux_lr
            if lr is None:
                lr = self._get_optimizer_lr(self.get_optimizers_for_module(mid)[0][1])
            for group in self._aux_optimizer(mid).param_groups:
                group["lr"] = float(lr)

    @override(TorchLearner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        optims = self._aux_optimizers
        if optims and self._check_component(AUX_OPTIMIZER_COMPONENT, components, not_components):
            state[AUX_OPTIMIZER_COMPONENT] = {
                mid: tree.map_structure(
                    lambda x: x.detach().cpu().numpy() if torch.is_tensor(x) else x,
                    optim.state_dict())
                for mid, optim in optims.items()
            }
        return state

    @override(TorchLearner)
    def set_state(self, state) -> None:
        super().set_state(state)
        for mid, optim_state in state.get(AUX_OPTIMIZER_COMPONENT, {}).items():
            if mid in self.module:
                self._aux_optimizer(mid).load_state_dict(tree.map_structure(
                    lambda x: torch.as_tensor(x) if isinstance(x, np.ndarray) else x,
                    optim_state))

    def _check_finite(self, value: torch.Tensor, what: str, module_id: ModuleID) -> None:
        if not torch.isfinite(value):
            self._raise_or_defer_nonfinite(
                f"MAPPG: the {what} of module {module_id!r} is {value.item()}. Nothing "
                "was applied from this minibatch; checkpoints already written are "
                "intact. Lower lr (or aux_lr), check the env's rewards and "
                "observations for NaN/inf, or keep grad_clip set.")

    def _update_value_norm(self, batch: Dict[str, Any], actor_ids) -> None:
        # MAPPO updates ValueNorm with every minibatch's targets, then trains on
        # the targets normalised by the updated statistics.
        critic = self.module[CRITIC_MODULE_ID].unwrapped()
        targets = torch.cat([
            batch[mid][Postprocessing.VALUE_TARGETS][batch[mid][Columns.LOSS_MASK]]
            for mid in actor_ids
        ])
        if distributed.world_size() > 1:
            # Pooled over all learners' minibatches, so every learner keeps the
            # same statistics (the ones a single learner would compute).
            t = targets.detach().double()
            moments = distributed.all_reduce_sum(
                torch.stack([t.sum(), (t**2).sum(), torch.tensor(float(t.numel()),
                                                                  dtype=t.dtype, device=t.device)]))
            if moments[2] > 0:
                critic.value_norm.update_moments(moments[0] / moments[2], moments[1] / moments[2])
        else:
            critic.value_norm.update(targets)

    @staticmethod
    def _loss_counts(batch: Dict[str, Any], actor_ids) -> Dict[str, torch.Tensor]:
        """The denominators of the policy phase's means: each actor's unmasked steps,
        and the critic's over all actors' critic rows (one V(s) loss for all)."""
        counts = {mid: mask_count(batch[mid][Columns.LOSS_MASK]) for mid in actor_ids}
        counts[CRITIC_MODULE_ID] = torch.stack([
            critic_loss_mask(batch[mid]).to(torch.float32).sum()
            for mid in actor_ids]).sum().clamp(min=1.0)
        return counts

    def _policy_phase_terms(self, fwd_out: Dict[str, Any], batch: Dict[str, Any],
                            counts: Dict[str, torch.Tensor]
                            ) -> Tuple[Dict[str, torch.Tensor], Dict[str, Dict[str, torch.Tensor]]]:
        """The policy phase's losses per module and their logged terms, as means over
        ``counts`` (the whole minibatch's, also when ``batch`` is one shard of it)."""
        cfg = self.config
        critic = self.module[CRITIC_MODULE_ID].unwrapped()
        losses: Dict[str, torch.Tensor] = {}
        stats: Dict[str, Dict[str, torch.Tensor]] = {}
        vf_loss = torch.zeros(())
        for mid in (m for m in fwd_out if m != CRITIC_MODULE_ID):
            module_batch = batch[mid]
            module = self.module[mid].unwrapped()
            mask, count = module_batch[Columns.LOSS_MASK], counts[mid]
            dist = module.get_train_action_dist_cls().from_logits(
                fwd_out[mid][Columns.ACTION_DIST_INPUTS]
            )
            logp = dist.logp(module_batch[Columns.ACTIONS])
            ratio = torch.exp(logp - module_batch[Columns.ACTION_LOGP])
            adv = module_batch[Postprocessing.ADVANTAGES]
            surrogate = torch.min(
                ratio * adv, torch.clamp(ratio, 1 - cfg.clip_param, 1 + cfg.clip_param) * adv
            )
            policy_loss = -masked_mean(surrogate, mask, count)
            entropy = masked_mean(dist.entropy(), mask, count)
            losses[mid] = policy_loss - cfg.entropy_coeff * entropy

            critic_batch = critic_part(module_batch)
            values = critic.batch_values(critic_batch)
            target = critic.value_norm.normalize(critic_batch[Postprocessing.VALUE_TARGETS])
            err = value_error_loss(target - values, cfg.use_huber, cfg.huber_delta)
            if cfg.use_value_clip:
                old = critic_batch[Columns.VF_PREDS]
                clipped = old + torch.clamp(values - old, -cfg.vf_clip_param, cfg.vf_clip_param)
                err = torch.max(err, value_error_loss(target - clipped, cfg.use_huber, cfg.huber_delta))
            vf_loss = vf_loss + masked_mean(err, critic_batch[Columns.LOSS_MASK],
                                            counts[CRITIC_MODULE_ID])
            with torch.no_grad():
                stats[mid] = {
                    "policy_loss": policy_loss.detach(),
                    "entropy": entropy.detach(),
                    "clip_fraction": masked_mean(
                        ((ratio - 1).abs() > cfg.clip_param).float(), mask, count),
                    "approx_kl": masked_mean((ratio - 1) - torch.log(ratio), mask, count),
                }
        losses[CRITIC_MODULE_ID] = cfg.vf_loss_coeff * vf_loss
        stats[CRITIC_MODULE_ID] = {"vf_loss": vf_loss.detach()}
        return losses, stats

    def _check_and_log(self, losses: Dict[str, torch.Tensor],
                       stats: Dict[str, Dict[str, torch.Tensor]]) -> None:
        for mid, loss in losses.items():
            self._check_finite(loss, "critic loss" if mid == CRITIC_MODULE_ID
                               else "policy-phase loss", mid)
        for mid, values in stats.items():
            self.metrics.log_dict(values, key=mid, window=1)

    @override(TorchLearner)
    def compute_losses(self, *, fwd_out: Dict[str, Any], batch: Dict[str, Any]) -> Dict[str, Any]:
        actor_ids = [mid for mid in fwd_out if mid != CRITIC_MODULE_ID]
        self._update_value_norm(batch, actor_ids)
        losses, stats = self._policy_phase_terms(fwd_out, batch, self._loss_counts(batch, actor_ids))
        self._check_and_log(losses, stats)
        return losses

    def _sharded_update(self, batch: Dict[str, Any], shards) -> Tuple[Dict, Dict, Dict]:
        """``_uncompiled_update`` with the forward and backward passes split over the
        thread shards (see ``torch/thread_shards.py``): the same losses, means over
        the whole minibatch, one optimizer step on the summed gradients."""
        actor_ids = [mid for mid in batch if mid != CRITIC_MODULE_ID]
        self._update_value_norm(batch, actor_ids)
        counts = self._loss_counts(batch, actor_ids)

        def shard_loss(shard):
            losses, stats = self._policy_phase_terms(self.module.forward_train(shard), shard, counts)
            return {"loss": sum(losses.values()),
                    "losses": {mid: loss.detach() for mid, loss in losses.items()},
                    "stats": stats}

        refs = list(self._params)
        grads, outs = self._thread_shards.gradients(
            shards, shard_loss, [self._params[ref] for ref in refs])
        losses = {mid: sum(out["losses"][mid] for out in outs) for mid in outs[0]["losses"]}
        stats = {mid: {key: sum(out["stats"][mid][key] for out in outs) for key in keys}
                 for mid, keys in outs[0]["stats"].items()}
        # Raises before anything is applied, as compute_losses() does.
        self._check_and_log(losses, stats)
        for optim in self._optimizer_parameters:
            optim.zero_grad(set_to_none=True)
        gradients = {ref: g for ref, g in zip(refs, grads) if g is not None}
        self.apply_gradients(self.postprocess_gradients(gradients))
        return {}, losses, {}

    @override(TorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # compute_losses above handles every module, because the critic's loss
        # spans all actor modules' batches.
        raise NotImplementedError("MAPPGTorchLearner computes all losses in compute_losses().")

    def _gradient_step(self, losses: Dict[str, torch.Tensor]) -> None:
        grads = self.compute_gradients(losses)
        grads = {ref: g for ref, g in grads.items() if g is not None}
        self.apply_gradients(self.postprocess_gradients(grads))

    def _apply_computed_gradients(self, grads: Dict[str, list]) -> None:
        """``_gradient_step`` for gradients the thread shards computed: per module
        id, its parameters' gradients in ``parameters()`` order (None: unused)."""
        for optim in self._optimizer_parameters:
            optim.zero_grad(set_to_none=True)
        by_param = {id(p): g for mid, module_grads in grads.items()
                    for p, g in zip(self._module[mid].parameters(), module_grads)}
        refs = {ref: by_param[id(p)] for ref, p in self._params.items()
                if by_param.get(id(p)) is not None}
        self.apply_gradients(self.postprocess_gradients(refs))

    def _shard_gradients(self, shards, loss_fn, module_ids) -> Tuple[Dict[str, list], list]:
        """The thread shards' summed gradients per module (``parameters()`` order)."""
        params = {mid: list(self._module[mid].parameters()) for mid in module_ids}
        flat, outs = self._thread_shards.gradients(
            shards, loss_fn, [p for ps in params.values() for p in ps])
        grads, start = {}, 0
        for mid, ps in params.items():
            grads[mid], start = flat[start:start + len(ps)], start + len(ps)
        return grads, outs

    def _shards_of(self, minibatch: Dict[str, Dict[str, Any]]):
        """``minibatch`` split for the thread shards, or None: run it in one pass
        (shards off, several learners, or too few rows)."""
        if self._thread_shards is None or distributed.world_size() > 1 or not minibatch:
            return None
        return self._thread_shards.split(minibatch)

    @contextlib.contextmanager
    def _aux_learning_rate(self, module_ids) -> Iterator[None]:
        aux_lr = self.config.aux_lr
        if aux_lr is None:
            yield
            return
        saved = []
        for mid in module_ids:
            for _, optim in self.get_optimizers_for_module(mid):
                saved.append((optim, self._get_optimizer_lr(optim)))
                self._set_optimizer_lr(optim, aux_lr)
        try:
            yield
        finally:
            for optim, lr in saved:
                self._set_optimizer_lr(optim, lr)

    def _minibatch_splits(self, data: Dict[str, Dict[str, Any]], num_chunks: int
                          ) -> Tuple[Dict[str, tuple], int]:
        """The same number of random sequence minibatches for every module.

        Sized like the policy phase's: ``aux_phase_minibatch_size`` timesteps of each
        module (the widest module decides the count, as RLlib's minibatch
        iterator does), or one buffered iteration per minibatch.
        """
        rows = {mid: d[Columns.LOSS_MASK].shape[0] for mid, d in data.items()}
        size = self.config.aux_phase_minibatch_size
        if size is None:
            num = max(1, num_chunks)
        else:
            # Real steps (padding and bootstrap rows excluded).
            steps = max((int(d[Columns.LOSS_MASK].sum()) for d in data.values()), default=0)
            num = max(1, math.ceil(steps / size))
        # Every learner runs as many minibatches as the one with the most data.
        num = distributed.all_reduce_max_int(num)
        return {mid: torch.randperm(n).tensor_split(num) for mid, n in rows.items()}, num

    def run_aux_phase(self, *, kl_coeff: float) -> Dict[str, Dict[str, float]]:
        cfg = self.config
        num_chunks = max((len(c) for c in self._aux_buffer.values()), default=0)
        data = {
            mid: tree.map_structure(lambda *xs: torch.cat(xs, dim=0), *chunks)
            for mid, chunks in self._aux_buffer.items()
            if mid in self.module
        }
        self.clear_aux_buffer()
        synced = distributed.world_size() > 1
        if synced:
            # One phase on all learners or on none; all of them step every actor.
            num_chunks = distributed.all_reduce_max_int(num_chunks)
            if num_chunks == 0:
                return {}
            module_ids = sorted((mid for mid in self.module.keys() if mid != CRITIC_MODULE_ID),
                                key=str)
        elif not data:
            return {}
        else:
            module_ids = list(data)
        critic = self.module[CRITIC_MODULE_ID].unwrapped()
        actors = {mid: self.module[mid].unwrapped() for mid in data}
        # pi_theta_k: the policy at the start of the phase, fixed for all m steps.
        # The plain forward pass gives the same ACTION_DIST_INPUTS as
        # compute_aux_outputs (both run the observation branch) without the state
        # branch's second GRU pass, whose V_aux this needs no value of.
        with torch.no_grad():
            old_dist_inputs = {
                mid: actors[mid].forward_train(d)[Columns.ACTION_DIST_INPUTS]
                for mid, d in data.items()
            }
        sums: Dict[Tuple[str, str], float] = {}
        counts: Dict[Tuple[str, str], int] = {}

        def record(mid: str, key: str, value: torch.Tensor) -> None:
            sums[(mid, key)] = sums.get((mid, key), 0.0) + float(value.detach())
            counts[(mid, key)] = counts.get((mid, key), 0) + 1

        separate = cfg.aux_optimizer == "separate"
        if separate:
            self._set_aux_optimizer_lr(list(data))
        with self._aux_learning_rate([] if separate else list(data)):
            for _ in range(int(cfg.aux_epochs)):
                splits, num = self._minibatch_splits(data, num_chunks)
                for j in range(num):
                    minibatch = {mid: {**_take(d, splits[mid][j]),
                                       OLD_DIST_INPUTS: old_dist_inputs[mid][splits[mid][j]]}
                                 for mid, d in data.items() if len(splits[mid][j])}
                    steps = {mid: mask_count(b[Columns.LOSS_MASK]) for mid, b in minibatch.items()}

                    def actor_terms(mb, steps=steps):
                        terms = {mid: aux_policy_loss(
                            actors[mid], b, b[OLD_DIST_INPUTS], critic.value_norm,
                            kl_coeff=kl_coeff, aux_kl=cfg.aux_kl, count=steps[mid])
                            for mid, b in mb.items()}
                        return {"loss": sum(t[0] for t in terms.values()),
                                "terms": {mid: [t[0].detach(), t[1].detach(), t[2].detach()]
                                          for mid, t in terms.items()},
                                "losses": {mid: t[0] for mid, t in terms.items()}}

                    shards = self._shards_of(minibatch)
                    if shards is None:
                        out = actor_terms(minibatch)
                        terms, losses, grads = out["terms"], out["losses"], None
                    else:
                        grads, outs = self._shard_gradients(shards, actor_terms, list(minibatch))
                        terms = {mid: [sum(o["terms"][mid][i] for o in outs) for i in range(3)]
                                 for mid in minibatch}
                        losses = {mid: t[0] for mid, t in terms.items()}
                    for mid, (loss, v_loss, kl) in terms.items():
                        self._check_finite(loss, "aux-phase loss", mid)
                        record(mid, "aux_value_loss", v_loss)
                        record(mid, "aux_kl", kl)
                        record(mid, "aux_loss", loss)
                    if losses or synced:
                        self._aux_actor_step(losses, module_ids, grads)

        for _ in range(int(cfg.aux_critic_epochs)):
            splits, num = self._minibatch_splits(data, num_chunks)
            for j in range(num):
                minibatch = {mid: _take(d, splits[mid][j])
                             for mid, d in data.items() if len(splits[mid][j])}
                count = sum((critic_loss_mask(b).float().sum()
                             for b in minibatch.values()), torch.zeros(()))

                def critic_terms(mb, count=count):
                    # A shard may hold no critic rows of a module (nothing to pass).
                    err_sum = sum((critic_error_sum(critic, b, use_huber=cfg.use_huber,
                                                    huber_delta=cfg.huber_delta)[0]
                                   for b in mb.values()
                                   if mb is minibatch or critic_loss_mask(b).shape[0]),
                                  torch.zeros(()))
                    critic_loss = err_sum / count.clamp(min=1.0)
                    return {"loss": cfg.vf_loss_coeff * critic_loss,
                            "critic_loss": critic_loss.detach()}

                shards = self._shards_of(minibatch)
                if shards is None:
                    out = critic_terms(minibatch)
                    critic_loss = out["critic_loss"]
                    self._check_finite(critic_loss, "aux-phase critic loss", CRITIC_MODULE_ID)
                    self._gradient_step({CRITIC_MODULE_ID: out["loss"]})
                else:
                    grads, outs = self._shard_gradients(shards, critic_terms, [CRITIC_MODULE_ID])
                    critic_loss = sum(o["critic_loss"] for o in outs)
                    self._check_finite(critic_loss, "aux-phase critic loss", CRITIC_MODULE_ID)
                    self._apply_computed_gradients(grads)
                if count > 0:
                    record(CRITIC_MODULE_ID, "aux_critic_loss", critic_loss)

        results: Dict[str, Dict[str, float]] = {}
        for (mid, key), total in sums.items():
            results.setdefault(mid, {})[key] = total / counts[(mid, key)]
        results[ALL_MODULES] = {
            "md_beta": float(kl_coeff),
            "aux_num_sequences": float(sum(d[Columns.LOSS_MASK].shape[0] for d in data.values())),
        }
        return results
