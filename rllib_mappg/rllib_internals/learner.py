"""Private state of RLlib's ``Learner`` and ``TorchLearner`` (checked against RLlib 2.61.0).

The MAPPG learner steps its optimisers outside ``Learner.update`` (the aux phase,
the thread shards' summed gradients, the explicit gradient sync of several learners)
and so needs the learner's tables of parameters and optimisers, which RLlib keeps
private.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, List, Optional

if TYPE_CHECKING:
    from ray.rllib.utils.checkpoints import Checkpointable


def params_by_ref(learner) -> Dict[Any, Any]:
    """Every parameter the learner's optimisers step, by RLlib's ``ParamRef``.

    ``Learner._params`` (filled by ``register_optimizer``): the keys
    ``apply_gradients`` expects, in registration order (the gradient sync and the
    thread shards keep that order so several learners reduce the same layout).
    """
    return learner._params


def optimizers(learner) -> List[Any]:
    """Every optimiser registered with the learner (``Learner._optimizer_parameters``'s
    keys; ``get_optimizers_for_module`` gives one module's, not all of them)."""
    return list(learner._optimizer_parameters)


def optimizer_lr(learner, optimizer) -> float:
    """An optimiser's current step size, read as RLlib's lr schedules read it
    (``TorchLearner._get_optimizer_lr``)."""
    return learner._get_optimizer_lr(optimizer)


def set_optimizer_lr(learner, optimizer, lr: float) -> None:
    """Sets an optimiser's step size as RLlib's lr schedules set it
    (``TorchLearner._set_optimizer_lr``), so the next schedule update overrides it
    the same way."""
    learner._set_optimizer_lr(optimizer, lr)


def record_off_policyness(learner, batch) -> None:
    """The ``weights_seq_no`` lag metrics ``TorchLearner._uncompiled_update`` logs
    first; an override of that method must log them too
    (``TorchLearner._compute_off_policyness``)."""
    learner._compute_off_policyness(batch)


def learner_connector(learner) -> Optional[Any]:
    """The learner's connector pipeline (``Learner._learner_connector``; None when the
    config builds none). PPOLearner extends it the same way, through the attribute."""
    return learner._learner_connector


def wants_component(obj: "Checkpointable", name: str, components, not_components) -> bool:
    """Whether ``get_state(components, not_components=...)`` asks for ``name``, by
    RLlib's own rule (``Checkpointable._check_component``, the helper RLlib's own
    ``get_state`` overrides use), so extra state keys select as RLlib's do."""
    return obj._check_component(name, components, not_components)
