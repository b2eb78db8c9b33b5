"""MAPPG's auxiliary phase (paper Alg. 1, eq. 6), top to bottom:

1. buffer: the policy-phase train batches kept since the last phase
   (``MAPPGLearner``: observations, GRU states at sequence starts, loss masks, the
   critic rows, and the value targets R of the centralised-critic GAE connector);
2. pi_theta_k: the actors' action distributions on it, fixed for the whole phase;
3. the loss dict (:func:`aux_losses`), one entry per thing the phase trains, each
   with its epochs, the modules it steps, its optimiser step and learning rate:
   ``actor``   V_aux(s) regressed on R plus kl_coeff * KL (:func:`aux_policy_loss`),
   ``critic``  extra epochs of the critic's value loss on the same R;
4. one minibatch loop over that dict;
5. the phase means of what each entry logged.

The paper's ablations are entries of that dict: NV (``aux_critic_epochs=0``) has no
``critic`` entry; NMD (``aux_kl="ppg"``, constant ``md_beta``) is PPG's actor
entry, KL(pi_old || pi_theta) at a fixed beta_clone; NA is both.

The optimiser mechanics (thread shards, several learners, separate or shared Adam)
are the torch learner's; this module says what is trained, on what, in what order.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any, Callable, ContextManager, Dict, List, Optional, Tuple

import torch
import tree

from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.metrics import ALL_MODULES

from rllib_mappg.names import AUX_VALUES, CRITIC_MODULE_ID
from rllib_mappg.torch import distributed
from rllib_mappg.algorithms.mappg.torch.losses import critic_error_sum, critic_loss_mask, mask_count, masked_mean

#: Aux-phase minibatch column: pi_theta_k's action distribution inputs of each row.
OLD_DIST_INPUTS = "mappg_old_dist_inputs"


def aux_policy_loss(
    module,
    batch: Dict[str, Any],
    old_dist_inputs: torch.Tensor,
    value_norm,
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
    when ``batch`` is one thread shard of the minibatch, see ``masked_mean``).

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


@dataclass
class AuxLoss:
    """One entry of the aux phase's loss dict.

    ``terms(minibatch, whole)``: ``{"loss": the scalar to differentiate, "logged":
    {(module id, key): detached term}}`` on ``minibatch``, one thread shard of
    ``whole`` or ``whole`` itself, optionally with ``"checked"`` (terms to check
    that are not all logged; default: the logged ones); means are over ``whole``'s
    steps, so the shards' terms add up. ``checked``: the key whose value must be
    finite, and how the error names it. ``step(loss, grads)``: one optimiser step from the
    loss (one pass) or from the shards' gradients.
    """

    epochs: int
    modules: Callable[[Dict[str, Any]], List[str]]
    terms: Callable[[Dict[str, Any], Dict[str, Any]], Dict[str, Any]]
    checked: Tuple[str, str]
    step: Callable[[Optional[torch.Tensor], Optional[Dict[str, list]], Dict[str, Any]], None]
    learning_rate: Callable[[], ContextManager]


def aux_losses(learner, data: Dict[str, Dict[str, Any]], *, kl_coeff: float,
               module_ids: List[str]) -> Dict[str, AuxLoss]:
    """The aux phase's loss dict for this phase's ``data`` (module id -> buffer)."""
    cfg = learner.config
    critic = learner.module[CRITIC_MODULE_ID].unwrapped()
    actors = {mid: learner.module[mid].unwrapped() for mid in data}

    def actor_terms(mb, whole):
        terms = {mid: aux_policy_loss(
            actors[mid], b, b[OLD_DIST_INPUTS], critic.value_norm, kl_coeff=kl_coeff,
            aux_kl=cfg.aux_kl, count=mask_count(whole[mid][Columns.LOSS_MASK]))
            for mid, b in mb.items()}
        logged = {}
        for mid, (loss, value_loss, kl) in terms.items():
            logged.update({(mid, "aux_value_loss"): value_loss.detach(),
                           (mid, "aux_kl"): kl.detach(), (mid, "aux_loss"): loss.detach()})
        return {"loss": sum(t[0] for t in terms.values()), "logged": logged}

    def critic_terms(mb, whole):
        count = sum((critic_loss_mask(b).float().sum() for b in whole.values()), torch.zeros(()))
        # A shard may hold no critic rows of a module (nothing to pass).
        err_sum = sum((critic_error_sum(critic, b, use_huber=cfg.use_huber,
                                        huber_delta=cfg.huber_delta)[0]
                       for b in mb.values() if mb is whole or critic_loss_mask(b).shape[0]),
                      torch.zeros(()))
        critic_loss = err_sum / count.clamp(min=1.0)
        term = {(CRITIC_MODULE_ID, "aux_critic_loss"): critic_loss.detach()}
        # Checked always, logged only where the minibatch held critic steps.
        return {"loss": cfg.vf_loss_coeff * critic_loss, "checked": term,
                "logged": term if count > 0 else {}}

    entries = {
        "actor": AuxLoss(
            epochs=int(cfg.aux_epochs), modules=list, terms=actor_terms,
            checked=("aux_loss", "aux-phase loss"),
            step=lambda loss, grads, mb: learner.aux_actor_step(loss, module_ids, grads, list(mb)),
            # Every actor this phase steps (with several learners, also those
            # this learner holds no rows of).
            learning_rate=lambda: learner.aux_learning_rate(module_ids)),
        "critic": AuxLoss(
            epochs=int(cfg.aux_critic_epochs), modules=lambda mb: [CRITIC_MODULE_ID],
            terms=critic_terms, checked=("aux_critic_loss", "aux-phase critic loss"),
            step=lambda loss, grads, mb: learner.policy_optimizer_step(loss, grads),
            # Its own Adam, at its policy-phase step size.
            learning_rate=contextlib.nullcontext),
    }
    return {name: entry for name, entry in entries.items() if entry.epochs > 0}


def minibatch_splits(data: Dict[str, Dict[str, Any]], num_chunks: int,
                     size: Optional[int]) -> Tuple[Dict[str, tuple], int]:
    """The same number of random sequence minibatches for every module.

    ``size``: real timesteps per minibatch of each module (padding and bootstrap
    rows excluded; the widest module decides the count, as RLlib's minibatch
    iterator does); None: one buffered iteration per minibatch.
    """
    if size is None:
        num = max(1, num_chunks)
    else:
        steps = max((int(d[Columns.LOSS_MASK].sum()) for d in data.values()), default=0)
        num = max(1, math.ceil(steps / size))
    # Every learner runs as many minibatches as the one with the most data.
    num = distributed.all_reduce_max_int(num)
    rows = {mid: d[Columns.LOSS_MASK].shape[0] for mid, d in data.items()}
    return {mid: torch.randperm(n).tensor_split(num) for mid, n in rows.items()}, num


def run_aux_phase(learner, *, kl_coeff: float) -> Dict[str, Dict[str, float]]:
    """One aux phase on ``learner``'s buffer (then cleared); its means per module."""
    data, num_chunks, module_ids = learner.take_aux_buffer()
    if data is None:
        return {}
    # pi_theta_k. The plain forward pass gives the same ACTION_DIST_INPUTS as
    # compute_aux_outputs (both run the observation branch) without the state
    # branch's second GRU pass, whose V_aux this needs no value of.
    with torch.no_grad():
        for mid, d in data.items():
            d[OLD_DIST_INPUTS] = learner.module[mid].unwrapped().forward_train(
                d)[Columns.ACTION_DIST_INPUTS]
    sums: Dict[Tuple[str, str], float] = {}
    counts: Dict[Tuple[str, str], int] = {}
    for entry in aux_losses(learner, data, kl_coeff=kl_coeff, module_ids=module_ids).values():
        key, what = entry.checked
        with entry.learning_rate():
            for _ in range(entry.epochs):
                splits, num = minibatch_splits(data, num_chunks,
                                               learner.config.aux_phase_minibatch_size)
                for j in range(num):
                    minibatch = {mid: tree.map_structure(lambda x: x[splits[mid][j]], d)
                                 for mid, d in data.items() if len(splits[mid][j])}
                    out, grads = learner.aux_terms_and_gradients(entry, minibatch)
                    for (mid, name), value in out.get("checked", out["logged"]).items():
                        if name == key:
                            learner._check_finite(value, what, mid)
                    for mid_key, value in out["logged"].items():
                        sums[mid_key] = sums.get(mid_key, 0.0) + float(value)
                        counts[mid_key] = counts.get(mid_key, 0) + 1
                    entry.step(out["loss"], grads, minibatch)
    results: Dict[str, Dict[str, float]] = {}
    for (mid, name), total in sums.items():
        results.setdefault(mid, {})[name] = total / counts[(mid, name)]
    results[ALL_MODULES] = {
        "md_beta": float(kl_coeff),
        "aux_num_sequences": float(sum(d[Columns.LOSS_MASK].shape[0] for d in data.values())),
    }
    return results
