"""Analysis of one run: steady state, stick-slip regime, severity, bifurcation
points, limit cycle, Poincare section, PSD and frequency response.

Numpy arrays in, frozen dataclasses out. Time in s, speeds in rad/s, angles in
rad, frequencies in Hz unless a name says rad/s. The limit-cycle metrics
themselves (severity, stick fraction, period, crossings) come from
:mod:`stickslip.metrics`; this module decides *where* to apply them and what
they mean.

Example::

    t0 = steady_state_start(t, w_bit)
    ss = classify_stick_slip(t, w_bit, t_start=t0)
    ss.regime, ss.stick_fraction, ss.period_s
    sp = psd(t[t >= t0], w_bit[t >= t0]); sp.peaks_hz
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.signal import csd, find_peaks, welch

from . import metrics

__all__ = [
    "DEFAULT_SEVERITY_LIMIT",
    "BifurcationPoints",
    "FrequencyResponse",
    "Orbit",
    "PoincareSection",
    "Regime",
    "SeverityAssessment",
    "Spectrum",
    "StickSlip",
    "accepted",
    "assess_severity",
    "bifurcation_points",
    "classify_stick_slip",
    "frf",
    "limit_cycle_orbit",
    "poincare_section",
    "psd",
    "steady_state_start",
    "stuck_intervals",
]

#: Severity (w_max - w_min) / (2 w_mean) above which a set-point is not accepted.
#: A user choice (the reference's own value is not known here): any stick-slip
#: cycle (w_min = 0, w_max >= w_mean) has a severity of at least 0.5.
DEFAULT_SEVERITY_LIMIT = 0.5


def _steady(t: np.ndarray, y: np.ndarray, t_start: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) from t_start on; the whole record when t_start is None (the caller
    has already cut it, or wants all of it)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t_start is None:
        return t, y
    sel = t >= t_start
    return t[sel], y[sel]


# ---- steady state ----------------------------------------------------------


def _segments(t: np.ndarray, y: np.ndarray, window_s: float | None,
              min_cycles: int) -> np.ndarray:
    """Segment boundaries (s): the cycles between upward crossings of the mean of
    the record's second half when there are at least ``min_cycles`` of them (a
    whole cycle's mean does not beat with the phase), else fixed windows of
    ``window_s`` (default 1/50 of the record) ending at the last sample, the
    first one partial."""
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    tc = metrics.crossing_times(t, y, level=float(y[half].mean()))
    if tc.size > min_cycles:
        return tc
    win = float(window_s) if window_s is not None else (t[-1] - t[0]) / 50
    edges = (t[-1] - win * np.arange(int((t[-1] - t[0]) // win) + 1))[::-1]
    # an aperiodic signal has no cycle to cut: the leading partial window counts
    return np.concatenate([[t[0]], edges]) if edges[0] > t[0] else edges


def steady_state_start(
    t: np.ndarray,
    y: np.ndarray,
    rtol: float = 0.02,
    ref_fraction: float = 0.25,
    window_s: float | None = None,
    min_cycles: int = 8,
) -> float | None:
    """Start time (s) from which y(t) is stationary, or None if it never settles.

    The record is cut into segments: its cycles (see _segments) or, for an
    aperiodic signal, windows of ``window_s``. The segments of the last
    ``ref_fraction`` of the record are the reference; it must itself be
    stationary (the two halves of it have mean, min and max within ``tol``),
    else None (a drift). A segment is settled when its mean, minimum and maximum
    each lie within ``tol`` of the range those take over the reference segments
    (so period-k and quasi-periodic orbits settle too); tol = rtol * max(|mean|,
    max - min) of the reference. The result is the start of the earliest
    segment of the trailing run of settled ones. A drift slower than tol per
    half of the reference counts as settled: rtol sets what "steady" means.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.size < 16 or t[-1] <= t[0]:
        return None
    edges = _segments(t, y, window_s, min_cycles)
    if edges.size < 3:
        return None
    idx = np.searchsorted(t, edges)
    stats = np.array([(y[a:b].mean(), y[a:b].min(), y[a:b].max()) if b > a else (np.nan,) * 3
                      for a, b in zip(idx[:-1], idx[1:])])
    t_ref = t[-1] - ref_fraction * (t[-1] - t[0])
    ref = edges[:-1] >= t_ref
    if ref.sum() < 2:
        return None
    yr = y[idx[np.argmax(ref)]:idx[-1]]
    scale = max(abs(float(yr.mean())), float(np.ptp(yr)), np.finfo(float).tiny)
    tol = rtol * scale
    # drift check on whole segments (a cut through a cycle would bias the mean)
    rs = stats[ref]
    a, b = rs[: rs.shape[0] // 2], rs[rs.shape[0] // 2 :]
    halves = np.array([[x[:, 0].mean(), x[:, 1].min(), x[:, 2].max()] for x in (a, b)])
    if np.any(np.abs(halves[0] - halves[1]) > tol):
        return None
    lo = np.nanmin(stats[ref], axis=0) - tol
    hi = np.nanmax(stats[ref], axis=0) + tol
    ok = np.all((stats >= lo) & (stats <= hi), axis=1)
    bad = np.flatnonzero(~ok)
    first_ok = int(bad[-1]) + 1 if bad.size else 0
    return float(edges[first_ok])


# ---- stick-slip --------------------------------------------------------------


class Regime(str, Enum):
    """What the bit (rotor 1) does in steady state."""

    STEADY = "steady_rotation"
    OSCILLATION = "torsional_oscillation"  # speed oscillates, never sticks
    STICK_SLIP = "stick_slip"
    BACKWARD = "backward_rotation"  # stick-slip with reversal (w < 0)
    STUCK = "stuck"  # held for the whole window


@dataclass(frozen=True)
class StickSlip:
    """Stick-slip detection over a steady window.

    Attributes:
        regime: see Regime.
        stuck_intervals_s: (k, 2) start and end times of the stick phases, s.
        stick_fraction: fraction of the window stuck, -.
        n_stick_phases: number of stick phases (k).
        n_cycles: window length / period, - (nan if aperiodic).
        stick_phases_per_cycle: n_stick_phases / n_cycles, - (1 for plain stick-slip).
        period_s: limit-cycle period from the speed peaks, s.
        severity: (w_max - w_min) / (2 w_mean), -.
        w_mean_rad_s, w_min_rad_s, w_max_rad_s: bit speed over the window, rad/s.
        backward_fraction: fraction of the window turning backward, -.
    """

    regime: Regime
    stuck_intervals_s: np.ndarray
    stick_fraction: float
    n_stick_phases: int
    n_cycles: float
    stick_phases_per_cycle: float
    period_s: float
    severity: float
    w_mean_rad_s: float
    w_min_rad_s: float
    w_max_rad_s: float
    backward_fraction: float


def stuck_intervals(t: np.ndarray, stuck: np.ndarray) -> np.ndarray:
    """(k, 2) [start, end] times (s) of the runs of True in the boolean ``stuck``
    (end: the last stuck sample)."""
    t = np.asarray(t, dtype=np.float64)
    m = np.concatenate([[0], np.asarray(stuck, dtype=np.int8), [0]])
    d = np.diff(m)
    first, last = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return np.column_stack([t[first], t[last]]) if first.size else np.empty((0, 2))


def classify_stick_slip(
    t: np.ndarray,
    w: np.ndarray,
    t_start: float | None = None,
    threshold_rad_s: float = 1e-3,
    stuck: np.ndarray | None = None,
    oscillation_limit: float = 0.05,
    backward_rtol: float = 0.01,
) -> StickSlip:
    """Stick phases and regime of the bit speed w(t) from t_start on.

    A sample is stuck when |w| < threshold_rad_s, or where the boolean ``stuck``
    (same length as t) says so: measured speeds from edge timing never read
    exactly 0, so a recording passes a mask from its encoder counts instead.
    Regime, first match: always stuck -> STUCK; w below -max(threshold,
    backward_rtol |w_mean|) -> BACKWARD; any stick phase -> STICK_SLIP;
    severity > oscillation_limit -> OSCILLATION; else STEADY.
    """
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    sel = np.ones(t.size, bool) if t_start is None else t >= t_start
    tw, ww = t[sel], w[sel]
    st = (np.abs(ww) < threshold_rad_s) if stuck is None else np.asarray(stuck, bool)[sel]
    lc = metrics.limit_cycle(tw, ww, fraction=1.0, stick_threshold=threshold_rad_s)
    intervals = stuck_intervals(tw, st)
    duration = float(tw[-1] - tw[0]) if tw.size > 1 else 0.0
    n_cycles = duration / lc.period if np.isfinite(lc.period) and lc.period > 0 else float("nan")
    back_level = -max(threshold_rad_s, backward_rtol * abs(lc.w_mean))
    backward = ww < back_level
    stick_fraction = float(st.mean()) if st.size else float("nan")
    if st.size and st.all():
        regime = Regime.STUCK
    elif backward.any():
        regime = Regime.BACKWARD
    elif intervals.shape[0]:
        regime = Regime.STICK_SLIP
    elif np.isfinite(lc.severity) and lc.severity > oscillation_limit:
        regime = Regime.OSCILLATION
    else:
        regime = Regime.STEADY
    return StickSlip(
        regime=regime,
        stuck_intervals_s=intervals,
        stick_fraction=stick_fraction,
        n_stick_phases=int(intervals.shape[0]),
        n_cycles=n_cycles,
        stick_phases_per_cycle=intervals.shape[0] / n_cycles if n_cycles > 0 else float("nan"),
        period_s=lc.period,
        severity=lc.severity,
        w_mean_rad_s=lc.w_mean,
        w_min_rad_s=lc.w_min,
        w_max_rad_s=lc.w_max,
        backward_fraction=float(backward.mean()) if backward.size else float("nan"),
    )


# ---- severity ----------------------------------------------------------------


@dataclass(frozen=True)
class SeverityAssessment:
    """Severity (w_max - w_min) / (2 w_mean) of the bit speed in steady state
    and its verdict against the acceptance limit (accepted: severity <= limit)."""

    severity: float
    limit: float
    accepted: bool
    w_mean_rad_s: float
    w_min_rad_s: float
    w_max_rad_s: float


def accepted(severity: np.ndarray, limit: float = DEFAULT_SEVERITY_LIMIT) -> np.ndarray:
    """Boolean array: severity <= limit (nan, e.g. a bit that does not turn: False)."""
    s = np.asarray(severity, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(s) & (s <= limit)


def assess_severity(
    t: np.ndarray, w: np.ndarray, t_start: float | None = None,
    limit: float = DEFAULT_SEVERITY_LIMIT,
) -> SeverityAssessment:
    """Severity of w(t) from t_start on (the whole record if None), with verdict."""
    tw, ww = _steady(t, w, t_start)
    lc = metrics.limit_cycle(tw, ww, fraction=1.0)
    return SeverityAssessment(lc.severity, float(limit), bool(accepted(lc.severity, limit)),
                              lc.w_mean, lc.w_min, lc.w_max)


# ---- bifurcation points and Poincare sections ----------------------------------


@dataclass(frozen=True)
class BifurcationPoints:
    """What one set-point contributes to a bifurcation diagram.

    Attributes:
        maxima_rad_s, minima_rad_s: local extrema of the bit speed in the steady
            window, rad/s (one value each, the speed, for a steady rotation).
        poincare_rad_s: bit speed at the upward crossings of the section signal
            through its mean, rad/s (empty without a section signal).
    """

    maxima_rad_s: np.ndarray
    minima_rad_s: np.ndarray
    poincare_rad_s: np.ndarray


def bifurcation_points(
    t: np.ndarray,
    w: np.ndarray,
    t_start: float | None = None,
    section: np.ndarray | None = None,
    prominence: float = 0.05,
    hysteresis: float = 0.1,
) -> BifurcationPoints:
    """Extrema of w and Poincare samples of w on the section ``section`` = its mean
    (upward), e.g. the shaft twist, from t_start on.

    ``prominence`` (fraction of max - min) keeps noise ripples out; a signal whose
    range is below 1e-9 of its level is a steady rotation: one point, its mean.
    Flat stick phases (w = 0 over many samples) count as one minimum each."""
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    sel = np.ones(t.size, bool) if t_start is None else t >= t_start
    ww = w[sel]
    span = float(np.ptp(ww)) if ww.size else 0.0
    if ww.size < 3 or span <= 1e-9 * max(abs(float(ww.mean())), 1.0):
        one = np.array([float(ww.mean())]) if ww.size else np.empty(0)
        poincare = one.copy() if section is not None else np.empty(0)
        return BifurcationPoints(one, one.copy(), poincare)
    hi, _ = find_peaks(ww, prominence=prominence * span)
    lo, _ = find_peaks(-ww, prominence=prominence * span)
    poincare = np.empty(0)
    if section is not None:
        ps = poincare_section(t[sel], np.asarray(section, float)[sel], ww[:, None],
                              hysteresis=hysteresis)
        poincare = ps.points[:, 0]
    return BifurcationPoints(ww[hi], ww[lo], poincare)


@dataclass(frozen=True)
class PoincareSection:
    """Samples of chosen states where the section signal crosses its level.

    Attributes:
        t_s: crossing times, s (linearly interpolated between samples).
        points: (k, m) the m states at those times (linear interpolation).
        spread: (m,) standard deviation of each state over the points.
        relative_spread: max over states of spread / (max - min of that state
            over the window), -: ~0 for a period-1 orbit; for a period-k,
            quasi-periodic or chaotic one, how far apart its crossings lie
            relative to the size of the whole orbit.
    """

    t_s: np.ndarray
    points: np.ndarray
    spread: np.ndarray
    relative_spread: float


def poincare_section(
    t: np.ndarray,
    section: np.ndarray,
    states: np.ndarray,
    level: float | None = None,
    direction: int = +1,
    hysteresis: float = 0.1,
    t_start: float | None = None,
) -> PoincareSection:
    """States (R, m) sampled at the crossings of ``section`` (R,) through ``level``
    (default its mean), upward (direction +1) or downward (-1), from t_start on.

    The crossings are those of metrics.crossing_times (with hysteresis, so
    noise around the level does not multiply them)."""
    t = np.asarray(t, dtype=np.float64)
    sec = np.asarray(section, dtype=np.float64)
    x = np.asarray(states, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    if direction not in (1, -1):
        raise ValueError("direction must be +1 (upward) or -1 (downward)")
    if t_start is not None:
        sel = t >= t_start
        t, sec, x = t[sel], sec[sel], x[sel]
    lev = None if level is None else direction * float(level)
    tc = metrics.crossing_times(t, direction * sec, hysteresis, lev)
    pts = np.column_stack([np.interp(tc, t, x[:, j]) for j in range(x.shape[1])]) \
        if tc.size else np.empty((0, x.shape[1]))
    spread = pts.std(axis=0) if tc.size else np.full(x.shape[1], np.nan)
    ranges = np.ptp(x, axis=0) if x.size else np.full(x.shape[1], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(ranges > 0, spread / ranges, 0.0)
    return PoincareSection(tc, pts, spread, float(np.nanmax(rel)) if tc.size else float("nan"))


# ---- phase plane ---------------------------------------------------------------


@dataclass(frozen=True)
class Orbit:
    """The last cycles of a trajectory in a phase plane (x, w).

    Attributes:
        t_s, x, w: the samples of the last n_cycles cycles (x: twist or angle,
            rad; w: speed, rad/s), from one upward mean-crossing of w to another.
        period_s: mean period from those crossings, s (nan: no cycle found, the
            arrays then hold the whole window).
        n_cycles: cycles returned.
    """

    t_s: np.ndarray
    x: np.ndarray
    w: np.ndarray
    period_s: float
    n_cycles: int


def limit_cycle_orbit(
    t: np.ndarray, x: np.ndarray, w: np.ndarray, n_cycles: int = 3,
    t_start: float | None = None, hysteresis: float = 0.1,
) -> Orbit:
    """The last ``n_cycles`` complete cycles of (x, w), cut at upward crossings
    of w through its mean over the window (metrics.crossing_times)."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    if t_start is not None:
        sel = t >= t_start
        t, x, w = t[sel], x[sel], w[sel]
    tc = metrics.crossing_times(t, w, hysteresis)
    if tc.size < 2:
        return Orbit(t, x, w, float("nan"), 0)
    k = min(int(n_cycles), tc.size - 1)
    a, b = tc[-1 - k], tc[-1]
    sel = (t >= a) & (t <= b)
    return Orbit(t[sel], x[sel], w[sel], float((b - a) / k), k)


# ---- spectra -------------------------------------------------------------------


def _uniform(t: np.ndarray, *ys: np.ndarray) -> tuple[float, list[np.ndarray]]:
    """Sample rate (Hz) and the signals on a uniform grid: resampled linearly
    when the spacing varies by more than 0.1 % (lost frames in a recording)."""
    t = np.asarray(t, dtype=np.float64)
    if t.size < 8:
        raise ValueError("need at least 8 samples for a spectrum")
    dt = np.diff(t)
    step = float(np.median(dt))
    if step <= 0:
        raise ValueError("time must increase")
    out = [np.asarray(y, dtype=np.float64) for y in ys]
    if np.max(np.abs(dt - step)) > 1e-3 * step:
        grid = np.arange(t[0], t[-1], step)
        out = [np.interp(grid, t, y) for y in out]
    return 1.0 / step, out


def _nperseg(n: int, nperseg: int | None) -> int:
    """Default segment: the largest power of two giving >= 8 half-overlapping
    segments (variance down by ~8) but at least 256 samples."""
    if nperseg is not None:
        return min(int(nperseg), n)
    return min(n, max(256, 2 ** int(math.floor(math.log2(max(n / 4.5, 1.0))))))


def _peaks(f: np.ndarray, power: np.ndarray, ok: np.ndarray, n_peaks: int,
           rel_height: float, prominence_db: float) -> np.ndarray:
    """Frequencies of the ``n_peaks`` largest local maxima of a power-like
    spectrum where ``ok``: above rel_height x the largest, standing at least
    prominence_db above the surrounding valleys (estimation ripples do not);
    refined by a parabola through the dB values of the three bins around each
    (exact for a Gaussian-shaped peak); ascending."""
    db = 10.0 * np.log10(np.maximum(power, 1e-300))
    db = np.where(ok, db, db[ok].min() if ok.any() else 0.0)
    if not ok.any():
        return np.empty(0)
    top = float(db[ok].max())
    idx, _ = find_peaks(db, height=top + 10.0 * math.log10(rel_height), prominence=prominence_db)
    idx = idx[(idx > 0) & (idx < f.size - 1)]
    idx = idx[ok[idx - 1] & ok[idx] & ok[idx + 1]]  # no edges of a masked band
    idx = idx[np.argsort(db[idx])[::-1][:n_peaks]]
    a, b, c = db[idx - 1], db[idx], db[idx + 1]
    den = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.clip(np.where(den != 0, 0.5 * (a - c) / den, 0.0), -0.5, 0.5)
    return np.sort(f[idx] + d * (f[1] - f[0]))


@dataclass(frozen=True)
class Spectrum:
    """Welch power spectral density.

    Attributes:
        f_hz: frequencies, Hz.
        psd: one-sided PSD, (unit of y)^2 / Hz.
        resolution_hz: bin spacing fs / nperseg, Hz.
        peaks_hz: the main peak frequencies, ascending, Hz (parabolic refinement).
    """

    f_hz: np.ndarray
    psd: np.ndarray
    resolution_hz: float
    peaks_hz: np.ndarray


def psd(
    t: np.ndarray, y: np.ndarray, nperseg: int | None = None, n_peaks: int = 5,
    rel_height: float = 1e-4, prominence_db: float = 6.0,
) -> Spectrum:
    """Welch PSD of y(t) (Hann window, half overlap, mean removed per segment)
    and its peaks (DC excluded; see _peaks for rel_height and prominence_db)."""
    fs, (yy,) = _uniform(t, y)
    nseg = _nperseg(yy.size, nperseg)
    f, p = welch(yy, fs=fs, nperseg=nseg, detrend="constant")
    return Spectrum(f, p, float(fs / nseg),
                    _peaks(f, p, f > 0, n_peaks, rel_height, prominence_db))


@dataclass(frozen=True)
class FrequencyResponse:
    """H1 estimate of the frequency response from u to y.

    Attributes:
        f_hz: frequencies, Hz.
        h: complex H1 = Pxy / Pxx, (unit of y) / (unit of u).
        coherence: magnitude-squared coherence, 0..1.
        resolution_hz: bin spacing, Hz.
        peaks_hz: resonance frequencies (local maxima of |H| where the
            coherence >= min_coherence), ascending, Hz.
    """

    f_hz: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    resolution_hz: float
    peaks_hz: np.ndarray


def frf(
    t: np.ndarray, u: np.ndarray, y: np.ndarray, nperseg: int | None = None,
    min_coherence: float = 0.5, n_peaks: int = 5, rel_height: float = 1e-4,
    prominence_db: float = 3.0,
) -> FrequencyResponse:
    """H1 frequency response u -> y from a (noise) excitation, with coherence.

    Linear detrending per segment keeps the drift of a free chain's rigid-body
    mode out of the low bins."""
    fs, (uu, yy) = _uniform(t, u, y)
    nseg = _nperseg(uu.size, nperseg)
    f, pxx = welch(uu, fs=fs, nperseg=nseg, detrend="linear")
    _, pxy = csd(uu, yy, fs=fs, nperseg=nseg, detrend="linear")
    _, pyy = welch(yy, fs=fs, nperseg=nseg, detrend="linear")
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(pxx > 0, pxy / pxx, np.nan)
        coh = np.where((pxx > 0) & (pyy > 0), np.abs(pxy) ** 2 / (pxx * pyy), 0.0)
    gain2 = np.nan_to_num(np.abs(h) ** 2)
    peaks = _peaks(f, gain2, (f > 0) & (coh >= min_coherence), n_peaks, rel_height,
                   prominence_db)
    return FrequencyResponse(f, h, coh, float(fs / nseg), peaks)
