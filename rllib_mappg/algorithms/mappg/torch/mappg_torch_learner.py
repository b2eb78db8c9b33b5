"""Torch learner of MAPPG: the MAPPO policy phase's losses and updates, and the
optimiser mechanics (thread shards, several learners, the aux phase's own Adam)
that ``torch/aux_phase.py`` steps through."""

from __future__ import annotations

import contextlib
from typing import Any, Dict, Iterator, Optional, Tuple

import numpy as np
import torch
import tree

from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override
from ray.rllib.utils.torch_utils import clip_gradients
from ray.rllib.utils.typing import ModuleID

from rllib_mappg.algorithms.mappg.mappg_learner import MAPPGLearner
from rllib_mappg.multi_agent_config import learner_thread_shards, learner_torch_threads
from rllib_mappg.names import CRITIC_MODULE_ID
from rllib_mappg.rllib_internals import learner as rllib_learner
from rllib_mappg.algorithms.mappg.torch import aux_phase
from rllib_mappg.torch import distributed
# aux_policy_loss and critic_error_sum: also importable here (their path before
# torch/aux_phase.py and torch/losses.py held them).
from rllib_mappg.algorithms.mappg.torch.aux_phase import aux_policy_loss  # noqa: F401
from rllib_mappg.algorithms.mappg.torch.losses import (  # noqa: F401
    critic_error_sum,
    critic_loss_mask,
    critic_part,
    mask_count,
    masked_mean,
    value_error_loss,
)
from rllib_mappg.torch.thread_shards import ThreadShards


#: Learner state key of the aux phase's own Adam states (``aux_optimizer="separate"``).
AUX_OPTIMIZER_COMPONENT = "mappg_aux_optimizers"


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
        rllib_learner.record_off_policyness(self, batch)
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
            params = rllib_learner.params_by_ref(self)
            self._sync_gradients(list(params.values()))
            grads = {ref: p.grad for ref, p in params.items()}
        return grads

    @override(TorchLearner)
    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        # RLlib's default builds Adam with torch's eps (1e-8); MAPPO uses 1e-5
        # (config.adam_eps), which damps steps on parameters with tiny second moments.
        config = config or self.config
        params = self.get_parameters(self.module[module_id])
        self.register_optimizer(
            module_id=module_id,
            optimizer=torch.optim.Adam(params, eps=float(config.adam_eps)),
            params=params,
            lr_or_lr_schedule=config.lr,
        )

    def _to_tensor(self, array):
        return torch.as_tensor(array, device=self.device)

    def _aux_optimizer(self, module_id) -> torch.optim.Optimizer:
        """The aux phase's own Adam for one actor (``aux_optimizer="separate"``).

        PPG keeps one optimizer per phase: sharing the policy phase's Adam would
        carry the aux loss's momentum into the next policy steps and mix the aux
        gradients' scale into the second moments the policy steps are divided by.
        """
        if module_id not in self._aux_optimizers:
            # Its step size is set at the start of every phase (_set_aux_optimizer_lr).
            params = list(self.get_parameters(self.module[module_id]))
            self._aux_optimizers[module_id] = torch.optim.Adam(
                params, eps=float(self.config.adam_eps))
        return self._aux_optimizers[module_id]

    def aux_actor_step(self, loss: Optional[torch.Tensor], module_ids,
                       grads: Optional[Dict[str, list]], stepped: list) -> None:
        """One aux-phase gradient step of the actors ``stepped`` (those with rows in
        this minibatch).

        ``module_ids``: the actors this phase trains. With several learners all of
        them step on every learner (a learner without rows of a module in this
        minibatch contributes zeros), so the learners stay identical. ``loss``: the
        minibatch's summed actor losses; ``grads``: per actor, the gradients of its
        parameters (in ``parameters()`` order) already computed by the thread
        shards, in place of ``loss``'s backward.
        """
        synced = distributed.world_size() > 1
        if not stepped and not synced:
            return
        if self.config.aux_optimizer == "shared":
            self.policy_optimizer_step(loss, grads)
            return
        optims = {mid: self._aux_optimizer(mid) for mid in (module_ids if synced else stepped)}
        for optim in optims.values():
            optim.zero_grad(set_to_none=True)
        if grads is not None:
            for mid, module_grads in grads.items():
                for p, g in zip(self.module[mid].parameters(), module_grads):
                    p.grad = g
        elif stepped:
            loss.backward()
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
                lr = rllib_learner.optimizer_lr(self, self.get_optimizers_for_module(mid)[0][1])
            for group in self._aux_optimizer(mid).param_groups:
                group["lr"] = float(lr)

    @override(TorchLearner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        optims = self._aux_optimizers
        if optims and rllib_learner.wants_component(self, AUX_OPTIMIZER_COMPONENT, components,
                                                    not_components):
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

        params = rllib_learner.params_by_ref(self)
        refs = list(params)
        grads, outs = self._thread_shards.gradients(
            shards, shard_loss, [params[ref] for ref in refs])
        losses = {mid: sum(out["losses"][mid] for out in outs) for mid in outs[0]["losses"]}
        stats = {mid: {key: sum(out["stats"][mid][key] for out in outs) for key in keys}
                 for mid, keys in outs[0]["stats"].items()}
        # Raises before anything is applied, as compute_losses() does.
        self._check_and_log(losses, stats)
        for optim in rllib_learner.optimizers(self):
            optim.zero_grad(set_to_none=True)
        gradients = {ref: g for ref, g in zip(refs, grads) if g is not None}
        self.apply_gradients(self.postprocess_gradients(gradients))
        return {}, losses, {}

    @override(TorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # compute_losses above handles every module, because the critic's loss
        # spans all actor modules' batches.
        raise NotImplementedError("MAPPGTorchLearner computes all losses in compute_losses().")

    def policy_optimizer_step(self, loss: Optional[torch.Tensor],
                              grads: Optional[Dict[str, list]]) -> None:
        """One step of the policy phase's optimizers (the aux phase's critic epochs,
        and its actor steps with ``aux_optimizer="shared"``): from ``loss``'s
        backward, or from ``grads`` the thread shards computed (per module id, its
        parameters' gradients in ``parameters()`` order, None: unused)."""
        if grads is None:
            # A key of its own: TorchLearner sums the dict's values for one backward.
            computed = self.compute_gradients({"aux_phase": loss})
            self.apply_gradients(self.postprocess_gradients(
                {ref: g for ref, g in computed.items() if g is not None}))
            return
        for optim in rllib_learner.optimizers(self):
            optim.zero_grad(set_to_none=True)
        by_param = {id(p): g for mid, module_grads in grads.items()
                    for p, g in zip(self.module[mid].parameters(), module_grads)}
        refs = {ref: by_param[id(p)] for ref, p in rllib_learner.params_by_ref(self).items()
                if by_param.get(id(p)) is not None}
        self.apply_gradients(self.postprocess_gradients(refs))

    def _shard_gradients(self, shards, loss_fn, module_ids) -> Tuple[Dict[str, list], list]:
        """The thread shards' summed gradients per module (``parameters()`` order)."""
        params = {mid: list(self.module[mid].parameters()) for mid in module_ids}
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
    def aux_learning_rate(self, module_ids) -> Iterator[None]:
        """The actors' aux-phase step size for the duration of the block: aux_lr, or
        the actor's current policy-phase step size (it may follow a schedule), on
        the aux phase's own Adam (``aux_optimizer="separate"``) or, for the block,
        on the policy phase's (``"shared"``)."""
        aux_lr = self.config.aux_lr
        if self.config.aux_optimizer == "separate":
            self._set_aux_optimizer_lr(module_ids)
        if aux_lr is None or self.config.aux_optimizer == "separate":
            yield
            return
        saved = []
        for mid in module_ids:
            for _, optim in self.get_optimizers_for_module(mid):
                saved.append((optim, rllib_learner.optimizer_lr(self, optim)))
                rllib_learner.set_optimizer_lr(self, optim, aux_lr)
        try:
            yield
        finally:
            for optim, lr in saved:
                rllib_learner.set_optimizer_lr(self, optim, lr)

    def take_aux_buffer(self) -> Tuple[Optional[Dict[str, Dict[str, Any]]], int, list]:
        """The buffered iterations, one batch per actor, and the buffer cleared:
        (data or None when no phase runs, buffered iterations, the actors the
        phase steps). With several learners, one phase on all of them or on none,
        and each steps every actor."""
        num_chunks = max((len(c) for c in self._aux_buffer.values()), default=0)
        data = {
            mid: tree.map_structure(lambda *xs: torch.cat(xs, dim=0), *chunks)
            for mid, chunks in self._aux_buffer.items()
            if mid in self.module
        }
        self.clear_aux_buffer()
        if distributed.world_size() > 1:
            num_chunks = distributed.all_reduce_max_int(num_chunks)
            module_ids = sorted((mid for mid in self.module.keys() if mid != CRITIC_MODULE_ID),
                                key=str)
            return (data if num_chunks else None), num_chunks, module_ids
        return (data or None), num_chunks, list(data)

    def aux_terms_and_gradients(self, entry, minibatch: Dict[str, Dict[str, Any]]
                                ) -> Tuple[Dict[str, Any], Optional[Dict[str, list]]]:
        """An aux loss entry's terms on ``minibatch`` in one pass (gradients None:
        the caller's step runs the backward) or over the thread shards (the
        shards' logged terms summed, and their gradients per module)."""
        shards = self._shards_of(minibatch)
        if shards is None:
            return entry.terms(minibatch, minibatch), None
        grads, outs = self._shard_gradients(
            shards, lambda shard: entry.terms(shard, minibatch), entry.modules(minibatch))
        summed = {part: {key: sum(o[part][key] for o in outs) for key in outs[0][part]}
                  for part in ("logged", "checked") if part in outs[0]}
        return {"loss": None, **summed}, grads

    @override(MAPPGLearner)
    def run_aux_phase(self, *, kl_coeff: float) -> Dict[str, Dict[str, float]]:
        return aux_phase.run_aux_phase(self, kl_coeff=kl_coeff)
