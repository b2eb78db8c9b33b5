"""The mirror-descent step size t_k of the auxiliary phase (paper IV.C)."""

from __future__ import annotations

import math

MD_ANNEAL_MODES = ("linear", "exponential", "constant")


def md_step_size(
    env_steps: float,
    *,
    t_start: float,
    t_end: float,
    anneal_timesteps: float,
    mode: str = "linear",
) -> float:
    """t_k after ``env_steps`` sampled env steps; the KL weight is 1 / t_k.

    t_k decreases from ``t_start`` to ``t_end`` over ``anneal_timesteps`` env steps
    and stays at ``t_end`` afterwards: early aux phases follow the value target
    freely, late ones mostly keep the policy (paper IV.C).

    - ``"linear"``: straight line from t_start to t_end.
    - ``"exponential"``: geometric interpolation, t_start * (t_end/t_start)^frac,
      which spends more of the budget at small t (a stronger trust region).
    - ``"constant"``: t_start throughout.
    """
    if mode not in MD_ANNEAL_MODES:
        raise ValueError(f"md_anneal must be one of {MD_ANNEAL_MODES}, got {mode!r}.")
    if mode == "constant" or anneal_timesteps <= 0:
        return float(t_start if mode == "constant" else t_end)
    frac = min(max(env_steps / anneal_timesteps, 0.0), 1.0)
    if mode == "linear":
        return float(t_start + frac * (t_end - t_start))
    return float(t_start * math.exp(frac * math.log(t_end / t_start)))
