import pytest

from rllib_mappg import MAPPGConfig
from rllib_mappg.schedules import md_step_size


def t(steps, mode="linear"):
    return md_step_size(steps, t_start=1.0, t_end=0.1, anneal_timesteps=1000, mode=mode)


def test_linear_schedule_end_points_and_middle():
    assert t(0) == pytest.approx(1.0)
    assert t(500) == pytest.approx(0.55)
    assert t(1000) == pytest.approx(0.1)
    assert t(5000) == pytest.approx(0.1)  # stays at t_end


def test_exponential_schedule_is_geometric():
    assert t(0, "exponential") == pytest.approx(1.0)
    assert t(500, "exponential") == pytest.approx(0.1**0.5)
    assert t(1000, "exponential") == pytest.approx(0.1)


def test_constant_schedule():
    assert t(800, "constant") == pytest.approx(1.0)


def test_unknown_mode_names_the_valid_ones():
    with pytest.raises(ValueError, match="linear"):
        t(0, "cosine")


def test_md_beta_is_inverse_step_size_and_ppg_uses_beta_clone():
    cfg = MAPPGConfig().training(md_t_start=1.0, md_t_end=0.25, md_anneal_timesteps=100)
    assert cfg.md_beta(0) == pytest.approx(1.0)
    assert cfg.md_beta(100) == pytest.approx(4.0)
    assert cfg.md_beta(50) == pytest.approx(1 / 0.625)
    ppg = MAPPGConfig().training(aux_kl="ppg", beta_clone=0.7)
    assert ppg.md_beta(0) == ppg.md_beta(10**9) == pytest.approx(0.7)
