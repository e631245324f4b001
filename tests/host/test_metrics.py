"""Limit-cycle metrics on signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip import metrics


def stick_slip_signal(t: np.ndarray, period: float, peak: float, stick: float) -> np.ndarray:
    """Zero for the first `stick` fraction of each period, then a half sine."""
    ph = (t / period) % 1.0
    slip = np.clip((ph - stick) / (1 - stick), 0, 1)
    return np.where(ph < stick, 0.0, peak * np.sin(np.pi * slip))


def test_metrics_of_a_synthetic_stick_slip_cycle() -> None:
    t = np.arange(0, 50, 1e-3)
    w = stick_slip_signal(t, 0.37, 6.0, 0.3)
    lc = metrics.limit_cycle(t, w, t_start=10.0)
    assert lc.period == pytest.approx(0.37, rel=1e-5)
    assert lc.period_crossings == pytest.approx(0.37, rel=1e-4)
    assert lc.amplitude == pytest.approx(3.0, rel=1e-4)
    assert lc.w_max == pytest.approx(6.0, rel=1e-5) and lc.w_min == 0.0
    mean = 6.0 * 0.7 * 2 / np.pi
    assert lc.w_mean == pytest.approx(mean, rel=2e-3)
    assert lc.severity == pytest.approx(6.0 / (2 * mean), rel=2e-3)
    assert lc.stick_fraction == pytest.approx(
        0.3, abs=5e-3
    )  # + the zero samples at the ends of a slip
    assert lc.n_cycles >= 100 and lc.period_std < 1e-5


def test_period_with_noise_and_hysteresis() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0, 20, 2e-3)
    w = 2 + np.sin(2 * np.pi * t / 0.8) + 0.02 * rng.standard_normal(t.size)
    assert metrics.period_from_crossings(t, w) == pytest.approx(0.8, rel=2e-3)
    p, _, n = metrics.period_from_peaks(t, w)
    assert p == pytest.approx(0.8, rel=5e-3) and n >= 20
    assert metrics.severity(w) == pytest.approx(0.5, rel=0.1)  # noise widens max - min


def test_degenerate_signals() -> None:
    t = np.linspace(0, 1, 100)
    lc = metrics.limit_cycle(t, np.ones_like(t))
    assert np.isnan(lc.period) and lc.n_cycles == 0 and lc.severity == 0.0
    assert metrics.stick_fraction(np.zeros(10)) == 1.0
    assert np.isnan(metrics.severity(-np.ones(5)))
