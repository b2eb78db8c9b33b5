"""Statistics of the paper's tables and figures, on evaluation histories.

A history is one trial's evaluations: env steps and the greedy team return at each.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np
from scipy import stats as sps

#: The paper's tables: mean of the last 10 evaluations of each seed.
LAST_K = 10
#: Significance level of the Welch t-test marking ties with the best.
ALPHA = 0.05


def last_k_mean(returns: Sequence[float], k: int = LAST_K) -> float:
    """Mean of the last ``k`` evaluations (all of them when there are fewer)."""
    values = np.asarray(returns, dtype=float)
    if values.size == 0:
        return float("nan")
    return float(values[-k:].mean())


def window_mean(steps: Sequence[float], values: Sequence[float], point: float,
                k: int = 4) -> float:
    """Mean of ``values`` over the 2k+1 iterations (default 9) around the one nearest
    ``point`` env steps: the studies' "9-iteration means around" a budget.

    NaN where ``point`` lies beyond the logged range by more than one iteration's
    spacing (the median step between iterations): a run that stopped at 400k has no
    value at 2M, and the nearest iteration would pass its last one off as one.
    """
    steps = np.asarray(steps, dtype=float)
    values = np.asarray(values, dtype=float)
    if steps.size == 0:
        return float("nan")
    spacing = float(np.median(np.diff(steps))) if steps.size > 1 else 0.0
    if point < steps[0] - spacing or point > steps[-1] + spacing:
        return float("nan")
    i = int(np.argmin(np.abs(steps - point)))
    return float(values[max(0, i - k):i + k + 1].mean())


def format_cell(value: float, digits: int = 1) -> str:
    """One table cell: the value, or "-" where it is NaN (``window_mean`` past a run's end).

    "nan" in a results table reads as a failed computation; "-" says "no value here".
    """
    return "-" if np.isnan(value) else f"{value:.{digits}f}"


def format_mean_std(values: Sequence[float], digits: int = 1) -> str:
    """"mean ± std" over seeds (sample std, ddof 1); one seed prints its mean alone.

    One seed has no spread to show: "± 0.0" would read as a measured zero spread and
    "± nan" as a failure.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return "-"
    if values.size == 1:
        return f"{values[0]:.{digits}f}"
    return f"{values.mean():.{digits}f} ± {values.std(ddof=1):.{digits}f}"


@dataclass
class Cell:
    """One algorithm on one task: per-seed scores and their summary."""

    algo: str
    scores: List[float]
    mean: float
    std: float
    best: bool = False
    tied_with_best: bool = False
    p_value: float = float("nan")


def compare(scores: Dict[str, Sequence[float]], alpha: float = ALPHA) -> Dict[str, Cell]:
    """Bold and asterisk marks of one task's row.

    The best algorithm has the highest mean score over seeds. Every other algorithm
    is ``tied_with_best`` when Welch's t-test (unequal variances, two-sided) cannot
    reject equal means at level ``alpha``; with fewer than two seeds on either side
    no test is possible and nothing is marked.
    """
    cells = {
        algo: Cell(algo, list(map(float, s)), float(np.mean(s)) if len(s) else float("nan"),
                   float(np.std(s, ddof=1)) if len(s) > 1 else 0.0)
        for algo, s in scores.items()
    }
    valid = [c for c in cells.values() if np.isfinite(c.mean)]
    if not valid:
        return cells
    best = max(valid, key=lambda c: c.mean)
    best.best = True
    for cell in valid:
        if cell is best or len(cell.scores) < 2 or len(best.scores) < 2:
            continue
        if np.std(cell.scores) == 0 and np.std(best.scores) == 0:
            p = 1.0 if cell.mean == best.mean else 0.0
        else:
            p = float(sps.ttest_ind(cell.scores, best.scores, equal_var=False).pvalue)
        cell.p_value = p
        cell.tied_with_best = p >= alpha
    return cells


def confidence_band(curves: Sequence[Sequence[float]], level: float = 0.95
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and a Student-t ``level`` confidence interval across seeds, per point.

    ``curves`` are per-seed sequences of equal length (truncate first). Returns
    (mean, low, high); with one seed the band collapses onto the mean.
    """
    data = np.asarray(curves, dtype=float)
    if data.ndim != 2 or data.shape[0] == 0:
        raise ValueError("confidence_band needs a non-empty [seeds, points] array.")
    mean = data.mean(axis=0)
    n = data.shape[0]
    if n < 2:
        return mean, mean.copy(), mean.copy()
    sem = data.std(axis=0, ddof=1) / np.sqrt(n)
    half = sps.t.ppf(0.5 + level / 2, df=n - 1) * sem
    return mean, mean - half, mean + half


def align(histories: Sequence[Tuple[Sequence[float], Sequence[float]]]
          ) -> Tuple[np.ndarray, np.ndarray]:
    """Per-seed (steps, returns) histories on a common step grid.

    Uses the evaluation points of the shortest history (seeds of one cell run the
    same batch sizes, so their evaluations fall on the same steps) and linear
    interpolation for any seed whose points differ. Returns (steps, [seeds, points]).
    """
    histories = [(np.asarray(s, float), np.asarray(r, float)) for s, r in histories if len(s)]
    if not histories:
        return np.zeros(0), np.zeros((0, 0))
    steps = min((s for s, _ in histories), key=len)
    curves = np.stack([np.interp(steps, s, r) for s, r in histories])
    return steps, curves


def iqm(scores: Sequence[float]) -> float:
    """Interquartile mean (Agarwal et al., 2021): the mean of the middle 50% of the
    scores, trimming a quarter from each end (fractional ends weighted as rliable's
    ``aggregate_iqm`` does with scipy's ``trim_mean``)."""
    values = np.asarray(scores, dtype=float).ravel()
    if values.size == 0:
        return float("nan")
    return float(sps.trim_mean(values, proportiontocut=0.25))


def stratified_bootstrap_ci(scores: np.ndarray, statistic=iqm, reps: int = 2000,
                            level: float = 0.95, seed: int = 0) -> Tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap of
    Agarwal et al. (2021): runs resampled with replacement within each task.

    ``scores``: [runs, tasks] (one column: a plain bootstrap over runs). The
    computation of rliable's ``get_interval_estimates`` (percentile method),
    written out because rliable 1.2 needs arch < 8, which fails to import with the
    pandas 3 that Ray's stack installs.
    """
    data = np.asarray(scores, dtype=float)
    if data.ndim == 1:
        data = data[:, None]
    if data.size == 0:
        return float("nan"), float("nan")
    runs, tasks = data.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    samples = np.take_along_axis(np.broadcast_to(data, (reps, runs, tasks)), picks, axis=1)
    values = np.array([statistic(sample) for sample in samples])
    tail = (1 - level) / 2
    return float(np.quantile(values, tail)), float(np.quantile(values, 1 - tail))
