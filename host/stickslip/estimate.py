"""Parameter estimation of the rig model from recordings.

Two families, as a lab would use them:

* empirical methods on single experiments: static torque against twist
  (stiffness), free decay (frequency and damping ratio), motor step response
  (gain and time constant); each a least-squares fit with its confidence
  interval;
* nonlinear least squares of the rig model (sim_c through the binding) over
  several experiments at once: chosen parameters, bounds, residuals of the
  motor and rotor-1 speeds as the encoders measure them, confidence intervals
  from the Jacobian, widened by the residuals' autocorrelation (the residuals
  of a dynamic model are not white), and the fit index 100 (1 - NRMSE) on
  runs not used for fitting.

Runs (:class:`FitRun`) come from a rig recording of ``stickslip run`` or from
the virtual rig (:mod:`stickslip.virtual_rig`). The model input is the duty
and the measured pad force; the outputs are the encoder angles, turned into
speeds over a short window on both sides (measurement and simulation alike,
so the window's smoothing cancels).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy import optimize, stats

from .sim import Model, ParameterError, RigParams, SimSettings

#: Parameters fitted by default: the motor constant, the inertias at the ends,
#: the soft shaft's stiffness and the pad's kinetic friction. Shaft damping is
#: weakly identifiable from forced runs (the pad's Stribeck slope competes with
#: it): take it from a free decay (:func:`free_decay`) or add "c_shaft2".
DEFAULT_PARAMS = ("motor_Ke", "J_motor", "J_rotor1", "k_shaft2", "fric.mu_c")
#: Default bounds, as factors of the starting value.
BOUND_FACTORS = (0.2, 5.0)
CHANNELS = ("w_motor", "w_rotor1")


class EstimateError(ValueError):
    """Bad input to an estimator: names the argument and what is allowed."""


# ---- runs ------------------------------------------------------------------------------


@dataclass
class FitRun:
    """One experiment prepared for fitting, sampled uniformly at ``rate_hz``.

    ``duty``: the model's drive input (-1..1); ``normal``: pad normal force as
    measured, N; ``theta_motor``, ``theta_rotor1``: encoder angles, rad.

    How well the force is known, for the intervals of :func:`fit` (the force
    is a model input, so its errors are not in the output residuals):
    ``force_lsb_n``, the sensor's resolution, N; ``force_noise_n``, the
    standard deviation of one raw reading's noise, N; ``force_smooth``, the
    samples ``normal`` was averaged over; ``force_segment``, when the force
    is held per segment (a label per sample, -1 where the brake is released),
    ``normal`` is each segment's mean reading.
    """

    name: str
    rate_hz: float
    duty: np.ndarray
    normal: np.ndarray
    theta_motor: np.ndarray
    theta_rotor1: np.ndarray
    force_lsb_n: float = 0.0
    force_noise_n: float = 0.0
    force_smooth: int = 1
    force_segment: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.duty)
        for f in ("normal", "theta_motor", "theta_rotor1"):
            if len(getattr(self, f)) != n:
                raise EstimateError(f"run {self.name!r}: {f} has {len(getattr(self, f))} "
                                    f"samples, duty has {n}")

    @property
    def t(self) -> np.ndarray:
        return np.arange(len(self.duty)) / self.rate_hz

    @classmethod
    def from_virtual(cls, name: str, run: Any, force: str = "segments",
                     force_smooth_s: float = 0.05, settle_s: float = 0.1) -> "FitRun":
        """From a :class:`~stickslip.virtual_rig.VirtualRigRun`; the force input
        as :func:`force_input` makes it, segments = stretches of constant servo
        command."""
        # the ADC truncates: a reading k stands for k + 1/2 counts
        reading = (np.asarray(run.force_adc, float) + 0.5) * run.force_gain
        servo = np.asarray(run.servo_us, float)
        released = servo < run.servo_contact_us
        label = np.concatenate([[0], np.cumsum(np.diff(servo) != 0)])
        normal, k, seg = force_input(reading, released, label, run.rate_hz, force, force_smooth_s,
                                     settle_s)
        return cls(name, float(run.rate_hz), np.asarray(run.duty, float), normal,
                   run.angle("motor"), run.angle("rotor1"), float(run.force_gain),
                   reading_noise(reading, ~released), k, seg)

    @classmethod
    def from_recording(cls, name: str, rec: Any, force: str = "segments",
                       force_smooth_s: float = 0.05, settle_s: float = 0.3) -> "FitRun":
        """From a rig recording (``stickslip run``): telemetry counts, applied
        duty (q15) and force reading; segments = the schedule's set-points (its
        "setpoint" events), the brake released where the servo is at its
        release pulse; the sample rate from the board's timestamps."""
        d = rec.data
        params = rec.header.get("params", {})
        cpr_m = float(params.get("CPR_MOTOR", 2048))
        cpr_r = float(params.get("CPR_ROTOR", 2048))
        gain = float(params.get("FORCE_GAIN", 0.05))
        t = np.asarray(d["t_us"], dtype=np.float64) * 1e-6
        if len(t) < 3:
            raise EstimateError(f"recording {rec.path}: {len(t)} samples, need at least 3")
        dt = np.diff(t)
        rate = 1.0 / float(np.median(dt))
        if np.any(np.abs(dt * rate - 1.0) > 0.01):
            raise EstimateError(f"recording {rec.path}: frames were lost or the rate changed; "
                                "fitting needs uniform samples (split the run at the gaps)")
        reading = np.asarray(d["force"], float) + 0.5 * gain   # truncating ADC, as above
        released = np.asarray(d["servo_us"]) <= float(params.get("SERVO_MIN_US", 1000))
        label = np.zeros(len(t), dtype=np.int64)
        for e in rec.events:
            if e.get("kind") == "setpoint" and 0 < int(e.get("row", 0)) < len(t):
                label[int(e["row"]):] += 1
        normal, k, seg = force_input(reading, released, label, rate, force, force_smooth_s,
                                     settle_s)
        return cls(name, rate, np.asarray(d["duty"], float) / 32767.0, normal,
                   (np.asarray(d["count_motor"], float) + 0.5) * 2 * np.pi / cpr_m,
                   (np.asarray(d["count_rotor"], float) + 0.5) * 2 * np.pi / cpr_r,
                   gain, reading_noise(reading, ~released), k, seg)


def force_input(reading: np.ndarray, released: np.ndarray, label: np.ndarray, rate_hz: float,
                how: str, smooth_s: float, settle_s: float
                ) -> tuple[np.ndarray, int, np.ndarray | None]:
    """The model's normal-force input from force readings, N: 0 where the brake
    is released (a load cell near its rail reads noise, not force); elsewhere
    ``how = "segments"``: the mean reading of each segment (a label per sample)
    after ``settle_s``, or ``"smoothed"``: a moving average over ``smooth_s``.
    Raw readings would feed their noise into the model as input noise.
    Returns (normal, samples averaged, segment labels or None)."""
    if how not in ("segments", "smoothed"):
        raise EstimateError(f"force = {how!r}: allowed 'segments' or 'smoothed'")
    if how == "smoothed":
        normal = smooth(reading, rate_hz, smooth_s)
        normal[released] = 0.0
        return normal, max(1, round(smooth_s * rate_hz)), None
    label = np.where(released, -1, label)
    normal = np.zeros(len(reading))
    skip = round(settle_s * rate_hz)
    n_used = []
    for k in np.unique(label[label >= 0]):
        idx = np.flatnonzero(label == k)
        use = idx[skip:] if len(idx) > 2 * skip else idx
        normal[idx] = reading[use].mean()
        n_used.append(len(use))
    return normal, int(min(n_used)) if n_used else 1, label


def reading_noise(x: np.ndarray, where: np.ndarray) -> float:
    """Noise of single readings, from successive differences (robust: the
    median absolute difference, so that set-point steps do not count)."""
    d = np.diff(x)[where[1:] & where[:-1]]
    if len(d) < 10:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def smooth(x: np.ndarray, rate_hz: float, span_s: float) -> np.ndarray:
    """Centred moving average over ``span_s`` (edges: the shorter window)."""
    k = max(1, int(round(span_s * rate_hz)))
    if k == 1:
        return x.copy()
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(len(x))
    lo = np.clip(i - k // 2, 0, len(x))
    hi = np.clip(i - k // 2 + k, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


def window_speed(theta: np.ndarray, window: int, rate_hz: float) -> np.ndarray:
    """Mean speed over the last ``window`` samples, rad/s: (theta[k] -
    theta[k - window]) / (window / rate); the first ``window`` samples are NaN."""
    w = np.full(len(theta), np.nan)
    w[window:] = (theta[window:] - theta[:-window]) * (rate_hz / window)
    return w


def window_mean(w: np.ndarray, window: int) -> np.ndarray:
    """The same window applied to sampled speeds (trapezoid over the window)."""
    n = len(w)
    c = np.concatenate([[0.0], np.cumsum(w)])
    out = np.full(n, np.nan)
    # at k = window..n-1: sum of w[k-window+1 .. k-1] + (w[k-window] + w[k]) / 2
    inner = c[window:n] - c[1:n - window + 1]
    out[window:] = (inner + 0.5 * (w[:n - window] + w[window:])) / window
    return out


# ---- parameters ------------------------------------------------------------------------


def get_param(p: RigParams, name: str) -> float:
    obj: Any = p
    for part in name.split("."):
        if not hasattr(obj, part):
            raise EstimateError(f"parameter {name!r}: no such field of {type(p).__name__} "
                                "(names as in stickslip.sim.RigParams, e.g. fric.mu_c)")
        obj = getattr(obj, part)
    if not isinstance(obj, (int, float)):
        raise EstimateError(f"parameter {name!r} is not a number")
    return float(obj)


def with_params(p: RigParams, values: dict[str, float], tie_kt: bool = True) -> RigParams:
    """A copy of ``p`` with ``values`` set (motor_Kt follows motor_Ke when tied:
    in SI units they are one constant)."""
    q = dataclasses.replace(p, fric=dataclasses.replace(p.fric))
    for name, v in values.items():
        parts = name.split(".")
        obj: Any = q
        for part in parts[:-1]:
            obj = getattr(obj, part)
        setattr(obj, parts[-1], float(v))
    if tie_kt and "motor_Ke" in values:
        q.motor_Kt = float(values["motor_Ke"])
    return q


# ---- simulation of a run ---------------------------------------------------------------


def simulate_run(p: RigParams, run: FitRun, h: float = 1e-4) -> dict[str, np.ndarray]:
    """The rig model fed the run's inputs, sampled like the run: speeds of the
    motor and rotor 1 after each sample (rad/s), and the stick flag."""
    every = round(1.0 / (run.rate_hz * h))
    if every < 1 or abs(every * h * run.rate_hz - 1.0) > 1e-9:
        raise EstimateError(f"h = {h:g} s: allowed a step that divides the run's sample period "
                            f"1/{run.rate_hz:g} s")
    m = Model(p, SimSettings(h=h), precision="double")
    normal = np.clip(run.normal, 0.0, float(p.normal_max))
    w, stuck = m.run_inputs(run.duty, normal, every)
    return {"w_motor": w[:, 0], "w_rotor1": w[:, -1], "stuck": stuck}


def measured_speeds(run: FitRun, window: int) -> dict[str, np.ndarray]:
    return {"w_motor": window_speed(run.theta_motor, window, run.rate_hz),
            "w_rotor1": window_speed(run.theta_rotor1, window, run.rate_hz)}


def simulated_speeds(p: RigParams, run: FitRun, window: int, h: float) -> dict[str, np.ndarray]:
    s = simulate_run(p, run, h)
    # the speed sampled at k is the state after sample k's inputs: the window
    # over samples k-window..k matches theta[k] - theta[k-window] of the encoder
    return {c: window_mean(s[c], window) for c in CHANNELS}


def fit_index(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 (1 - NRMSE): 100 is a perfect fit, 0 no better than the mean."""
    ok = np.isfinite(y) & np.isfinite(yhat)
    y, yhat = y[ok], yhat[ok]
    den = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


# ---- nonlinear least squares -----------------------------------------------------------


@dataclass
class Estimate:
    """Result of :func:`fit`. Values and intervals in the parameters' own units."""

    names: list[str]
    values: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    std_log: np.ndarray          # standard error of log(value)
    std_log_output: np.ndarray   # its output-noise part
    std_log_input: np.ndarray    # its force-input part
    start: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray]
    confidence: float
    params: RigParams            # the base with the estimates set
    cost: float
    n_obs: int
    autocorr_factor: float       # covariance widening for correlated residuals
    fit_index_train: dict[str, dict[str, float]]
    n_evals: int
    success: bool
    message: str
    at_bound: list[str] = field(default_factory=list)

    def table(self) -> list[dict[str, Any]]:
        return [{"name": n, "value": float(v), "ci_low": float(lo), "ci_high": float(hi),
                 "start": float(s), "rel_halfwidth": float((hi - lo) / (2 * v)) if v else None}
                for n, v, lo, hi, s in zip(self.names, self.values, self.ci_low, self.ci_high,
                                           self.start)]

    def covers(self, truth: dict[str, float]) -> dict[str, bool]:
        return {n: bool(lo <= truth[n] <= hi)
                for n, lo, hi in zip(self.names, self.ci_low, self.ci_high) if n in truth}


def _autocorr_factor(r: np.ndarray, max_lag: int = 200) -> float:
    """Integrated autocorrelation time of a residual series, in samples
    (1 for white residuals): the factor by which correlated residuals widen
    the covariance (Bartlett's formula, summed to the first non-positive lag)."""
    r = r - r.mean()
    n = len(r)
    if n < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: min(max_lag, n - 1) + 1]
    acf = acf / acf[0]
    tau = 1.0
    for rho in acf[1:]:
        if rho <= 0:
            break
        tau += 2.0 * rho
    return float(tau)


def fit(base: RigParams, runs: Sequence[FitRun], names: Sequence[str] = DEFAULT_PARAMS,
        bounds: dict[str, tuple[float, float]] | None = None, *, window: int = 10,
        h: float = 1e-4, confidence: float = 0.95, tie_kt: bool = True,
        input_draws: int = 40, seed: int = 0,
        progress: Callable[[int], None] | None = None) -> Estimate:
    """Fit ``names`` of ``base`` to ``runs`` at once (scipy least_squares, trust
    region with bounds, on log-parameters so that every value stays positive).

    Residuals: motor and rotor-1 window speeds, each channel scaled by its
    measured standard deviation so both count. Confidence intervals, symmetric
    in log(value), from two parts of the covariance:

    * output noise: the Gauss-Newton covariance s^2 (J^T J)^-1 times the
      residuals' integrated autocorrelation time;
    * input uncertainty: the measured force drives the model, so its errors
      move the estimates without showing in s^2. ``input_draws`` draws of the
      force error each run declares (a resolution offset, uniform within one
      LSB, plus its reading noise through the same smoothing) are propagated
      through one Gauss-Newton step each (linearised: one simulation a draw).
    """
    if not runs:
        raise EstimateError("runs: at least one run is needed")
    names = list(names)
    if not names:
        raise EstimateError("names: at least one parameter to fit")
    if len(set(names)) != len(names):
        raise EstimateError(f"names: {names} repeats a parameter")
    if window < 1:
        raise EstimateError(f"window = {window}: allowed an integer >= 1 (samples)")
    if not 0.5 <= confidence < 1.0:
        raise EstimateError(f"confidence = {confidence}: allowed 0.5 .. <1")
    start = np.array([get_param(base, n) for n in names])
    if np.any(start <= 0):
        bad = names[int(np.argmax(start <= 0))]
        raise EstimateError(f"parameter {bad!r} starts at {get_param(base, bad)}: "
                            "fitted parameters must be positive")
    lo = start * BOUND_FACTORS[0]
    hi = start * BOUND_FACTORS[1]
    for n, (b_lo, b_hi) in (bounds or {}).items():
        if n not in names:
            raise EstimateError(f"bounds: {n!r} is not among the fitted parameters {names}")
        if not 0 < b_lo < b_hi:
            raise EstimateError(f"bounds[{n!r}] = ({b_lo}, {b_hi}): allowed 0 < low < high")
        i = names.index(n)
        lo[i], hi[i] = b_lo, b_hi
        if not b_lo <= start[i] <= b_hi:
            raise EstimateError(f"bounds[{n!r}] = ({b_lo}, {b_hi}) exclude the start value "
                                f"{start[i]:g}")
    if input_draws < 0:
        raise EstimateError(f"input_draws = {input_draws}: allowed an integer >= 0")
    meas = [measured_speeds(r, window) for r in runs]
    scale = {c: float(np.nanstd(np.concatenate([m[c] for m in meas]))) or 1.0 for c in CHANNELS}
    n_eval = 0

    def residuals(xlog: np.ndarray, use: Sequence[FitRun] = runs) -> np.ndarray:
        nonlocal n_eval
        n_eval += 1
        if progress:
            progress(n_eval)
        p = with_params(base, dict(zip(names, np.exp(xlog))), tie_kt)
        out = []
        for r, m in zip(use, meas):
            try:
                s = simulated_speeds(p, r, window, h)
            except ParameterError:
                # a parameter set the model refuses (e.g. the step is no longer
                # stable): as bad as a fit can be, without leaving the bounds
                s = {c: np.zeros_like(m[c]) + 1e3 * scale[c] for c in CHANNELS}
            for c in CHANNELS:
                out.append(((m[c] - s[c]) / scale[c])[window:])
        return np.concatenate(out)

    res = optimize.least_squares(residuals, np.log(start), bounds=(np.log(lo), np.log(hi)),
                                 method="trf", x_scale=1.0, diff_step=1e-4, xtol=1e-10,
                                 ftol=1e-10, max_nfev=200 * len(names))
    r = res.fun
    n_obs, k = len(r), len(names)
    s2 = float(r @ r) / max(1, n_obs - k)
    # autocorrelation per run and channel segment, weighted by length
    seg = [len(m[c]) - window for m in meas for c in CHANNELS]
    pos = np.cumsum([0, *seg])
    taus = [_autocorr_factor(r[a:b]) for a, b in zip(pos[:-1], pos[1:])]
    tau = float(np.average(taus, weights=seg))
    J = res.jac
    try:
        jtj_inv = np.linalg.inv(J.T @ J)
        cov_out = jtj_inv * s2 * tau
        rng = np.random.default_rng(seed)
        shifts = []
        for _ in range(input_draws):
            moved = [dataclasses.replace(r, normal=_perturbed_force(r, rng)) for r in runs]
            shifts.append(-jtj_inv @ (J.T @ (residuals(res.x, moved) - r)))
        cov_in = np.cov(np.array(shifts).T).reshape(k, k) if len(shifts) > 1 else np.zeros((k, k))
        std_out = np.sqrt(np.clip(np.diag(cov_out), 0, None))
        std_in = np.sqrt(np.clip(np.diag(cov_in), 0, None))
    except np.linalg.LinAlgError:
        std_out = std_in = np.full(k, np.inf)
    std = np.hypot(std_out, std_in)
    z = stats.norm.ppf(0.5 + confidence / 2)
    vals = np.exp(res.x)
    est_p = with_params(base, dict(zip(names, vals)), tie_kt)
    at_bound = [n for n, x, a, b in zip(names, res.x, np.log(lo), np.log(hi))
                if min(x - a, b - x) < 1e-6]
    return Estimate(names, vals, vals * np.exp(-z * std), vals * np.exp(z * std), std,
                    std_out, std_in, start, (lo, hi), confidence, est_p, float(res.cost), n_obs,
                    tau, evaluate(est_p, runs, window, h), n_eval, bool(res.success),
                    str(res.message), at_bound)


def _perturbed_force(run: FitRun, rng: np.random.Generator) -> np.ndarray:
    """One draw of the force input within its declared uncertainty (only
    where the pad touches: a released brake is known to be at 0)."""
    on = run.normal > 0
    # below one LSB of noise the readings are not dithered: the mean keeps the
    # quantisation error, uniform within one LSB
    lsb_sd = run.force_lsb_n / math.sqrt(12.0) if run.force_noise_n < run.force_lsb_n else 0.0
    if run.force_segment is not None:
        d = np.zeros(len(run.normal))
        sd = math.hypot(run.force_noise_n / math.sqrt(run.force_smooth), lsb_sd)
        for k in np.unique(run.force_segment[run.force_segment >= 0]):
            d[run.force_segment == k] = rng.normal(0.0, sd)
    else:
        d = np.full(len(run.normal), rng.normal(0.0, lsb_sd))
        if run.force_noise_n > 0:
            d = d + smooth(rng.normal(0.0, run.force_noise_n, len(run.normal)), 1.0,
                           float(run.force_smooth))
    return np.where(on, np.clip(run.normal + d, 0.0, None), run.normal)


def evaluate(p: RigParams, runs: Sequence[FitRun], window: int = 10, h: float = 1e-4
             ) -> dict[str, dict[str, float]]:
    """Fit index per run and channel (100 (1 - NRMSE) of the window speeds)."""
    out = {}
    for r in runs:
        m, s = measured_speeds(r, window), simulated_speeds(p, r, window, h)
        out[r.name] = {c: fit_index(m[c], s[c]) for c in CHANNELS}
    return out


# ---- empirical methods -----------------------------------------------------------------


@dataclass
class LinearFit:
    """y = slope x + intercept, with confidence intervals (t distribution)."""

    slope: float
    intercept: float
    slope_ci: tuple[float, float]
    intercept_ci: tuple[float, float]
    r2: float
    n: int


def linear_fit(x: np.ndarray, y: np.ndarray, confidence: float = 0.95) -> LinearFit:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) != len(y) or len(x) < 3:
        raise EstimateError(f"linear fit: x and y need the same length >= 3, got {len(x)}, "
                            f"{len(y)}")
    A = np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ coef
    dof = len(x) - 2
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    t = stats.t.ppf(0.5 + confidence / 2, dof)
    e = t * np.sqrt(np.diag(cov))
    ss = float(((y - y.mean()) ** 2).sum())
    return LinearFit(float(coef[0]), float(coef[1]), (coef[0] - e[0], coef[0] + e[0]),
                     (coef[1] - e[1], coef[1] + e[1]), 1.0 - float(r @ r) / ss if ss else 1.0,
                     len(x))


@dataclass
class StiffnessFit:
    """Series stiffness from static torque and twist, with its interval."""

    stiffness: float              # N m/rad
    stiffness_ci: tuple[float, float]
    offset_torque: float          # N m: torque at zero twist (bearing static friction)
    line: LinearFit               # twist = torque / stiffness + ...


def static_stiffness(motor_torque: np.ndarray, twist: np.ndarray,
                     confidence: float = 0.95) -> StiffnessFit:
    """Torque (N m) against twist (rad) at rest with the far end held. The
    twist is regressed on the torque, not the other way round: the torque
    comes from the commanded duty, while the twist carries the encoders'
    quantisation, which would bias a slope fitted against it towards zero."""
    line = linear_fit(motor_torque, twist, confidence)
    if not line.slope > 0 or not line.slope_ci[0] > 0:
        raise EstimateError("static stiffness: the twist does not grow with the torque "
                            f"(slope {line.slope:g} rad/(N m)); is the far end held?")
    return StiffnessFit(1.0 / line.slope, (1.0 / line.slope_ci[1], 1.0 / line.slope_ci[0]),
                        -line.intercept / line.slope, line)


@dataclass
class DecayFit:
    """y = A exp(-zeta w0 t) cos(wd t + phase) + offset."""

    freq_hz: float            # damped frequency
    zeta: float               # damping ratio
    freq_ci: tuple[float, float]
    zeta_ci: tuple[float, float]
    undamped_hz: float
    amplitude: float
    rms_residual: float


def free_decay(t: np.ndarray, y: np.ndarray, confidence: float = 0.95) -> DecayFit:
    """Fit a damped cosine to a free-decay record (e.g. the twist after a
    step), started from the spectrum's peak and the decay of the envelope."""
    t, y = np.asarray(t, float) - float(t[0]), np.asarray(y, float)
    if len(t) < 16:
        raise EstimateError(f"free decay: {len(t)} samples, need at least 16")
    off0 = float(np.mean(y[len(y) // 2:]))
    yc = y - off0
    dt = float(np.median(np.diff(t)))
    spec = np.abs(np.fft.rfft(yc * np.hanning(len(yc)), 8 * len(yc)))
    f = np.fft.rfftfreq(8 * len(yc), dt)
    f0 = float(f[1 + np.argmax(spec[1:])])
    a0 = float(np.max(np.abs(yc[: max(2, int(1.0 / (f0 * dt)))])))
    env = np.abs(yc)
    half = t[np.argmax(env < a0 / 2)] if np.any(env < a0 / 2) else t[-1]
    sigma0 = math.log(2) / max(half, dt)

    def model(tt, a, sigma, wd, ph, off):
        return a * np.exp(-sigma * tt) * np.cos(wd * tt + ph) + off

    p0 = [a0, sigma0, 2 * np.pi * f0, 0.0, off0]
    best = None
    lo_b = [-np.inf, 0.0, 0.5 * p0[2], -np.inf, -np.inf]
    hi_b = [np.inf, np.inf, 2.0 * p0[2], np.inf, np.inf]
    for ph in (0.0, np.pi / 2, np.pi, -np.pi / 2):   # the phase start matters for cos fits
        p0[3] = ph
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optimize.OptimizeWarning)
                popt, pcov = optimize.curve_fit(model, t, y, p0=p0, bounds=(lo_b, hi_b),
                                                maxfev=20000)
        except RuntimeError:
            continue
        if not np.all(np.isfinite(pcov)):
            continue
        rms = float(np.sqrt(np.mean((model(t, *popt) - y) ** 2)))
        if best is None or rms < best[2]:
            best = (popt, pcov, rms)
    if best is None:
        raise EstimateError("free decay: the damped-cosine fit did not converge")
    popt, pcov, rms = best
    a, sigma, wd = abs(popt[0]), abs(popt[1]), abs(popt[2])
    sd = np.sqrt(np.clip(np.diag(pcov), 0, None))
    z = stats.norm.ppf(0.5 + confidence / 2)
    w0 = math.hypot(wd, sigma)
    zeta = sigma / w0
    # zeta's error from sigma's (wd's contribution is second order for light damping)
    zeta_sd = sd[1] / w0
    return DecayFit(wd / (2 * np.pi), zeta, ((wd - z * sd[2]) / (2 * np.pi),
                                             (wd + z * sd[2]) / (2 * np.pi)),
                    (zeta - z * zeta_sd, zeta + z * zeta_sd), w0 / (2 * np.pi), a, rms)


@dataclass
class StepFit:
    """First-order step response: y = y0 + dy (1 - exp(-(t - t0) / tau))."""

    y0: float
    dy: float
    tau: float
    dy_ci: tuple[float, float]
    tau_ci: tuple[float, float]


def step_response(t: np.ndarray, y: np.ndarray, t_step: float,
                  confidence: float = 0.95) -> StepFit:
    """Fit a first-order response to ``y`` after an input step at ``t_step``
    (e.g. motor speed after a duty step: dy / d_duty is the motor's gain,
    tau its mechanical time constant)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    sel = (t >= t_step) & np.isfinite(y)
    if sel.sum() < 8:
        raise EstimateError(f"step response: {int(sel.sum())} samples after t_step = "
                            f"{t_step:g} s, need at least 8")
    before = (t < t_step) & np.isfinite(y)
    y0 = float(np.mean(y[before][-max(1, int(before.sum() // 4)):])) if before.any() else \
        float(y[sel][0])
    tt, yy = t[sel] - t_step, y[sel]
    dy0 = float(np.mean(yy[-max(1, len(yy) // 10):]) - y0)
    i63 = np.argmax(np.abs(yy - y0) >= 0.63 * abs(dy0)) if dy0 else 0
    tau0 = max(float(tt[i63]), float(tt[1] - tt[0]))

    def model(x, dy, tau):
        return y0 + dy * (1.0 - np.exp(-x / tau))

    popt, pcov = optimize.curve_fit(model, tt, yy, p0=[dy0, tau0], maxfev=20000)
    sd = np.sqrt(np.clip(np.diag(pcov), 0, None))
    z = stats.norm.ppf(0.5 + confidence / 2)
    return StepFit(y0, float(popt[0]), float(popt[1]),
                   (popt[0] - z * sd[0], popt[0] + z * sd[0]),
                   (popt[1] - z * sd[1], popt[1] + z * sd[1]))


__all__ = ["CHANNELS", "DEFAULT_PARAMS", "DecayFit", "Estimate", "EstimateError", "FitRun",
           "LinearFit", "StepFit", "StiffnessFit", "evaluate", "fit", "fit_index", "free_decay", "linear_fit",
           "simulate_run", "static_stiffness", "step_response", "window_speed", "with_params"]
