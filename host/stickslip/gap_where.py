"""Where a simulation disagrees with its measurement: the "Where" step of the
sim-to-real diagnosis.

Model-agnostic: a run is arrays of measured and simulated outputs on one uniform
time base, plus the inputs that drove both. The residual r = measured - simulated
is localized

* by signal: NRMSE = RMS(r) / RMS(measured - its mean) and the fit index
  100 (1 - NRMSE); the share of each signal in the normalized residual energy;
* by regime, judged from the *measured* regime signal (the bit speed): stick,
  slip, transitions (+-transition_s around a stick <-> slip switch) and steady
  rotation; the time share of each and its share of the residual energy;
* next to the regimes (not exclusive with them): by direction of motion (the
  bit sliding forward or in reverse) and with the drive stalled (its measured
  speed at rest while its input is not 0), with the same shares;
* by frequency band (Welch PSD of r) and by input (input -> residual coherence
  from enough Welch averages, at the frequencies where the input has power);
* by time window (window RMS and a drift test) and by run / set-point;
* with residual tests: whiteness (autocorrelation, Ljung-Box) and input-residual
  cross-correlation, each with its confidence band.

Sensor artefacts of the measured outputs (one-sided spikes, a zero-mean
oscillation at rest; :mod:`stickslip.gap_artefacts`) are reported and left out
of all of the above.

Also the signature helpers the ranking step calls (pure functions):
once_per_rev_amplitude, lag_peak, trend.

Units: time s, frequency Hz, speeds rad/s, forces N; each signal keeps its own
unit in RMS values, shares and correlations are dimensionless.

Example::

    rep = localize([Comparison("r1", 1000.0, measured, simulated, inputs)])
    print("\\n".join(rep.summary()))
    json.dumps(rep.as_dict())
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy import stats
from scipy.ndimage import maximum_filter1d, uniform_filter1d
from scipy.signal import get_window, spectrogram, welch

from .analysis import stuck_intervals
from .gap_artefacts import (ARTEFACT_KINDS, Artefact, artefact_mask, artefacts, mask_artefacts,
                            true_runs)

__all__ = [
    "DEFAULT_BANDS_HZ",
    "DIRECTIONS",
    "REGIMES",
    "STALL",
    "BandGap",
    "Coherence",
    "CrossCorrelation",
    "Comparison",
    "LagPeak",
    "OncePerRev",
    "RegimeGap",
    "RunGap",
    "SignalGap",
    "Trend",
    "WhereReport",
    "Whiteness",
    "direction_masks",
    "lag_peak",
    "localize",
    "once_per_rev_amplitude",
    "regime_masks",
    "stall_mask",
    "trend",
]

#: Mutually exclusive regimes, in the order they claim a sample: a transition
#: sample is not also counted as stick or slip, steady rotation is slip that is
#: far from any stick and nearly constant, "slip" is the rest of the sliding.
REGIMES = ("transition", "stick", "steady", "slip")
#: Directions of motion of the regime signal, next to REGIMES (a forward sample
#: is also slip, steady or a transition); stick samples are in neither.
DIRECTIONS = ("forward", "reverse")
#: The drive stalled: its measured speed at rest while its input is not 0.
STALL = ("stall",)
#: their wording in the summary
_LABELS = {"forward": "forward motion", "reverse": "reverse motion", "stall": "drive stall",
           "spike": "one-sided spike", "rest_oscillation": "zero-mean oscillation at rest"}
#: NaN gaps of up to this many samples (masked spikes) are bridged linearly for
#: the spectra and the residual tests, which need contiguous samples.
BRIDGE_SAMPLES = 5
#: The shortest coherence segment, samples.
MIN_SEGMENT = 64
DEFAULT_BANDS_HZ = ((0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 100.0))


@dataclass(frozen=True)
class Comparison:
    """One run measured and simulated, the unit of the where-analysis (any object
    with these attributes works; :class:`stickslip.gap.GapRun` is the run alone).

    Attributes:
        name: run label.
        rate_hz: uniform sample rate of all arrays, Hz.
        measured, simulated: output signal -> (N,) samples, same keys (e.g.
            "w_motor", "w_rotor1" in rad/s, "force" in N); NaN (e.g. before
            a filter or the simulation has started) is ignored.
        inputs: input -> (N,) samples (e.g. "duty", "force_cmd").
        setpoint: label of the run's operating point, e.g. {"duty": 0.3, "normal_N": 10}.
        regime_signal: measured signal that defines the regimes (bit speed), rad/s;
            None: no regime analysis (the report's regime fields are empty).
        stick_threshold_rad_s: |w| below it is stick; a measured speed never
            reads exactly 0, hence well above the simulation's 1e-3. The drive
            is stalled below it too.
        drive_signal: measured speed of the drive (the motor), rad/s, and
            drive_input: its input (the duty): the stall condition; None or
            absent: none.
        artefacts: the sensor artefacts of ``measured`` when they were found
            before (e.g. by the caller that masked them for a fit); None: found
            here (:func:`artefacts`).
    """

    name: str
    rate_hz: float
    measured: Mapping[str, np.ndarray]
    simulated: Mapping[str, np.ndarray]
    inputs: Mapping[str, np.ndarray] = field(default_factory=dict)
    setpoint: Mapping[str, float] = field(default_factory=dict)
    regime_signal: str | None = "w_rotor1"
    stick_threshold_rad_s: float = 0.05
    drive_signal: str | None = "w_motor"
    drive_input: str | None = "duty"
    artefacts: Sequence[Artefact] | None = None


# ---- results -------------------------------------------------------------------


@dataclass(frozen=True)
class SignalGap:
    """Overall gap of one signal, pooled over runs.

    Attributes:
        rms: residual RMS, unit of the signal.
        nrmse: RMS(r) / RMS(measured - run mean), - (0: perfect, 1: no better
            than the mean).
        fit_percent: 100 (1 - nrmse).
        energy_share: share of this signal in the normalized residual energy
            (sum over signals of nrmse^2 weights), -.
    """

    signal: str
    rms: float
    nrmse: float
    fit_percent: float
    energy_share: float


@dataclass(frozen=True)
class RegimeGap:
    """Residual by regime (axes: signals x regimes): the exclusive REGIMES, or
    the DIRECTIONS or the STALL condition next to them.

    Attributes:
        time_share: (G,) share of the time in each regime, -. The directions
            and the stall leave out the rest of the time (stick; the drive
            running), so their shares do not add up to 1, nor do their energy
            shares.
        rms: (S, G) residual RMS in each regime, unit of the signal (nan: absent).
        energy_share: (S, G) share of each signal's residual energy, rows sum to 1.
        cell_share: (S, G) share of the total normalized residual energy.
        concentrated: per signal, the regime with the highest residual energy per
            unit time relative to the rest of the record, if that contrast reaches
            the concentration ratio; else None (spread over the regimes). For
            the directions: relative to the other direction, when both hold
            the minimum time share.
        overall: the same for the normalized energy of all signals.
    """

    regimes: tuple[str, ...]
    time_share: np.ndarray
    rms: np.ndarray
    energy_share: np.ndarray
    cell_share: np.ndarray
    concentrated: tuple[str | None, ...]
    overall: str | None


@dataclass(frozen=True)
class BandGap:
    """Residual energy by frequency band (signals x bands).

    Attributes:
        bands_hz: (B, 2) [low, high) edges, Hz, clipped at Nyquist.
        share: (S, B) share of each signal's residual mean square in each band
            (the mean, a bias, falls in the lowest band).
        rest_share: (S,) share outside all bands.
        dominant: per signal, the label of the band with the largest share.
        f_hz, psd: (F,) and (S, F) residual PSD pooled over runs, unit^2/Hz.
    """

    bands_hz: np.ndarray
    share: np.ndarray
    rest_share: np.ndarray
    dominant: tuple[str, ...]
    f_hz: np.ndarray
    psd: np.ndarray


@dataclass(frozen=True)
class Coherence:
    """Magnitude-squared coherence input -> residual, pooled over runs: sums over
    Welch segments (Hann, 50 % overlap) as long as gives every run at least half
    of min_averages segments and all runs together min_averages.

    A bin's effective number of averages d = sum|U|^2 sum|R|^2 / sum |U|^2 |R|^2
    over the segments, times Welch's overlap factor: the segments, when input and
    residual have their power spread over them; far fewer at a held input's
    high frequencies, whose power is in the few segments with a step, when the
    residual's is there too (a transient at the steps). For independent signals
    the coherence exceeds c with probability about (1 - c)^(d - 1).

    Attributes:
        f_hz, coherence: (F,) the segment's bins; coherence nan where left out:
            0 Hz, above the last band, where the input has no power (below
            input_floor of its largest) and where d < min_averages / 2.
        averages: (F,) d per bin.
        thresholds: (F,) coherence that independent signals exceed at no kept
            bin with probability alpha (Bonferroni over the kept bins), -.
        peak, peak_hz, threshold: the kept bin most beyond its threshold if
            any is, else the highest: coherence, frequency and threshold.
        significant: peak > threshold (False for a constant input, or no bin
            kept: then peak and threshold are nan).
        bins: the bins kept.
    """

    signal: str
    input: str
    f_hz: np.ndarray
    coherence: np.ndarray
    peak: float
    peak_hz: float
    threshold: float
    significant: bool
    averages: np.ndarray
    thresholds: np.ndarray
    bins: int


@dataclass(frozen=True)
class Whiteness:
    """Residual autocorrelation test (pooled over runs, at test_rate_hz).

    Attributes:
        lags_s: (K,) lags 1..K, s.
        acf: (K,) normalized autocorrelation.
        band: 1.96 / sqrt(N), the 95 % band of a white residual.
        q_stat, p_value: Ljung-Box statistic over the K lags and its chi2(K) p-value.
        fraction_outside: share of the K lags outside the band (0.05 if white).
        white: p_value > alpha.
    """

    signal: str
    lags_s: np.ndarray
    acf: np.ndarray
    band: float
    q_stat: float
    p_value: float
    fraction_outside: float
    white: bool

    @property
    def verdict(self) -> str:
        return "white" if self.white else "not white"


@dataclass(frozen=True)
class CrossCorrelation:
    """Input-residual cross-correlation (pooled over runs, at test_rate_hz).

    Attributes:
        lags_s: (2K+1,) lags, s; positive: the residual follows the input.
        xcorr: normalized cross-correlation at those lags (nan: constant input).
        band: 1.96 / sqrt(N), the classic 95 % band (one of the two white).
        verdict_band: the band the verdict uses: Bonferroni over the 2K+1 lags and
            widened by the two signals' own autocorrelation (Bartlett), so that a
            coloured input and a coloured residual do not look correlated.
        fraction_outside: share of the lags outside ``band``.
        peak_lag_s, peak_value: see lag_peak.
        correlated: |peak_value| > verdict_band.
    """

    signal: str
    input: str
    lags_s: np.ndarray
    xcorr: np.ndarray
    band: float
    verdict_band: float
    fraction_outside: float
    peak_lag_s: float
    peak_value: float
    correlated: bool

    @property
    def verdict(self) -> str:
        if not np.isfinite(self.peak_value):
            return "constant input"
        if not self.correlated:
            return "uncorrelated"
        return f"correlated at lag {self.peak_lag_s * 1e3:.0f} ms"


@dataclass(frozen=True)
class Trend:
    """Monotonic trend of values over time.

    Attributes:
        rho, p_value: Spearman rank correlation with time and its p-value.
        slope_per_s: least-squares slope, unit of the values per s.
        relative_change: slope x time span / mean value, - (0.5: +50 % over the span).
        n: points used.
    """

    rho: float
    p_value: float
    slope_per_s: float
    relative_change: float
    n: int


@dataclass(frozen=True)
class RunGap:
    """Gap of one run / set-point.

    Attributes:
        rms, nrmse: (S,) per signal, as in SignalGap.
        window_t_s: (W,) window centres from the run start, s.
        window_rms: (S, W) residual RMS per window (nan: too few valid samples).
        trends: per signal, trend of window_rms within the run.
        artefacts: the sensor artefacts of its measured outputs (left out of
            all of the above).
    """

    name: str
    setpoint: dict[str, float]
    rms: np.ndarray
    nrmse: np.ndarray
    window_t_s: np.ndarray
    window_rms: np.ndarray
    trends: tuple[Trend, ...]
    artefacts: tuple[Artefact, ...] = ()


@dataclass(frozen=True)
class LagPeak:
    """Peak of a normalized cross-correlation.

    Attributes:
        lag_s: lag of the peak, s (positive: the residual follows the input).
        value: normalized cross-correlation there, -1..1.
        band: 1.96 / sqrt(N).
    """

    lag_s: float
    value: float
    band: float


@dataclass(frozen=True)
class OncePerRev:
    """Residual projected on cos / sin of a rotor angle.

    Attributes:
        amplitude: A of r ~ A cos(angle + phase) + c, unit of the residual.
        phase_rad: phase.
        relative: amplitude / RMS(residual - mean), -.
        p_value: F-test of the two regressors, degrees of freedom reduced by the
            residual's autocorrelation (nan below 2 revolutions).
        n_revolutions: angle span / 2 pi.
    """

    amplitude: float
    phase_rad: float
    relative: float
    p_value: float
    n_revolutions: float


@dataclass(frozen=True)
class WhereReport:
    """Where the gap lies; see localize. Per-signal tuples follow ``signals``;
    per-(signal, input) tuples are signal-major. ``directions`` and ``stall``:
    None when no run has the signals they need."""

    signals: tuple[str, ...]
    inputs: tuple[str, ...]
    rate_hz: float
    test_rate_hz: float
    gaps: tuple[SignalGap, ...]
    regimes: RegimeGap
    directions: RegimeGap | None
    stall: RegimeGap | None
    bands: BandGap
    coherence: tuple[Coherence, ...]
    whiteness: tuple[Whiteness, ...]
    xcorr: tuple[CrossCorrelation, ...]
    trends: tuple[Trend, ...]
    runs: tuple[RunGap, ...]
    alpha: float

    def summary(self) -> list[str]:
        """Short human-readable lines: the main signal first, then per signal
        carrying >= 10 % of the energy: regime, band, tests, drift; the
        directions and the stall; per signal and kind its sensor artefacts;
        last the worst run."""
        order = sorted(range(len(self.signals)), key=lambda i: -self.gaps[i].energy_share)
        top = self.gaps[order[0]]
        others = ", ".join(f"{self.gaps[i].signal} {100 * self.gaps[i].energy_share:.0f} %"
                           for i in order[1:])
        lines = [f"the gap is in {top.signal} ({100 * top.energy_share:.0f} % of the "
                 f"normalized residual energy; NRMSE {top.nrmse:.2f}, fit "
                 f"{top.fit_percent:.0f} %)" + (f"; {others}" if others else "")]
        for i in order:
            if self.gaps[i].energy_share < 0.1 and i != order[0]:
                continue
            lines.append(f"{self.signals[i]}: " + "; ".join(self._signal_parts(i)))
        lines += self._condition_lines() + self._artefact_lines()
        if len(self.runs) > 1:
            j = order[0]
            ranked = sorted(self.runs, key=lambda r: -r.nrmse[j])
            lines.append(f"largest gap in {self.signals[j]} at run {_run_label(ranked[0])}: NRMSE "
                         f"{ranked[0].nrmse[j]:.2f}; smallest at {_run_label(ranked[-1])}: "
                         f"{ranked[-1].nrmse[j]:.2f}")
        return lines

    def signal_summary(self, signal: str) -> str:
        """One signal's line of :meth:`summary` (regime, band, tests, drift),
        whatever its share of the energy."""
        return f"{signal}: " + "; ".join(self._signal_parts(self.signals.index(signal)))

    def _signal_parts(self, i: int) -> list[str]:
        rg, g = self.regimes, self.regimes.concentrated[i]
        if g is None:
            parts = ["spread over the regimes"] if rg.regimes else []
        else:
            k = rg.regimes.index(g)
            parts = [f"concentrated in {g} ({100 * rg.energy_share[i, k]:.0f} % of the energy "
                     f"in {100 * rg.time_share[k]:.0f} % of the time)"]
        for cg in (self.directions, self.stall):
            c = None if cg is None else cg.concentrated[i]
            if c is not None:
                k = cg.regimes.index(c)
                parts.append(f"concentrated in {_LABELS[c]} ({100 * cg.energy_share[i, k]:.0f} % "
                             f"of the energy in {100 * cg.time_share[k]:.0f} % of the time)")
        b = int(np.argmax(self.bands.share[i]))
        rest = float(self.bands.rest_share[i])
        if rest > self.bands.share[i, b]:
            lo, hi = self.bands.bands_hz[0, 0], self.bands.bands_hz[-1, 1]
            parts.append(f"mostly outside {lo:g}-{hi:g} Hz ({100 * rest:.0f} %)")
        else:
            parts.append(f"{self.bands.dominant[i]} band ({100 * self.bands.share[i, b]:.0f} %)")
        wh = self.whiteness[i]
        parts.append(f"residual {wh.verdict} (Ljung-Box p {wh.p_value:.2g}, "
                     f"{100 * wh.fraction_outside:.0f} % of lags outside the band)")
        n_in = len(self.inputs)
        for x in self.xcorr[i * n_in:(i + 1) * n_in]:
            if x.correlated:
                parts.append(f"{x.verdict.replace('correlated', 'correlated with ' + x.input)} "
                             f"(r {x.peak_value:+.2f})")
        for c in self.coherence[i * n_in:(i + 1) * n_in]:
            if c.significant:
                parts.append(f"coherent with {c.input} at {c.peak_hz:.3g} Hz ({c.peak:.2f})")
        tr = self.trends[i]
        if np.isfinite(tr.p_value) and tr.p_value < self.alpha:
            way = "grows" if tr.rho > 0 else "shrinks"
            parts.append(f"drift: residual RMS {way} within runs ({100 * tr.relative_change:+.0f} "
                         f"% over a run, Spearman p {tr.p_value:.2g})")
        return parts

    def _condition_lines(self) -> list[str]:
        """One line: the time share of each direction and of the stall, and per
        signal its residual energy share in each and what concentrates it."""
        cgs = [g for g in (self.directions, self.stall) if g is not None]
        if not cgs:
            return []
        names = " / ".join(n for g in cgs for n in g.regimes)
        time = " / ".join(f"{100 * t:.0f}" for g in cgs for t in g.time_share)
        per = []
        for i, s in enumerate(self.signals):
            shares = " / ".join(f"{100 * e:.0f}" for g in cgs for e in g.energy_share[i])
            conc = [g.concentrated[i] for g in cgs if g.concentrated[i] is not None]
            why = f" (concentrated in {', '.join(conc)})" if conc else ""
            per.append(f"{s} {shares} %{why}")
        return [f"{names} (next to the regimes): {time} % of the time; share of the residual "
                f"energy: " + ", ".join(per)]

    def _artefact_lines(self) -> list[str]:
        """Per signal and kind of sensor artefact: how many, their samples, the runs."""
        found: dict[tuple[str, str], list[tuple[str, Artefact]]] = {}
        for run in self.runs:
            for a in run.artefacts:
                found.setdefault((a.signal, a.kind), []).append((run.name, a))
        lines = []
        for (signal, kind), items in sorted(found.items(), key=lambda kv: (
                self.signals.index(kv[0][0]), ARTEFACT_KINDS.index(kv[0][1]))):
            runs = ", ".join(dict.fromkeys(name for name, _ in items))
            lines.append(f"sensor artefact in {signal}: {len(items)} x {_LABELS[kind]} "
                         f"({sum(a.count for _, a in items)} samples in {runs}; left out of "
                         "the residual)")
        return lines

    def as_dict(self) -> dict[str, Any]:
        """JSON-safe nested dict (arrays as lists, nan / inf as None)."""
        return _jsonable(self)


def _run_label(run: RunGap) -> str:
    sp = ", ".join(f"{k} {v:g}" for k, v in run.setpoint.items())
    return run.name + (f" ({sp})" if sp else "")


def _jsonable(x: Any) -> Any:
    if is_dataclass(x) and not isinstance(x, type):
        out = {f.name: _jsonable(getattr(x, f.name)) for f in fields(x)}
        for name in ("verdict",):
            if hasattr(type(x), name):
                out[name] = getattr(x, name)
        return out
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


# ---- signal helpers ------------------------------------------------------------



def _longest_finite(ok: np.ndarray) -> slice:
    """The longest run of True: spectra and correlations need contiguous samples."""
    runs = true_runs(ok)
    if not runs:
        return slice(0, 0)
    a, b = max(runs, key=lambda ab: ab[1] - ab[0])
    return slice(a, b)


def _bridge(x: np.ndarray, longest: int) -> np.ndarray:
    """x with its inner NaN gaps of at most ``longest`` samples filled linearly."""
    out = x.copy()
    for a, b in true_runs(~np.isfinite(x)):
        if a > 0 and b < x.size and b - a <= longest:
            out[a:b] = np.interp(np.arange(a, b), [a - 1, b], [x[a - 1], x[b]])
    return out


def _n_segments(n: int, nperseg: int) -> int:
    """Welch segments of nperseg samples with 50 % overlap in n samples."""
    return 0 if n < nperseg else (n - nperseg) // (nperseg // 2) + 1


def _coherence_nperseg(lengths: Sequence[int], longest: int, min_averages: int) -> int:
    """The longest power-of-two segment up to ``longest`` that gives every run
    at least min_averages / 2 segments and all runs together min_averages (a
    single segment's coherence is 1 at every bin); 0 when not even MIN_SEGMENT
    samples do."""
    nps = longest
    while nps >= MIN_SEGMENT:
        k = [_n_segments(n, nps) for n in lengths]
        if 2 * min(k) >= min_averages and sum(k) >= min_averages:
            return nps
        nps //= 2
    return 0


def _overlap_factor(nperseg: int, segments: int) -> float:
    """Welch's variance factor of averaging ``segments`` Hann segments with 50 %
    overlap, 1 + 2 (1 - 1/K) rho^2 (rho: the window's overlap correlation):
    segments / factor is their effective number of independent averages."""
    w = get_window("hann", nperseg)
    h = nperseg // 2
    rho = float(w[:-h] @ w[h:] / (w @ w))
    return 1.0 + 2.0 * (1.0 - 1.0 / segments) * rho * rho


def _segment_sums(u: np.ndarray, r: np.ndarray, nperseg: int) -> tuple[np.ndarray, ...]:
    """Over the Welch segments of u and r (Hann, 50 % overlap, each segment's mean
    removed), per bin: the sums of |U|^2, |R|^2, conj(U) R and |U|^2 |R|^2 (the
    pooled spectra of a coherence and its effective number of averages)."""
    kw: dict[str, Any] = {"window": "hann", "nperseg": nperseg, "noverlap": nperseg // 2,
                          "mode": "complex"}
    _, _, U = spectrogram(u, **kw)
    _, _, R = spectrogram(r, **kw)
    pu, pr = np.abs(U) ** 2, np.abs(R) ** 2
    return pu.sum(axis=1), pr.sum(axis=1), (np.conj(U) * R).sum(axis=1), (pu * pr).sum(axis=1)


def _coherence(signal: str, input: str, f: np.ndarray, sums: Sequence[np.ndarray],
               overlap: float, f_max: float, alpha: float, input_floor: float,
               min_averages: int) -> Coherence:
    """Coherence from the segment sums pooled over runs (_segment_sums), with its
    effective averages per bin (``overlap``: effective / actual segments) and
    its thresholds (see Coherence)."""
    uu, rr, ur, uurr = sums
    nan = float("nan")
    band = (f > 0) & (f < f_max)
    top = float(uu[band].max()) if band.any() else 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        d = overlap * uu * rr / uurr
        keep = band & (uu > input_floor * top) & (d >= min_averages / 2)
        bins = int(keep.sum())
        coh = np.where(keep, np.abs(ur) ** 2 / (uu * rr), nan)
        thr = np.where(keep, 1.0 - (alpha / max(bins, 1)) ** (1.0 / (d - 1.0)), nan)
    if not bins:
        return Coherence(signal, input, f, coh, nan, nan, nan, False, d, thr, 0)
    above = coh > thr
    j = int(np.nanargmax(np.where(above, coh / thr, 0.0) if above.any() else coh))
    return Coherence(signal, input, f, coh, float(coh[j]), float(f[j]), float(thr[j]),
                     bool(coh[j] > thr[j]), d, thr, bins)


def _lagged_sums(x: np.ndarray, y: np.ndarray, max_lag: int) -> np.ndarray:
    """sum_t x[t] y[t + k] for k = -max_lag..max_lag (FFT, zero-padded: no wrap)."""
    nfft = 1 << int(math.ceil(math.log2(max(2 * x.size, 2))))
    c = np.fft.irfft(np.conj(np.fft.rfft(x, nfft)) * np.fft.rfft(y, nfft), nfft)
    return np.concatenate([c[nfft - max_lag:], c[:max_lag + 1]])


def _block_mean(x: np.ndarray, q: int) -> np.ndarray:
    """Means of consecutive blocks of q samples: white noise stays exactly white
    (unlike a filter's passband edge), at 1/q of the cost of the tests."""
    n = x.size // q
    return x[:n * q].reshape(n, q).mean(axis=1)


def _inflation(rho_a: np.ndarray, rho_b: np.ndarray) -> float:
    """Bartlett's variance factor of a correlation between two autocorrelated
    series: 1 + 2 sum_k w_k rho_a(k) rho_b(k) over lags k >= 1 (triangular taper
    w_k), at least 1 so that a white series is never made more significant."""
    k = min(rho_a.size, rho_b.size)
    w = 1.0 - np.arange(1, k + 1) / (k + 1)
    return max(1.0, 1.0 + 2.0 * float(np.sum(w * rho_a[:k] * rho_b[:k])))


def _acf(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalized autocorrelation at lags 1..max_lag of a mean-removed series."""
    c = _lagged_sums(x, x, max_lag)[max_lag:]
    return c[1:] / c[0] if c[0] > 0 else np.zeros(max_lag)


def _pick_peak(xc: np.ndarray, lags: np.ndarray) -> int:
    """Index of the peak of a cross-correlation: the largest |value|, except that
    a model-vs-rig delay d gives r ~ y(t - d) - y(t), i.e. a pair of equal and
    opposite extremes at lags 0 and d; then the non-zero one is the delay."""
    a = np.abs(np.nan_to_num(xc))
    i = int(np.argmax(a))
    if lags[i] == 0:
        opp = np.where((lags != 0) & (np.sign(xc) == -np.sign(xc[i])), a, 0.0)
        j = int(np.argmax(opp))
        if opp[j] >= 0.8 * a[i]:
            return j
    return i


# ---- signature helpers (called by the ranking step) ---------------------------------


def lag_peak(input: np.ndarray, residual: np.ndarray, rate_hz: float,
             max_lag_s: float) -> LagPeak:
    """Lag (s) and normalized value of the peak cross-correlation between an input
    and a residual (means removed, NaN samples dropped) over lags -max_lag_s..
    max_lag_s; positive: the residual follows the input (a delay the model lacks
    shows at +delay, see _pick_peak). band: 1.96 / sqrt(N)."""
    u = np.asarray(input, dtype=np.float64)
    r = np.asarray(residual, dtype=np.float64)
    sl = _longest_finite(np.isfinite(u) & np.isfinite(r))
    u, r = u[sl] - u[sl].mean(), r[sl] - r[sl].mean()
    den = math.sqrt(float(u @ u) * float(r @ r))
    band = 1.96 / math.sqrt(max(u.size, 1))
    if den == 0.0:
        return LagPeak(float("nan"), float("nan"), band)
    k = max(0, min(int(round(max_lag_s * rate_hz)), u.size - 1))
    xc = _lagged_sums(u, r, k) / den
    lags = np.arange(-k, k + 1)
    i = _pick_peak(xc, lags)
    return LagPeak(float(lags[i] / rate_hz), float(xc[i]), band)


def once_per_rev_amplitude(residual: np.ndarray, angle_rad: np.ndarray) -> OncePerRev:
    """Once-per-revolution content of a residual (position-dependent friction,
    run-out): least squares r = a cos(angle) + b sin(angle) + c over the finite
    samples, amplitude A = hypot(a, b) and an F-test of (a, b) against the rest
    of the residual, whose degrees of freedom are divided by Bartlett's factor
    (the residual's autocorrelation x the regressors', up to 4 sqrt(N) lags) so
    that a coloured residual does not pass for a signature."""
    r = np.asarray(residual, dtype=np.float64)
    th = np.asarray(angle_rad, dtype=np.float64)
    ok = np.isfinite(r) & np.isfinite(th)
    r, th = r[ok], th[ok]
    n = r.size
    n_rev = float(np.ptp(th) / (2 * math.pi)) if n else 0.0
    X = np.column_stack([np.cos(th), np.sin(th), np.ones(n)])
    beta, *_ = np.linalg.lstsq(X, r, rcond=None)
    e = r - X @ beta
    rss1, rss0 = float(e @ e), float(np.sum((r - r.mean()) ** 2))
    amp = float(math.hypot(beta[0], beta[1]))
    rms = math.sqrt(rss0 / n) if n else float("nan")
    p = float("nan")
    if n_rev >= 2 and rss1 > 0 and n > 10:
        lag = min(n // 4, int(4 * math.sqrt(n)))
        rho_e = _acf(e - e.mean(), lag)
        infl = max(_inflation(rho_e, _acf(X[:, j] - X[:, j].mean(), lag)) for j in (0, 1))
        df2 = max(n / infl - 3.0, 1.0)
        f_stat = ((rss0 - rss1) / 2.0) / (rss1 / (n - 3)) / infl
        p = float(stats.f.sf(f_stat, 2, df2))
    return OncePerRev(amp, float(math.atan2(-beta[1], beta[0])),
                      amp / rms if rms > 0 else float("nan"), p, n_rev)


def trend(residual_window_rms: np.ndarray, t: np.ndarray) -> Trend:
    """Monotonic trend (drift) of window RMS values against their times t (s):
    Spearman's rho and p-value (rank-based: robust to a few outlier windows),
    plus the least-squares slope for its size. Non-finite points are dropped."""
    y = np.asarray(residual_window_rms, dtype=np.float64)
    x = np.asarray(t, dtype=np.float64)
    ok = np.isfinite(y) & np.isfinite(x)
    x, y = x[ok], y[ok]
    nan = float("nan")
    if y.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return Trend(nan, nan, nan, nan, int(y.size))
    rho, p = stats.spearmanr(x, y)
    slope = float(np.polyfit(x, y, 1)[0])
    mean = float(y.mean())
    return Trend(float(rho), float(p), slope,
                 slope * float(np.ptp(x)) / mean if mean != 0 else nan, int(y.size))


# ---- regimes -------------------------------------------------------------------


def regime_masks(
    w: np.ndarray,
    rate_hz: float,
    stick_threshold_rad_s: float = 0.05,
    transition_s: float = 0.02,
    steady_window_s: float = 0.5,
    steady_rtol: float = 0.05,
) -> dict[str, np.ndarray]:
    """Exclusive boolean masks of REGIMES over the samples of the measured bit
    speed w (rad/s); NaN samples are in none.

    stick: |w| < threshold; transition: within +-transition_s of a stick <-> slip
    switch (takes precedence); steady: sliding with no stick within
    +-steady_window_s / 2 and a running std / |running mean| below steady_rtol
    over that window; slip: the other sliding samples."""
    w = np.asarray(w, dtype=np.float64)
    valid = np.isfinite(w)
    idx = np.arange(w.size)
    # fill NaN from the neighbours so the gap makes no fake stick or switch
    wf = np.interp(idx, idx[valid], w[valid]) if valid.any() else np.zeros(w.size)
    stuck = np.abs(wf) < stick_threshold_rad_s
    t = idx / rate_hz
    iv = stuck_intervals(t, stuck)
    starts = np.rint(iv[:, 0] * rate_hz).astype(int)
    ends = np.rint(iv[:, 1] * rate_hz).astype(int) + 1
    switch = np.zeros(w.size, bool)
    switch[starts[starts > 0]] = True
    switch[ends[ends < w.size]] = True
    half = int(round(transition_s * rate_hz))
    trans = maximum_filter1d(switch.astype(np.uint8), 2 * half + 1).astype(bool)
    win = max(3, int(round(steady_window_s * rate_hz)) | 1)
    near_stick = maximum_filter1d(stuck.astype(np.uint8), win).astype(bool)
    mean = uniform_filter1d(wf, win)
    var = np.maximum(uniform_filter1d(wf * wf, win) - mean * mean, 0.0)
    calm = np.sqrt(var) < steady_rtol * np.abs(mean)
    stick = stuck & ~trans
    steady = ~stuck & ~trans & ~near_stick & calm
    slip = ~stuck & ~trans & ~steady
    return {"transition": trans & valid, "stick": stick & valid,
            "steady": steady & valid, "slip": slip & valid}


def direction_masks(w: np.ndarray, stick_threshold_rad_s: float = 0.05) -> dict[str, np.ndarray]:
    """Boolean masks of DIRECTIONS over the samples of the measured bit speed w
    (rad/s): "forward" while it slides forward (w >= threshold), "reverse" while
    it slides backwards (w <= -threshold); stick and NaN samples are in neither.
    Not exclusive with REGIMES (a forward sample is also slip, steady or a
    transition)."""
    w = np.asarray(w, dtype=np.float64)
    return {"forward": w >= stick_threshold_rad_s, "reverse": w <= -stick_threshold_rad_s}


def stall_mask(w_drive: np.ndarray, drive_input: np.ndarray,
               threshold_rad_s: float = 0.05) -> np.ndarray:
    """Samples where the drive is stalled: its measured speed |w_drive| (rad/s)
    below the threshold while its input (the duty) is not 0; NaN samples are not."""
    u = np.asarray(drive_input, dtype=np.float64)
    w = np.asarray(w_drive, dtype=np.float64)
    return (np.abs(w) < threshold_rad_s) & (u != 0) & np.isfinite(u)


# ---- localize ------------------------------------------------------------------


def _band_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g} Hz"


def _concentrated(energy: np.ndarray, time: np.ndarray, min_time: float,
                  ratio: float, names: Sequence[str] = REGIMES) -> str | None:
    """The regime where the residual energy per unit time is highest relative to
    the rest of the record (energy / time inside over energy / time outside), if
    that contrast is >= ratio. Inside over *outside*, not over the mean, so that a
    regime holding most of the time can still be named."""
    if not energy.size:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = energy / time
        outside = (1.0 - energy) / (1.0 - time)
        q = np.where(time >= min_time, np.where(outside > 0, inside / outside, np.inf), 0.0)
    k = int(np.argmax(q))
    return names[k] if q[k] >= ratio else None


def _direction_concentrated(energy: np.ndarray, time: np.ndarray, min_time: float,
                            ratio: float) -> str | None:
    """The direction whose residual energy per unit time is >= ratio times the
    other's (_concentrated within the sliding time), when both hold at least
    min_time of the record: with one direction only there is nothing to compare."""
    if time.size < 2 or time.min() < min_time or energy.sum() <= 0:
        return None
    return _concentrated(energy / energy.sum(), time / time.sum(), 0.0, ratio, DIRECTIONS)


def _partition_gap(names: Sequence[str], sq: np.ndarray, n: np.ndarray, time_share: np.ndarray,
                   res_sq: np.ndarray, dev_sq: np.ndarray,
                   concentrate: Callable[[np.ndarray, np.ndarray], str | None]) -> RegimeGap:
    """The RegimeGap of the residual energy ``sq`` (S, G) over ``n`` (S, G)
    samples in each of ``names``; ``concentrate(energy shares, time shares)``
    names the one that concentrates the gap, or None."""
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sq / n)
        share = np.nan_to_num(sq / res_sq[:, None])
        norm = np.where(dev_sq > 0, 1.0 / dev_sq, 0.0)
    total = float(np.sum(res_sq * norm))
    cell = sq * norm[:, None] / (total if total > 0 else 1.0)
    return RegimeGap(tuple(names), time_share, rms, share, cell,
                     tuple(concentrate(share[s], time_share) for s in range(sq.shape[0])),
                     concentrate(cell.sum(axis=0), time_share))


def _condition_masks(run: Any, measured: Mapping[str, np.ndarray], directions: bool
                     ) -> dict[str, tuple[np.ndarray, int]]:
    """A run's direction masks (if ``directions``) and stall mask (if it has the
    drive's signal and input) from its ``measured`` outputs, each with the
    samples it was judged on."""
    out: dict[str, tuple[np.ndarray, int]] = {}
    if directions:
        w = measured[run.regime_signal]
        out.update({k: (m, int(np.isfinite(w).sum()))
                    for k, m in direction_masks(w, run.stick_threshold_rad_s).items()})
    drive, u = getattr(run, "drive_signal", "w_motor"), getattr(run, "drive_input", "duty")
    if drive in measured and u in run.inputs:
        w = measured[drive]
        ui = np.asarray(run.inputs[u], dtype=np.float64)
        out["stall"] = (stall_mask(w, ui, run.stick_threshold_rad_s),
                        int((np.isfinite(w) & np.isfinite(ui)).sum()))
    return out


def _run_artefacts(run: Any) -> tuple[Artefact, ...]:
    """A run's sensor artefacts as given, else found in its measured outputs
    (its speeds: the drive's and the regime signal)."""
    given = getattr(run, "artefacts", None)
    if given is not None:
        return tuple(given)
    speeds = tuple(s for s in (getattr(run, "drive_signal", "w_motor"), run.regime_signal) if s)
    return tuple(artefacts(run.measured, run.inputs, float(run.rate_hz), speeds=speeds,
                           drive=getattr(run, "drive_input", "duty") or ""))


def localize(
    runs: Sequence[Comparison],
    *,
    transition_s: float = 0.02,
    steady_window_s: float = 0.5,
    steady_rtol: float = 0.05,
    bands_hz: Sequence[tuple[float, float]] = DEFAULT_BANDS_HZ,
    resolution_hz: float = 0.25,
    window_s: float = 1.0,
    max_lag_s: float = 0.2,
    test_rate_hz: float = 250.0,
    alpha: float = 0.01,
    concentration_ratio: float = 2.0,
    min_time_share: float = 0.01,
    min_averages: int = 16,
    input_floor: float = 1e-6,
) -> WhereReport:
    """Localize the residual measured - simulated of ``runs`` (see the module doc).

    Args:
        runs: Comparison-like objects sharing one rate_hz and the same signal keys.
        transition_s, steady_window_s, steady_rtol: regime definitions (regime_masks).
        bands_hz: [low, high) bands, Hz, clipped at Nyquist.
        resolution_hz: Welch bin spacing (one grid for all runs, so spectra pool);
            the coherence's is coarser when the runs are too short for
            min_averages segments of it.
        window_s: time window of the window RMS and drift test, s.
        max_lag_s: largest lag of the whiteness and cross-correlation tests, s.
        test_rate_hz: the tests run on block means down to about this rate (a
            1 kHz residual has ~1 ms structure nobody asks about; this keeps 10 x
            60 s well under a second).
        alpha: significance level of all verdicts.
        concentration_ratio, min_time_share: a regime "concentrates" the gap when
            its residual energy per unit time is >= concentration_ratio times that
            of the rest of the record and it holds at least min_time_share of the time.
            The same for the stall; a direction against the other direction.
        min_averages: coherence segments pooled over the runs, and half of it in
            each run (see Coherence).
        input_floor: coherence bins where the input's power is below this share
            of its largest are left out.

    Each run's sensor artefacts (its ``artefacts``, else :func:`artefacts` of its
    measured outputs) are left out of everything and reported in RunGap.
    """
    if not runs:
        raise ValueError("no runs")
    rate = float(runs[0].rate_hz)
    if any(abs(float(r.rate_hz) - rate) > 1e-9 * rate for r in runs):
        raise ValueError("all runs must share one rate_hz (resample first)")
    signals = tuple(runs[0].measured)
    inputs = tuple(runs[0].inputs)
    for r in runs:
        if set(r.measured) != set(signals) or set(r.simulated) != set(signals):
            raise ValueError(f"run {r.name}: measured and simulated must have the signals "
                             f"{signals}")
        if set(r.inputs) != set(inputs):
            raise ValueError(f"run {r.name}: inputs must be {inputs}")
        if r.regime_signal is not None and r.regime_signal not in r.measured:
            raise ValueError(f"run {r.name}: regime signal {r.regime_signal!r} not measured")
    # regimes only when every run has the signal that defines them
    regime_names = REGIMES if all(r.regime_signal is not None for r in runs) else ()
    S, I, G = len(signals), len(inputs), len(regime_names)
    nyq = rate / 2.0
    bands = np.array([(lo, min(hi, nyq)) for lo, hi in bands_hz if lo < nyq], dtype=np.float64)
    nperseg = 1 << int(round(math.log2(rate / resolution_hz)))
    coh_nps = _coherence_nperseg([len(r.measured[signals[0]]) for r in runs], nperseg,
                                 min_averages)
    q = max(1, int(rate // test_rate_hz))
    t_rate = rate / q
    K = max(1, int(round(max_lag_s * t_rate)))

    # pooled accumulators
    res_sq = np.zeros(S)          # sum r^2
    dev_sq = np.zeros(S)          # sum (m - run mean)^2
    n_valid = np.zeros(S)
    reg_sq = np.zeros((S, G))
    reg_n = np.zeros((S, G))
    time_n = np.zeros(G)
    conds = DIRECTIONS + STALL
    cond_sq = np.zeros((S, len(conds)))
    cond_n = np.zeros((S, len(conds)))
    cond_t = np.zeros(len(conds))          # samples in each condition
    cond_of = np.zeros(len(conds))         # samples it was judged on
    band_e = np.zeros((S, bands.shape[0]))
    total_e = np.zeros(S)
    f_ref = np.fft.rfftfreq(nperseg, 1.0 / rate)
    psd_sum = np.zeros((S, f_ref.size))
    psd_n = np.zeros(S)
    f_coh = np.fft.rfftfreq(coh_nps, 1.0 / rate) if coh_nps else np.zeros(0)
    puu = np.zeros((S, I, f_coh.size))
    prr = np.zeros((S, I, f_coh.size))
    pur = np.zeros((S, I, f_coh.size), dtype=np.complex128)
    puurr = np.zeros((S, I, f_coh.size))
    n_seg = np.zeros((S, I))               # segments, and their effective number
    n_avg = np.zeros((S, I))
    acf_sum = np.zeros((S, K + 1))
    xc_sum = np.zeros((S, I, 2 * K + 1))
    uu_sum = np.zeros((S, I))
    rr_sum = np.zeros((S, I))
    uacf_sum = np.zeros((S, I, K + 1))
    n_test = np.zeros(S)
    n_xtest = np.zeros((S, I))
    pooled_t: list[list[np.ndarray]] = [[] for _ in range(S)]
    pooled_y: list[list[np.ndarray]] = [[] for _ in range(S)]
    run_gaps: list[RunGap] = []
    win = max(1, int(round(window_s * rate)))

    for run in runs:
        # the sensor artefacts count nowhere: not in the residual, nor in the
        # regime signal (its samples there are in no regime)
        found = _run_artefacts(run)
        meas = mask_artefacts(run.measured, artefact_mask(run.measured, found))
        masks, valid = {}, True
        if regime_names:
            masks = regime_masks(meas[run.regime_signal], rate,
                                 run.stick_threshold_rad_s, transition_s, steady_window_s,
                                 steady_rtol)
            valid = np.isfinite(meas[run.regime_signal])
        n = len(meas[signals[0]])
        time_n += [masks[g].sum() for g in regime_names]
        cmasks = _condition_masks(run, meas, bool(regime_names))
        for c, g in enumerate(conds):
            if g in cmasks:
                cond_t[c] += cmasks[g][0].sum()
                cond_of[c] += cmasks[g][1]
        n_w = n // win
        wt = (np.arange(n_w) + 0.5) * win / rate
        r_rms, r_nrmse = np.full(S, np.nan), np.full(S, np.nan)
        w_rms = np.full((S, n_w), np.nan)
        trs = []
        u_all = {k: np.asarray(run.inputs[k], dtype=np.float64) for k in inputs}
        for s, name in enumerate(signals):
            m = meas[name]
            r = m - np.asarray(run.simulated[name], dtype=np.float64)
            ok = np.isfinite(r) & valid
            rv = r[ok]
            if rv.size:
                e, d = float(rv @ rv), float(np.sum((m[ok] - m[ok].mean()) ** 2))
                res_sq[s] += e
                dev_sq[s] += d
                n_valid[s] += rv.size
                r_rms[s] = math.sqrt(e / rv.size)
                r_nrmse[s] = math.sqrt(e / d) if d > 0 else float("nan")
            for k, g in enumerate(regime_names):
                sel = masks[g] & ok
                reg_sq[s, k] += float(np.sum(r[sel] ** 2))
                reg_n[s, k] += sel.sum()
            for c, g in enumerate(conds):
                if g in cmasks:
                    sel = cmasks[g][0] & ok
                    cond_sq[s, c] += float(np.sum(r[sel] ** 2))
                    cond_n[s, c] += sel.sum()
            # windows: RMS where at least half the samples are valid
            rz = np.where(ok, r, 0.0)[:n_w * win].reshape(n_w, win)
            cnt = ok[:n_w * win].reshape(n_w, win).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                w_rms[s] = np.where(cnt >= win / 2, np.sqrt((rz ** 2).sum(axis=1) / cnt), np.nan)
            trs.append(trend(w_rms[s], wt))
            good = np.isfinite(w_rms[s])
            if good.sum() >= 2 and np.median(w_rms[s][good]) > 0:
                pooled_t[s].append(wt[good])
                pooled_y[s].append(w_rms[s][good] / np.median(w_rms[s][good]))
            # spectra on the longest contiguous stretch (masked spikes bridged)
            rf = _bridge(np.where(ok, r, np.nan), BRIDGE_SAMPLES)
            sl = _longest_finite(np.isfinite(rf))
            rs = rf[sl]
            if rs.size >= 16:
                nps = min(nperseg, rs.size)
                f, p = welch(rs, fs=rate, nperseg=nps, detrend=False)
                df = f[1] - f[0]
                total_e[s] += float(p.sum() * df) * rs.size
                for b, (lo, hi) in enumerate(bands):
                    band_e[s, b] += float(p[(f >= lo) & (f < hi)].sum() * df) * rs.size
                psd_sum[s] += np.interp(f_ref, f, p) * rs.size
                psd_n[s] += rs.size
                # residual tests at the reduced rate
                rb = _block_mean(rs, q)
                if rb.size > K + 1:
                    rb = rb - rb.mean()
                    acf_sum[s] += _lagged_sums(rb, rb, K)[K:]
                    n_test[s] += rb.size
            for i, key in enumerate(inputs):
                u = u_all[key]
                sl2 = _longest_finite(np.isfinite(rf) & np.isfinite(u))
                us, rs2 = u[sl2], rf[sl2]
                if us.size < 16 or np.ptp(us) == 0:
                    continue
                if coh_nps and us.size >= coh_nps:
                    uu, rr, ur, uurr = _segment_sums(us, rs2, coh_nps)
                    puu[s, i] += uu
                    prr[s, i] += rr
                    pur[s, i] += ur
                    puurr[s, i] += uurr
                    k_seg = _n_segments(us.size, coh_nps)
                    n_seg[s, i] += k_seg
                    n_avg[s, i] += k_seg / _overlap_factor(coh_nps, k_seg)
                ub, rb2 = _block_mean(us, q), _block_mean(rs2, q)
                if ub.size > K + 1:
                    ub, rb2 = ub - ub.mean(), rb2 - rb2.mean()
                    xc_sum[s, i] += _lagged_sums(ub, rb2, K)
                    uu_sum[s, i] += float(ub @ ub)
                    rr_sum[s, i] += float(rb2 @ rb2)
                    uacf_sum[s, i] += _lagged_sums(ub, ub, K)[K:]
                    n_xtest[s, i] += ub.size
        run_gaps.append(RunGap(run.name, dict(getattr(run, "setpoint", None) or {}), r_rms,
                               r_nrmse, wt, w_rms, tuple(trs), found))

    with np.errstate(invalid="ignore", divide="ignore"):
        nrmse = np.sqrt(res_sq / dev_sq)
        norm_e = np.where(dev_sq > 0, res_sq / dev_sq, 0.0)
        e_share = norm_e / norm_e.sum() if norm_e.sum() > 0 else np.zeros(S)
        gaps = tuple(SignalGap(signals[s], float(np.sqrt(res_sq[s] / n_valid[s])),
                               float(nrmse[s]), float(100 * (1 - nrmse[s])), float(e_share[s]))
                     for s in range(S))
        time_share = time_n / time_n.sum()
        cond_share = cond_t / cond_of
    regimes = _partition_gap(regime_names, reg_sq, reg_n, time_share, res_sq, dev_sq,
                             lambda e, t: _concentrated(e, t, min_time_share,
                                                        concentration_ratio, regime_names))
    dr, st = slice(0, len(DIRECTIONS)), slice(len(DIRECTIONS), len(conds))
    directions = (_partition_gap(DIRECTIONS, cond_sq[:, dr], cond_n[:, dr], cond_share[dr],
                                 res_sq, dev_sq, lambda e, t: _direction_concentrated(
                                     e, t, min_time_share, concentration_ratio))
                  if regime_names and cond_of[0] > 0 else None)
    stall = (_partition_gap(STALL, cond_sq[:, st], cond_n[:, st], cond_share[st], res_sq, dev_sq,
                            lambda e, t: _concentrated(e, t, min_time_share,
                                                       concentration_ratio, STALL))
             if cond_of[st].all() else None)

    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.nan_to_num(band_e / total_e[:, None])
        psd_mean = psd_sum / np.maximum(psd_n, 1.0)[:, None]
    labels = [_band_label(lo, hi) for lo, hi in bands]
    band_gap = BandGap(bands, share, np.clip(1.0 - share.sum(axis=1), 0.0, 1.0),
                       tuple(labels[int(np.argmax(share[s]))] for s in range(S)), f_ref,
                       psd_mean)

    with np.errstate(invalid="ignore", divide="ignore"):
        overlap = np.where(n_seg > 0, n_avg / n_seg, 1.0)
    coh_list = [_coherence(signals[s], inputs[i], f_coh,
                           (puu[s, i], prr[s, i], pur[s, i], puurr[s, i]), float(overlap[s, i]),
                           float(bands[-1, 1]), alpha, input_floor, min_averages)
                for s in range(S) for i in range(I)]

    lags_s = np.arange(1, K + 1) / t_rate
    white_list = []
    rho_r = np.zeros((S, K))
    for s in range(S):
        N = n_test[s]
        c0 = acf_sum[s, 0]
        rho = acf_sum[s, 1:] / c0 if c0 > 0 else np.zeros(K)
        rho_r[s] = rho
        band = 1.96 / math.sqrt(max(N, 1.0))
        qst = float(N * (N + 2) * np.sum(rho ** 2 / np.maximum(N - np.arange(1, K + 1), 1)))
        p = float(stats.chi2.sf(qst, K)) if c0 > 0 else float("nan")
        white_list.append(Whiteness(signals[s], lags_s, rho, band, qst, p,
                                    float(np.mean(np.abs(rho) > band)), bool(p > alpha)))

    xlags = np.arange(-K, K + 1)
    z_bonf = float(stats.norm.ppf(1 - alpha / (2 * xlags.size)))
    xc_list = []
    for s in range(S):
        for i in range(I):
            N = n_xtest[s, i]
            den = math.sqrt(uu_sum[s, i] * rr_sum[s, i])
            band = 1.96 / math.sqrt(max(N, 1.0))
            if den == 0.0:
                nan = float("nan")
                xc_list.append(CrossCorrelation(signals[s], inputs[i], xlags / t_rate,
                                                np.full(xlags.size, nan), band, nan, nan, nan,
                                                nan, False))
                continue
            xc = xc_sum[s, i] / den
            rho_u = uacf_sum[s, i, 1:] / uacf_sum[s, i, 0]
            vband = z_bonf * math.sqrt(_inflation(rho_u, rho_r[s]) / N)
            j = _pick_peak(xc, xlags)
            xc_list.append(CrossCorrelation(
                signals[s], inputs[i], xlags / t_rate, xc, band, vband,
                float(np.mean(np.abs(xc) > band)), float(xlags[j] / t_rate), float(xc[j]),
                bool(abs(xc[j]) > vband)))

    pooled = tuple(trend(np.concatenate(pooled_y[s]), np.concatenate(pooled_t[s]))
                   if pooled_y[s] else trend(np.empty(0), np.empty(0)) for s in range(S))
    return WhereReport(signals, inputs, rate, t_rate, gaps, regimes, directions, stall, band_gap,
                       tuple(coh_list), tuple(white_list), tuple(xc_list), pooled,
                       tuple(run_gaps), alpha)
