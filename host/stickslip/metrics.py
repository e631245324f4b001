"""Limit-cycle metrics of a speed time series (numpy, uniform or not).

Used to compare the C model and the reference: period (from refined peak
times of the speed, or from upward crossings of the mean with hysteresis),
amplitude, severity (w_max - w_min) / (2 w_mean) and stick fraction, all over a
steady-state window.

Peaks of one cycle are at least half a period apart: a measured speed (the
firmware's edge-timing estimate is quantised) has flat tops whose ripple gives
several maxima a few ms apart, often of exactly equal height, so each has the
full prominence and a prominence threshold alone counts them all. The
limit-cycle period from the mean crossings with hysteresis (the band, 10 % of
the range, is far above such ripple) sets that minimum separation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

__all__ = [
    "LimitCycle",
    "crossing_times",
    "limit_cycle",
    "peak_times",
    "period_from_crossings",
    "period_from_peaks",
    "relative_difference",
    "severity",
    "steady_window",
    "stick_fraction",
]


@dataclass(frozen=True)
class LimitCycle:
    """Metrics of a (presumed periodic) speed signal over a window.

    Attributes:
        period: mean period from peak times, s (nan with fewer than 2 peaks).
        period_std: standard deviation of the individual periods, s.
        period_crossings: mean period from upward crossings of the mean, s.
        amplitude: mean over cycles of (peak - cycle minimum) / 2, rad/s.
        w_mean, w_min, w_max: over the window, rad/s (w_max from refined peaks).
        severity: (w_max - w_min) / (2 w_mean), - (nan if w_mean <= 0).
        stick_fraction: fraction of the window with |w| < stick_threshold, -.
        n_cycles: number of complete cycles (peaks - 1).
        peak_times, peak_values: refined peaks, s and rad/s.
    """

    period: float
    period_std: float
    period_crossings: float
    amplitude: float
    w_mean: float
    w_min: float
    w_max: float
    severity: float
    stick_fraction: float
    n_cycles: int
    peak_times: np.ndarray
    peak_values: np.ndarray


def steady_window(
    t: np.ndarray, w: np.ndarray, t_start: float | None = None, fraction: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """The part of (t, w) after t_start, or the last ``fraction`` of the record."""
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if t_start is None:
        t_start = t[0] + (1.0 - fraction) * (t[-1] - t[0])
    sel = t >= t_start
    return t[sel], w[sel]


def peak_times(
    t: np.ndarray, w: np.ndarray, prominence: float = 0.5, min_separation: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of the main maxima of w, refined by a parabola through
    the three samples around each (``prominence``: fraction of max - min).
    Of maxima closer than ``min_separation`` (s, as samples of the median step)
    only the highest counts."""
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    span = float(np.ptp(w)) if w.size else 0.0
    if w.size < 3 or span == 0.0:
        return np.empty(0), np.empty(0)
    distance = max(1.0, min_separation / float(np.median(np.diff(t))))
    idx, _ = find_peaks(w, prominence=prominence * span, distance=distance)
    idx = idx[(idx > 0) & (idx < w.size - 1)]
    y0, y1, y2 = w[idx - 1], w[idx], w[idx + 1]
    den = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(den != 0.0, 0.5 * (y0 - y2) / den, 0.0)
    d = np.clip(d, -0.5, 0.5)
    # local sample spacing (uniform or not)
    dt = np.where(d >= 0.0, t[idx + 1] - t[idx], t[idx] - t[idx - 1])
    return t[idx] + d * dt, y1 - 0.25 * (y0 - y2) * d


def period_from_peaks(
    t: np.ndarray, w: np.ndarray, prominence: float = 0.5, hysteresis: float = 0.1
) -> tuple[float, float, int]:
    """(mean period, std of periods, number of periods) from refined peak times,
    at least half the crossings' period apart (see the module docstring)."""
    tp, _ = peak_times(t, w, prominence, _separation(period_from_crossings(t, w, hysteresis)))
    if tp.size < 2:
        return float("nan"), float("nan"), 0
    d = np.diff(tp)
    return float((tp[-1] - tp[0]) / (tp.size - 1)), float(d.std()), int(d.size)


def crossing_times(
    t: np.ndarray, w: np.ndarray, hysteresis: float = 0.1, level: float | None = None
) -> np.ndarray:
    """Times of upward crossings of ``level`` (default: the mean) that came from
    below level - band and reach level + band (band = hysteresis * (max - min)),
    linearly interpolated at the level."""
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if w.size < 2:
        return np.empty(0)
    lev = float(w.mean()) if level is None else float(level)
    band = hysteresis * float(np.ptp(w))
    out = []
    armed = False
    last_below = -1
    for i in range(w.size):
        if w[i] < lev - band:
            armed = True
        if w[i] < lev:
            last_below = i
        elif armed and w[i] > lev + band and last_below >= 0:
            j = last_below  # w[j] < lev <= w[j+1]
            f = (lev - w[j]) / (w[j + 1] - w[j])
            out.append(t[j] + f * (t[j + 1] - t[j]))
            armed = False
    return np.asarray(out)


def period_from_crossings(t: np.ndarray, w: np.ndarray, hysteresis: float = 0.1) -> float:
    tc = crossing_times(t, w, hysteresis)
    if tc.size < 2:
        return float("nan")
    return float((tc[-1] - tc[0]) / (tc.size - 1))


def _separation(period_crossings: float) -> float:
    """The peaks' minimum separation: half the crossings' period (0 without one)."""
    return 0.5 * period_crossings if np.isfinite(period_crossings) else 0.0


def severity(w: np.ndarray) -> float:
    """(w_max - w_min) / (2 w_mean); nan when the mean is not positive."""
    w = np.asarray(w, dtype=np.float64)
    mean = float(w.mean())
    return float(np.ptp(w)) / (2.0 * mean) if mean > 0 else float("nan")


def stick_fraction(w: np.ndarray, threshold: float = 1e-3) -> float:
    """Fraction of samples with |w| < threshold (time fraction for uniform sampling)."""
    w = np.asarray(w, dtype=np.float64)
    return float(np.mean(np.abs(w) < threshold)) if w.size else float("nan")


def limit_cycle(
    t: np.ndarray,
    w: np.ndarray,
    t_start: float | None = None,
    fraction: float = 0.5,
    stick_threshold: float = 1e-3,
    prominence: float = 0.5,
    hysteresis: float = 0.1,
) -> LimitCycle:
    """All metrics of w(t) over the steady-state window (see steady_window)."""
    tw, ww = steady_window(t, w, t_start, fraction)
    period_crossings = period_from_crossings(tw, ww, hysteresis)
    tp, wp = peak_times(tw, ww, prominence, _separation(period_crossings))
    if tp.size >= 2:
        period = float((tp[-1] - tp[0]) / (tp.size - 1))
        period_std = float(np.diff(tp).std())
        amps = []
        for a, b, peak in zip(tp[:-1], tp[1:], wp[1:]):
            seg = ww[(tw > a) & (tw < b)]
            if seg.size:
                amps.append(0.5 * (peak - float(seg.min())))
        amplitude = float(np.mean(amps)) if amps else float("nan")
    else:
        period = period_std = amplitude = float("nan")
    w_max = float(max(ww.max(), wp.max())) if wp.size else float(ww.max())
    w_min = float(ww.min())
    w_mean = float(ww.mean())
    return LimitCycle(
        period=period,
        period_std=period_std,
        period_crossings=period_crossings,
        amplitude=amplitude,
        w_mean=w_mean,
        w_min=w_min,
        w_max=w_max,
        severity=(w_max - w_min) / (2.0 * w_mean) if w_mean > 0 else float("nan"),
        stick_fraction=stick_fraction(ww, stick_threshold),
        n_cycles=max(int(tp.size) - 1, 0),
        peak_times=tp,
        peak_values=wp,
    )


def relative_difference(a: float, b: float) -> float:
    """|a - b| / |b|."""
    return abs(a - b) / abs(b)
