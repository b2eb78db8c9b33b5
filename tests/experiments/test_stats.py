import numpy as np
import pytest
from scipy import stats as sps

from rllib_mappg.experiments.stats import (
    align,
    compare,
    confidence_band,
    format_mean_std,
    last_k_mean,
    window_mean,
)


def test_last_k_mean_uses_the_last_ten_evaluations():
    returns = list(range(1, 16))  # 1..15
    assert last_k_mean(returns) == pytest.approx(np.mean(range(6, 16)))  # 6..15
    assert last_k_mean([4.0, 6.0]) == 5.0
    assert np.isnan(last_k_mean([]))


def test_welch_marks_clear_winner_and_tie():
    scores = {
        "MAPPG": [10.0, 10.5, 9.5, 10.2, 9.8],
        "MAPPO": [0.0, 0.5, -0.5, 0.2, -0.2],      # far below: not tied
        "MAPPG-NV": [9.0, 11.0, 10.4, 8.9, 10.1],  # noisy, overlapping: tied
    }
    cells = compare(scores)
    assert cells["MAPPG"].best and not cells["MAPPG"].tied_with_best
    assert not cells["MAPPO"].tied_with_best and cells["MAPPO"].p_value < 1e-6
    assert cells["MAPPG-NV"].tied_with_best
    expected_p = sps.ttest_ind(scores["MAPPG-NV"], scores["MAPPG"], equal_var=False).pvalue
    assert cells["MAPPG-NV"].p_value == pytest.approx(expected_p)
    assert cells["MAPPO"].std == pytest.approx(np.std(scores["MAPPO"], ddof=1))


def test_welch_p_by_hand():
    a, b = [1.0, 2.0, 3.0], [2.0, 4.0, 6.0, 8.0]
    va, vb = np.var(a, ddof=1) / 3, np.var(b, ddof=1) / 4
    t = (np.mean(a) - np.mean(b)) / np.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 3)
    p = 2 * sps.t.sf(abs(t), df)
    cells = compare({"x": a, "y": b})
    assert cells["y"].best and cells["x"].p_value == pytest.approx(p)
    assert cells["x"].tied_with_best == (p >= 0.05)


def test_single_seed_gets_no_test():
    cells = compare({"a": [1.0], "b": [2.0]})
    assert cells["b"].best and not cells["a"].tied_with_best and np.isnan(cells["a"].p_value)


def test_format_mean_std_by_hand():
    # -10, -12, -14: mean -12, sample std sqrt((4 + 0 + 4) / 2) = 2.
    assert format_mean_std([-10.0, -12.0, -14.0]) == "-12.0 ± 2.0"
    assert format_mean_std([-425.71]) == "-425.7"  # one seed: no spread to show, not "± 0.0"
    assert format_mean_std([1.0, 2.0], digits=2) == "1.50 ± 0.71"
    assert format_mean_std([]) == "-"


def test_window_mean_by_hand_and_nan_past_the_run():
    steps = [1000 * (i + 1) for i in range(20)]  # 1k..20k, one iteration per 1k
    values = [float(i) for i in range(20)]
    assert window_mean(steps, values, 10_000) == pytest.approx(np.mean(range(5, 14)))  # 9 around index 9
    assert window_mean(steps, values, 10_400) == pytest.approx(np.mean(range(5, 14)))  # nearest is 10k
    assert window_mean(steps, values, 1_000) == pytest.approx(np.mean(range(0, 5)))    # clipped at the start
    assert window_mean(steps, values, 20_900) == pytest.approx(np.mean(range(15, 20)))  # within one spacing
    assert window_mean(steps, values, 2, k=0) == 0.0
    # Past the last iteration by more than one spacing: no value, not the last one.
    assert np.isnan(window_mean(steps, values, 22_000))
    assert np.isnan(window_mean(steps[:4], values[:4], 2_000_000))
    assert np.isnan(window_mean([], [], 1_000))


def test_confidence_band_is_student_t_interval():
    curves = [[1.0, 2.0], [3.0, 2.0], [5.0, 2.0]]
    mean, low, high = confidence_band(curves)
    half = sps.t.ppf(0.975, 2) * np.std([1, 3, 5], ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(mean, [3.0, 2.0])
    np.testing.assert_allclose(low, [3.0 - half, 2.0])
    np.testing.assert_allclose(high, [3.0 + half, 2.0])
    m1, l1, h1 = confidence_band([[1.0, 2.0]])
    np.testing.assert_allclose(l1, m1) and np.testing.assert_allclose(h1, m1)


def test_align_interpolates_onto_the_shortest_grid():
    steps, curves = align([([0, 10, 20], [0.0, 1.0, 2.0]), ([0, 20], [0.0, 4.0])])
    np.testing.assert_allclose(steps, [0, 20])
    np.testing.assert_allclose(curves, [[0.0, 2.0], [0.0, 4.0]])


def test_iqm_by_hand():
    from rllib_mappg.experiments.stats import iqm

    # Four scores: the middle two, 2 and 3, whatever the outliers.
    assert iqm([1, 2, 3, 4]) == 2.5 and iqm([-100, 2, 3, 10]) == 2.5
    # Eight scores: the middle four.
    assert iqm([0, 1, 2, 3, 4, 5, 6, 100]) == pytest.approx((2 + 3 + 4 + 5) / 4)
    assert np.isnan(iqm([]))


def test_stratified_bootstrap_resamples_runs_within_tasks():
    from rllib_mappg.experiments.stats import iqm, stratified_bootstrap_ci

    same = np.full((5, 2), 3.0)
    assert stratified_bootstrap_ci(same) == (3.0, 3.0)
    scores = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    low, high = stratified_bootstrap_ci(scores, reps=500)
    assert scores.min() <= low < iqm(scores) < high <= scores.max()
    assert stratified_bootstrap_ci(scores, reps=500) == (low, high)  # seeded
    # Within-task resampling: a statistic of each column alone never mixes tasks.
    first = stratified_bootstrap_ci(scores, statistic=lambda s: s[:, 0].max(), reps=200)
    assert 1.0 <= first[0] <= first[1] <= 4.0
