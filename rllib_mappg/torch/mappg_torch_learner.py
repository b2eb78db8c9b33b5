"""Torch learner of MAPPG: MAPPO policy-phase losses and the auxiliary phase."""

from __future__ import annotations

import contextlib
import math
from typing import Any, Dict, Iterator, Tuple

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

from rllib_mappg.mappg import CRITIC_MODULE_ID, CRITIC_ROWS, CRITIC_STATE_IN
from rllib_mappg.mappg_learner import MAPPGLearner
from rllib_mappg.multi_agent_config import learner_torch_threads
from rllib_mappg.torch import distributed
from rllib_mappg.torch.centralised_critic_torch_rl_module import ValueNorm
from rllib_mappg.torch.mappg_torch_rl_module import AUX_VALUES


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over ``mask``; 0 for an all-masked batch instead of 0/0 = NaN.

    RLlib turns the bootstrap step of an episode whose length is a multiple of
    max_seq_len into a chunk of its own with nothing unmasked in it.
    """
    mask = mask.to(x.dtype)
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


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
) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The actor's aux-phase loss (paper eq. 6, observation-based KL as in IV.C).

    ``mirror_descent``: mean (V_aux(s) - R)^2 + kl_coeff * KL(pi_theta || pi_theta_k);
    ``ppg``:            mean (V_aux(s) - R)^2 + kl_coeff * KL(pi_old || pi_theta) (eq. 3),
    with R the critic's value targets in ValueNorm's normalised scale (the scale
    the critic regresses on), means over unmasked steps.

    Returns (total loss, value term, mean KL).
    """
    mask = batch[Columns.LOSS_MASK]
    out = module.compute_aux_outputs(batch)
    target = value_norm.normalize(batch[Postprocessing.VALUE_TARGETS])
    value_loss = masked_mean((out[AUX_VALUES] - target) ** 2, mask)
    dist_cls = module.get_train_action_dist_cls()
    new = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
    old = dist_cls.from_logits(old_dist_inputs)
    kl = new.kl(old) if aux_kl == "mirror_descent" else old.kl(new)
    kl = masked_mean(kl, mask)
    return value_loss + kl_coeff * kl, value_loss, kl


#: Learner state key of the aux phase's own Adam states (``aux_optimizer="separate"``).
AUX_OPTIMIZER_COMPONENT = "mappg_aux_optimizers"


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
        # The aux phase's own Adam per actor (aux_optimizer="separate"), made on first use.
        self._aux_optimizers: Dict[str, torch.optim.Optimizer] = {}
        self._sync_initial_weights()

    @override(TorchLearner)
    def _uncompiled_update(self, batch: Dict, **kwargs):
        # TorchLearner's version, less its DDP `no_sync()` contexts around the
        # optimizer step, which assume DDP-wrapped modules when num_learners > 1
        # (there are none: see ExplicitSyncLearnerMixin; compute_gradients() averages).
        self._compute_off_policyness(batch)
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

    def _aux_actor_step(self, losses: Dict[str, torch.Tensor], module_ids) -> None:
        """One aux-phase gradient step of the actors in ``losses``.

        ``module_ids``: the actors this phase trains. With several learners all of
        them step on every learner (a learner without rows of a module in this
        minibatch contributes zeros), so the learners stay identical.
        """
        if self.config.aux_optimizer == "shared":
            self._gradient_step(losses)
            return
        synced = distributed.world_size() > 1
        optims = {mid: self._aux_optimizer(mid) for mid in (module_ids if synced else losses)}
        for optim in optims.values():
            optim.zero_grad(set_to_none=True)
        if losses:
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

    @override(TorchLearner)
    def compute_losses(self, *, fwd_out: Dict[str, Any], batch: Dict[str, Any]) -> Dict[str, Any]:
        cfg = self.config
        critic = self.module[CRITIC_MODULE_ID].unwrapped()
        actor_ids = [mid for mid in fwd_out if mid != CRITIC_MODULE_ID]
        # MAPPO updates ValueNorm with every minibatch's targets, then trains on
        # the targets normalised by the updated statistics.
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
        losses: Dict[str, torch.Tensor] = {}
        vf_sum = torch.zeros(())
        vf_count = torch.zeros(())
        for mid in actor_ids:
            module_batch = batch[mid]
            module = self.module[mid].unwrapped()
            mask = module_batch[Columns.LOSS_MASK]
            dist = module.get_train_action_dist_cls().from_logits(
                fwd_out[mid][Columns.ACTION_DIST_INPUTS]
            )
            logp = dist.logp(module_batch[Columns.ACTIONS])
            ratio = torch.exp(logp - module_batch[Columns.ACTION_LOGP])
            adv = module_batch[Postprocessing.ADVANTAGES]
            surrogate = torch.min(
                ratio * adv, torch.clamp(ratio, 1 - cfg.clip_param, 1 + cfg.clip_param) * adv
            )
            policy_loss = -masked_mean(surrogate, mask)
            entropy = masked_mean(dist.entropy(), mask)
            losses[mid] = policy_loss - cfg.entropy_coeff * entropy
            self._check_finite(losses[mid], "policy-phase loss", mid)

            critic_batch = critic_part(module_batch)
            values = critic.batch_values(critic_batch)
            target = critic.value_norm.normalize(critic_batch[Postprocessing.VALUE_TARGETS])
            err = value_error_loss(target - values, cfg.use_huber, cfg.huber_delta)
            if cfg.use_value_clip:
                old = critic_batch[Columns.VF_PREDS]
                clipped = old + torch.clamp(values - old, -cfg.vf_clip_param, cfg.vf_clip_param)
                err = torch.max(err, value_error_loss(target - clipped, cfg.use_huber, cfg.huber_delta))
            maskf = critic_batch[Columns.LOSS_MASK].to(err.dtype)
            vf_sum = vf_sum + (err * maskf).sum()
            vf_count = vf_count + maskf.sum()
            with torch.no_grad():
                clip_frac = masked_mean(((ratio - 1).abs() > cfg.clip_param).float(), mask)
                approx_kl = masked_mean((ratio - 1) - torch.log(ratio), mask)
            self.metrics.log_dict(
                {
                    "policy_loss": policy_loss.detach(),
                    "entropy": entropy.detach(),
                    "clip_fraction": clip_frac,
                    "approx_kl": approx_kl,
                },
                key=mid,
                window=1,
            )
        vf_loss = vf_sum / vf_count.clamp(min=1.0)
        self._check_finite(vf_loss, "critic loss", CRITIC_MODULE_ID)
        losses[CRITIC_MODULE_ID] = cfg.vf_loss_coeff * vf_loss
        self.metrics.log_value((CRITIC_MODULE_ID, "vf_loss"), vf_loss.detach(), window=1)
        return losses

    @override(TorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # compute_losses above handles every module, because the critic's loss
        # spans all actor modules' batches.
        raise NotImplementedError("MAPPGTorchLearner computes all losses in compute_losses().")

    def _gradient_step(self, losses: Dict[str, torch.Tensor]) -> None:
        grads = self.compute_gradients(losses)
        grads = {ref: g for ref, g in grads.items() if g is not None}
        self.apply_gradients(self.postprocess_gradients(grads))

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
                    losses = {}
                    for mid, d in data.items():
                        idx = splits[mid][j]
                        if len(idx) == 0:
                            continue
                        loss, v_loss, kl = aux_policy_loss(
                            actors[mid], _take(d, idx), old_dist_inputs[mid][idx],
                            critic.value_norm, kl_coeff=kl_coeff, aux_kl=cfg.aux_kl,
                        )
                        self._check_finite(loss, "aux-phase loss", mid)
                        losses[mid] = loss
                        record(mid, "aux_value_loss", v_loss)
                        record(mid, "aux_kl", kl)
                        record(mid, "aux_loss", loss)
                    if losses or synced:
                        self._aux_actor_step(losses, module_ids)

        for _ in range(int(cfg.aux_critic_epochs)):
            splits, num = self._minibatch_splits(data, num_chunks)
            for j in range(num):
                err_sum = torch.zeros(())
                count = torch.zeros(())
                for mid, d in data.items():
                    idx = splits[mid][j]
                    if len(idx) == 0:
                        continue
                    mb_sum, mb_count = critic_error_sum(
                        critic, _take(d, idx), use_huber=cfg.use_huber, huber_delta=cfg.huber_delta)
                    err_sum = err_sum + mb_sum
                    count = count + mb_count
                critic_loss = err_sum / count.clamp(min=1.0)
                self._check_finite(critic_loss, "aux-phase critic loss", CRITIC_MODULE_ID)
                self._gradient_step({CRITIC_MODULE_ID: cfg.vf_loss_coeff * critic_loss})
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
