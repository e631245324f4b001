"""Sweep experiments: a grid of set-points swept up, down or up-and-down.

A sweep file (TOML, or JSON with the same structure)::

    model = "rig"             # rig: motor RPM x pad force (the speed PI takes RPM);
                              # ds2, dsn: surface RPM x weight on bit (full-scale string)
    direction = "up-down"     # up | down | up-down (the down branch starts from the
                              # state the up branch ended in: jumps and hysteresis show)
    start = "continue"        # continue: each line (one value of the fixed axis) is one
                              # run, the state carried from set-point to set-point;
                              # rest: every set-point starts from rest (host only;
                              # independent, so all of them run in parallel)
    settle_s = 5.0            # per set-point: run, not analysed, > 0
    dwell_s = 10.0            # per set-point: recorded and analysed, > 0
    repeats = 1               # the direction pattern runs this many times, continuing
    record_rate_hz = 1000     # the dwell window's series (a divisor of 1000, <= 1000)
    stick_threshold_rad_s = 0.05  # |bit speed| below it counts as stuck
    swept = "speed_rpm"       # the swept axis; optional when only one has several values

    [axes]                    # each: a number, a list, or {from, to, points}
    speed_rpm = {from = 50.0, to = 125.0, points = 16}
    force_n = 7.5             # rig: pad normal force, N (ds2/dsn: wob_n, N)

    [host]                    # host simulation only (optional)
    precision = "double"      # float (the board's arithmetic) | double
    h_s = 5e-4                # model step, s (rig: divides the 1 ms control period)
    n_dof = 15                # dsn: lumped inertias

    [params]                  # rig: board parameters (names, ranges: protocol.h), sent to
    SPEED_KP = 0.004          # the board; the host's speed PI uses SPEED_KP/KI/RAMP

On the rig the speed axis is the motor set-point of the firmware's speed PI,
which the host reproduces in C (sim_c/ss_speed_pi.h: ramp, anti-windup, 8-bit
PWM) on the DC-motor model; on the drill strings it is the surface speed.

Every error names the field, the value and what is allowed; all of them are
reported at once (:class:`SweepError`), before anything runs.

Results (host and board alike), one directory::

    index.json              the sweep file's sha256, the plan size, one summary per
                            finished set-point (written atomically after each)
    points/<key>.npz        one per set-point (written atomically): the dwell window's
                            t (s), w_bit (rad/s, rotor 1 / bit), w_drive (motor / top
                            drive), twist (drive to bit, rad), duty (rig), stuck (board),
                            the bifurcation samples maxima / minima (local extrema of
                            w_bit) and poincare (twist at each upward crossing of the
                            mean bit speed), a JSON ``meta`` (set-point,
                            metrics, sweep hash) and, on the host, the end state
                            (continuation and --resume start from it)

Series are stored as float32 (metrics are computed from the full-precision
series first).
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import queue
import signal
import time
import zipfile
from dataclasses import asdict, dataclass, field
from multiprocessing.managers import SyncManager
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import docfile
from . import experiment as X
from . import metrics
from . import protocol as P
from .docfile import is_int as _int
from .docfile import is_number as _num
from .docfile import show
from .recorder import _write_json_atomic
from .sim import DS2Params, DSNParams, Model, ParameterError, RigParams, SimSettings

RPM = math.pi / 30.0  # rad/s per RPM
CONTROL_RATE_HZ = X.CONTROL_RATE_HZ  # the rig firmware's control step
PWM_LEVELS = 255  # the Uno's 8-bit motor PWM (firmware/motor.c motor_set)
MAX_DURATION_S = X.MAX_DURATION_S
FORMAT = "stickslip-sweep"
FORMAT_VERSION = 1

#: the two axes of each model: (speed axis, load axis)
AXES: dict[str, tuple[str, str]] = {
    "rig": ("speed_rpm", "force_n"),
    "ds2": ("speed_rpm", "wob_n"),
    "dsn": ("speed_rpm", "wob_n"),
}
AXIS_MEANING = {
    ("rig", "speed_rpm"): "motor speed set-point, RPM",
    ("rig", "force_n"): "brake pad normal force, N",
    ("ds2", "speed_rpm"): "surface speed, RPM",
    ("dsn", "speed_rpm"): "surface speed, RPM",
    ("ds2", "wob_n"): "weight on bit, N",
    ("dsn", "wob_n"): "weight on bit, N",
}
DEFAULT_H = {"rig": 5e-4, "ds2": 2e-3, "dsn": 2e-3}
DIRECTIONS = ("up", "down", "up-down")
STARTS = ("continue", "rest")
MAX_POINTS = 100_000


class SweepError(ValueError):
    """Bad sweep file or results directory: every problem, naming the field."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + ("; ".join(problems) if len(problems) == 1 else
                                          "\n  " + "\n  ".join(problems)))


@dataclass(frozen=True)
class HostSpec:
    """The [host] table: how the host simulates."""

    precision: str = "double"
    h_s: float = 5e-4  # model step, s
    n_dof: int = 15  # dsn only


@dataclass(frozen=True)
class SetPoint:
    """One set-point of the plan, in the order it runs within its chain.

    line: index of the fixed axis' value; branch: index of the branch within the
    line (repeats x pattern); index: position within the branch.
    """

    line: int
    branch: int
    index: int
    direction: str  # "up" or "down"
    speed_rpm: float
    load: float  # force_n (rig) or wob_n (strings), N

    @property
    def key(self) -> str:
        return f"L{self.line:03d}-B{self.branch:02d}-P{self.index:04d}"


@dataclass
class Sweep:
    model: str
    swept: str  # axis name
    speed_rpm: list[float]
    load: list[float]  # values of the load axis (force_n or wob_n), N
    direction: str
    start: str
    settle_s: float
    dwell_s: float
    repeats: int
    record_rate_hz: int
    stick_threshold_rad_s: float
    host: HostSpec
    params: dict[str, float] = field(default_factory=dict)
    source: str = "<sweep>"
    sha256: str = ""

    @property
    def load_axis(self) -> str:
        return AXES[self.model][1]

    @property
    def fixed(self) -> str:
        return self.load_axis if self.swept == "speed_rpm" else "speed_rpm"

    def values(self, axis: str) -> list[float]:
        return self.speed_rpm if axis == "speed_rpm" else self.load

    def chains(self) -> list[list[SetPoint]]:
        """The plan: lists of set-points that run one after another with the state
        carried over (one per line with start = continue, one per set-point with
        start = rest). Different chains are independent."""
        pattern = ["up", "down"] if self.direction == "up-down" else [self.direction]
        swept = sorted(self.values(self.swept))
        out: list[list[SetPoint]] = []
        for li, level in enumerate(self.values(self.fixed)):
            chain: list[SetPoint] = []
            for bi, d in enumerate(pattern * self.repeats):
                vals = swept if d == "up" else swept[::-1]
                for i, v in enumerate(vals):
                    rpm, load = (v, level) if self.swept == "speed_rpm" else (level, v)
                    chain.append(SetPoint(li, bi, i, d, float(rpm), float(load)))
            out.extend([chain] if self.start == "continue" else [[sp] for sp in chain])
        return out

    @property
    def n_points(self) -> int:
        return sum(len(c) for c in self.chains())

    def describe(self) -> str:
        return (f"{self.model}: {self.swept} {min(self.values(self.swept)):g}.."
                f"{max(self.values(self.swept)):g} ({len(self.values(self.swept))} values) "
                f"{self.direction}, {self.fixed} = "
                f"{', '.join(f'{v:g}' for v in self.values(self.fixed))}; "
                f"{self.n_points} set-points x {self.settle_s + self.dwell_s:g} s")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- parsing --------------------------------------------------------------------


def _axis_values(name: str, raw: Any, problems: list[str]) -> list[float] | None:
    where = f"axes.{name}"
    allowed = "allowed a number, a list of numbers or {from, to, points}"
    if _num(raw):
        return [float(raw)]
    if isinstance(raw, list):
        if not raw or not all(_num(v) for v in raw):
            problems.append(f"{where} = {show(raw)}: {allowed} (a non-empty list of finite "
                            "numbers)")
            return None
        if len(set(raw)) != len(raw):
            problems.append(f"{where} = {show(raw)}: allowed distinct values (a value repeats)")
            return None
        return [float(v) for v in raw]
    if isinstance(raw, dict):
        bad = [k for k in raw if k not in ("from", "to", "points")]
        for k in bad:
            problems.append(f"{where}.{k} = {show(raw[k])}: unknown field; allowed: from, to, "
                            "points")
        a, b, n = raw.get("from"), raw.get("to"), raw.get("points")
        ok = not bad
        for k, v in (("from", a), ("to", b)):
            if not _num(v):
                problems.append(f"{where}.{k} = {show(v)}: allowed a finite number")
                ok = False
        if not _int(n) or not 2 <= n <= MAX_POINTS:
            problems.append(f"{where}.points = {show(n)}: allowed an integer 2..{MAX_POINTS}")
            ok = False
        elif ok and a == b:
            problems.append(f"{where}: from = to = {show(a)}: allowed from != to (or a single "
                            "number)")
            ok = False
        return [float(v) for v in np.linspace(a, b, n)] if ok else None
    problems.append(f"{where} = {show(raw)}: {allowed}")
    return None


def _params(raw: Any, problems: list[str]) -> dict[str, float]:
    """Board parameters, checked by experiment.parse's own rules (names and ranges
    from protocol.h), so the two file kinds name them the same way."""
    if raw is None:
        return {}
    probe = {"rate_hz": 1, "params": raw, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]}
    try:
        return X.parse(probe).params
    except X.ExperimentError as e:
        problems.extend(e.problems)
        return {}


def parse(doc: Any, source: str = "<sweep>", sha256: str | None = None) -> Sweep:
    """Validate a parsed document (dict) into a :class:`Sweep`. ``sha256``
    identifies its results (the file content's hash; the canonical JSON's if None)."""
    if not isinstance(doc, dict):
        raise SweepError(source, [f"the document is a {type(doc).__name__}, allowed: a table"])
    problems: list[str] = []
    known = {"model", "direction", "start", "settle_s", "dwell_s", "repeats", "record_rate_hz",
             "stick_threshold_rad_s", "swept", "axes", "host", "params"}
    for k in doc:
        if k not in known:
            problems.append(f"{k} = {show(doc[k])}: unknown field; allowed: "
                            f"{', '.join(sorted(known))}")

    model = doc.get("model")
    if not isinstance(model, str) or model not in AXES:
        problems.append(f"model = {show(model)}: allowed one of {', '.join(AXES)}")
        model = None

    direction = doc.get("direction", "up")
    if direction not in DIRECTIONS:
        problems.append(f"direction = {show(direction)}: allowed one of {', '.join(DIRECTIONS)}")
    start = doc.get("start", "continue")
    if start not in STARTS:
        problems.append(f"start = {show(start)}: allowed one of {', '.join(STARTS)}")

    def duration(name: str, default: float | None) -> float:
        v = doc.get(name, default)
        if not _num(v) or not 0 < v <= MAX_DURATION_S:
            problems.append(f"{name} = {show(v)}: allowed a number > 0 and <= {MAX_DURATION_S:g} s")
            return 1.0
        return float(v)

    settle = duration("settle_s", None)
    dwell = duration("dwell_s", None)
    repeats = doc.get("repeats", 1)
    if not _int(repeats) or not 1 <= repeats <= 100:
        problems.append(f"repeats = {show(repeats)}: allowed an integer 1..100")
        repeats = 1
    if start == "rest" and repeats != 1:
        problems.append(f"repeats = {show(repeats)}: with start = \"rest\" every repeat is the "
                        "same deterministic simulation; allowed 1 (or start = \"continue\")")
    if start == "rest" and direction == "up-down":
        problems.append("direction = \"up-down\" with start = \"rest\": every set-point starts "
                        "from rest, so the down branch repeats the up branch and shows no "
                        "hysteresis; allowed: up or down, or start = \"continue\"")
    rate = doc.get("record_rate_hz", 1000)
    if not _int(rate) or not 1 <= rate <= CONTROL_RATE_HZ or CONTROL_RATE_HZ % rate:
        problems.append(f"record_rate_hz = {show(rate)}: allowed an integer divisor of "
                        f"{CONTROL_RATE_HZ} (1..{CONTROL_RATE_HZ} Hz)")
        rate = CONTROL_RATE_HZ
    elif dwell * rate < 10:
        problems.append(f"dwell_s = {show(dwell)}: allowed >= {10 / rate:g} s (10 samples at "
                        f"record_rate_hz = {rate})")
    thr = doc.get("stick_threshold_rad_s", 0.05)
    if not _num(thr) or not 0 < thr <= 10:
        problems.append(f"stick_threshold_rad_s = {show(thr)}: allowed a number > 0 and <= 10 "
                        "rad/s")
        thr = 0.05

    values: dict[str, list[float]] = {}
    axes = doc.get("axes")
    if model is not None:
        names = AXES[model]
        if not isinstance(axes, dict):
            problems.append(f"axes = {show(axes)}: allowed a table with {names[0]} and {names[1]}")
            axes = {}
        for k in axes:
            if k not in names:
                problems.append(f"axes.{k} = {show(axes[k])}: unknown axis for model = "
                                f"{show(model)}; allowed: {', '.join(names)}")
        for name in names:
            if name not in axes:
                problems.append(f"axes.{name} is missing: allowed a number, a list or "
                                f"{{from, to, points}} ({AXIS_MEANING[(model, name)]})")
                continue
            v = _axis_values(name, axes[name], problems)
            if v is None:
                continue
            if name == "speed_rpm" and any(x <= 0 for x in v):
                problems.append(f"axes.speed_rpm = {show(axes[name])}: allowed values > 0 RPM "
                                "(the severity needs a positive mean speed)")
            elif name != "speed_rpm" and any(x < 0 for x in v):
                problems.append(f"axes.{name} = {show(axes[name])}: allowed values >= 0 N")
            else:
                values[name] = v
    swept = doc.get("swept")
    if model is not None and len(values) == 2:
        names = AXES[model]
        multi = [n for n in names if len(values[n]) > 1]
        if swept is None:
            if len(multi) != 1:
                problems.append(f"swept is missing: allowed one of {', '.join(names)} (the axis "
                                "swept up/down; both axes have " +
                                ("several values)" if multi else "one value)"))
            else:
                swept = multi[0]
        elif swept not in names:
            problems.append(f"swept = {show(swept)}: allowed one of {', '.join(names)}")
    elif swept is not None and model is not None and swept not in AXES[model]:
        problems.append(f"swept = {show(swept)}: allowed one of {', '.join(AXES[model])}")

    host = _host(doc.get("host", {}), model, problems)
    params = _params(doc.get("params"), problems)
    if params and model not in (None, "rig"):
        problems.append(f"params = {show(doc.get('params'))}: board parameters are for model = "
                        "\"rig\" only")
    if problems:
        raise SweepError(source, problems)
    assert model is not None and isinstance(swept, str)
    if sha256 is None:
        sha256 = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
    sw = Sweep(model, swept, values["speed_rpm"], values[AXES[model][1]], direction, start,
               settle, dwell, int(repeats), int(rate), float(thr), host, params, source, sha256)
    if sw.n_points > MAX_POINTS:
        raise SweepError(source, [f"axes: {sw.n_points} set-points: allowed at most {MAX_POINTS}"])
    check_host(sw)
    return sw


def _host(raw: Any, model: str | None, problems: list[str]) -> HostSpec:
    if not isinstance(raw, dict):
        problems.append(f"host = {show(raw)}: allowed a table (precision, h_s, n_dof)")
        return HostSpec()
    known = {"precision", "h_s", "n_dof"}
    for k in raw:
        if k not in known:
            problems.append(f"host.{k} = {show(raw[k])}: unknown field; allowed: "
                            f"{', '.join(sorted(known))}")
    prec = raw.get("precision", "double")
    if prec not in ("float", "double"):
        problems.append(f"host.precision = {show(prec)}: allowed float or double")
        prec = "double"
    h = raw.get("h_s", DEFAULT_H.get(model or "rig"))
    if not _num(h) or not 1e-7 <= h <= 0.1:
        problems.append(f"host.h_s = {show(h)}: allowed a number 1e-7..0.1 s")
        h = DEFAULT_H.get(model or "rig")
    elif model == "rig" and not _divides(h, 1.0 / CONTROL_RATE_HZ):
        problems.append(f"host.h_s = {show(h)}: allowed a step that divides the "
                        f"{1e3 / CONTROL_RATE_HZ:g} ms control period (e.g. 5e-4, 2.5e-4)")
    nd = raw.get("n_dof", 15)
    if model == "dsn":
        if not _int(nd) or not 2 <= nd <= 64:
            problems.append(f"host.n_dof = {show(nd)}: allowed an integer 2..64")
            nd = 15
    elif "n_dof" in raw:
        problems.append(f"host.n_dof = {show(nd)}: only for model = \"dsn\"")
    return HostSpec(str(prec), float(h), int(nd))  # type: ignore[arg-type]


def _divides(h: float, period: float) -> bool:
    k = period / h
    return round(k) >= 1 and abs(k - round(k)) < 1e-6


def _params_of(sw: Sweep) -> RigParams | DS2Params | DSNParams:
    if sw.model == "rig":
        return RigParams()
    if sw.model == "ds2":
        return DS2Params()
    return DSNParams(n_dof=sw.host.n_dof)


def check_host(sw: Sweep) -> None:
    """The host model accepts the step and every set-point (the C validation's
    ranges), and the dwell window holds whole records. SweepError otherwise."""
    problems: list[str] = []
    try:
        m = Model(_params_of(sw), SimSettings(h=sw.host.h_s), precision=sw.host.precision)
    except ParameterError as e:
        raise SweepError(sw.source, [f"host.h_s = {show(sw.host.h_s)}: allowed up to the stable "
                                     f"step {e.hi:g} s ({e})"]) from None
    every = 1.0 / sw.record_rate_hz
    if sw.model != "rig" and not _divides(sw.host.h_s, every):
        problems.append(f"host.h_s = {show(sw.host.h_s)}: allowed a step that divides the record "
                        f"period 1/record_rate_hz = {every:g} s")
    load_axis = sw.load_axis
    for v in sw.load:
        try:
            m.set_input(0.0, v)
        except ParameterError as e:
            problems.append(f"axes.{load_axis} = {v:g}: allowed {e.lo:g}..{e.hi:g} N "
                            f"(the model's {e.field})")
            break
    if sw.model != "rig":
        for v in sw.speed_rpm:
            try:
                m.set_input(v * RPM, 0.0)
            except ParameterError as e:
                problems.append(f"axes.speed_rpm = {v:g}: allowed up to {e.hi / RPM:g} RPM "
                                f"(the model's {e.field} = {e.hi:g} rad/s)")
                break
    if problems:
        raise SweepError(sw.source, problems)


def load(path: str | Path) -> Sweep:
    """Read and validate a sweep file (.toml or .json); its sha256 names its results."""
    try:
        doc = docfile.read(path)
    except docfile.DocumentError as e:
        raise SweepError(str(path), [e.problem]) from None
    return parse(doc.data, str(path), hashlib.sha256(doc.raw).hexdigest())


# ---- metrics of one set-point ---------------------------------------------------


@dataclass
class PointSeries:
    """The dwell window of one set-point (full precision, as simulated/recorded)."""

    t: np.ndarray  # s
    w_bit: np.ndarray  # rad/s: rotor 1 / bit
    w_drive: np.ndarray  # rad/s: motor / top drive (inertia 0)
    twist: np.ndarray  # rad: drive to bit (the rig's motor and rotor-1 encoders)
    duty: np.ndarray | None = None  # -1..1 (rig)
    stuck: np.ndarray | None = None  # bool: when the bit speed is not exact (a board's
    #                                  encoder estimate), stuck samples judged otherwise


BIFURCATION_PROMINENCE = 0.05  # of the window's span: smaller extrema are ripple


def point_metrics(s: PointSeries, stick_threshold: float) -> tuple[dict[str, Any],
                                                                   dict[str, np.ndarray]]:
    """Scalar metrics and bifurcation samples of one dwell window (stickslip.metrics)."""
    lc = metrics.limit_cycle(s.t, s.w_bit, fraction=1.0, stick_threshold=stick_threshold)
    _, maxima = metrics.peak_times(s.t, s.w_bit, BIFURCATION_PROMINENCE)
    _, neg_minima = metrics.peak_times(s.t, -s.w_bit, BIFURCATION_PROMINENCE)
    # Poincare section: upward crossings of the mean bit speed; the bit speed there
    # is the mean by construction, so the sample is the twist (the other
    # phase-plane coordinate)
    tc = metrics.crossing_times(s.t, s.w_bit)
    poincare = np.interp(tc, s.t, s.twist) if tc.size else np.empty(0)
    stick = lc.stick_fraction if s.stuck is None else float(np.mean(s.stuck))
    scalars = {
        "severity": lc.severity, "stick_fraction": stick, "stick_slip": bool(stick > 0.0),
        "w_mean": lc.w_mean, "w_min": lc.w_min, "w_max": lc.w_max,
        "period_s": lc.period, "period_crossings_s": lc.period_crossings,
        "amplitude": lc.amplitude, "n_cycles": lc.n_cycles,
        "drive_mean_rpm": float(np.mean(s.w_drive)) / RPM,
    }
    arrays = {"maxima": maxima, "minima": -neg_minima, "poincare": poincare,
              "crossing_times": tc}
    return scalars, arrays


# ---- results on disk ------------------------------------------------------------


POINTS_DIR = "points"
INDEX = "index.json"


def point_path(out: Path, sp: SetPoint) -> Path:
    return out / POINTS_DIR / f"{sp.key}.npz"


def summary(sw: Sweep, sp: SetPoint, scalars: dict[str, Any]) -> dict[str, Any]:
    return {"key": sp.key, "line": sp.line, "branch": sp.branch, "index": sp.index,
            "direction": sp.direction, "speed_rpm": sp.speed_rpm, sw.load_axis: sp.load,
            **scalars}


def save_point(out: Path, sw: Sweep, sp: SetPoint, series: PointSeries,
               end_state: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Metrics of the window, then the .npz written atomically (a crash leaves
    either the old file or the whole new one). Returns the index summary."""
    scalars, samples = point_metrics(series, sw.stick_threshold_rad_s)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "sweep_sha256": sw.sha256,
            **summary(sw, sp, scalars)}
    arrays: dict[str, np.ndarray] = {
        "t": series.t, "w_bit": series.w_bit.astype(np.float32),
        "w_drive": series.w_drive.astype(np.float32), **samples,
        "meta": np.array(json.dumps(meta)),
    }
    arrays["twist"] = series.twist.astype(np.float32)
    if series.stuck is not None:
        arrays["stuck"] = series.stuck.astype(bool)
    if series.duty is not None:
        arrays["duty"] = series.duty.astype(np.float32)
    for k, v in (end_state or {}).items():
        arrays[f"state_{k}"] = v
    path = point_path(out, sp)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    # no fsync: an interrupted or killed process leaves the old file or the whole
    # new one (rename is atomic); after a power loss a truncated file is unreadable,
    # and scan() counts it as not done
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)
    return meta


def load_point(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(meta, arrays) of one set-point file."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return meta, arrays


def index_entry(meta: dict[str, Any]) -> dict[str, Any]:
    """The index summary of a set-point file's meta."""
    return {k: v for k, v in meta.items() if k not in ("format", "format_version", "sweep_sha256")}


def scan(out: Path, sw: Sweep) -> dict[str, dict[str, Any]]:
    """Finished set-points in ``out`` (key -> summary), checked to belong to this
    sweep file: results of another file are never mixed in (SweepError)."""
    found: dict[str, dict[str, Any]] = {}
    idx = out / INDEX
    if idx.exists():
        h = json.loads(idx.read_text()).get("sweep_sha256")
        if h != sw.sha256:
            raise SweepError(str(out), [f"{idx} belongs to a sweep file with sha256 {h}, not "
                                        f"{sw.source} ({sw.sha256}): the file changed or this "
                                        "is another sweep; allowed: a new --out directory"])
    for p in sorted((out / POINTS_DIR).glob("*.npz")):
        try:
            meta, _ = load_point(p)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            continue  # truncated (power loss): computed again
        if meta.get("sweep_sha256") != sw.sha256:
            raise SweepError(str(out), [f"{p} belongs to a sweep file with sha256 "
                                        f"{meta.get('sweep_sha256')}, not {sw.source}: allowed: "
                                        "a new --out directory"])
        found[meta["key"]] = index_entry(meta)
    return found


def write_index(out: Path, sw: Sweep, done: dict[str, dict[str, Any]], **extra: Any) -> None:
    planned = [sp.key for c in sw.chains() for sp in c]
    points = [done[k] for k in planned if k in done]
    _write_json_atomic(out / INDEX, {
        "format": FORMAT, "format_version": FORMAT_VERSION, "sweep_file": sw.source,
        "sweep_sha256": sw.sha256, "sweep": sw.as_dict(), "planned": len(planned),
        "done": len(points), "complete": len(points) == len(planned), **extra,
        "points": points})


def load_index(out: str | Path) -> dict[str, Any]:
    return json.loads((Path(out) / INDEX).read_text())


# ---- the host simulation ----------------------------------------------------------


class HostSim:
    """One model (and, on the rig, the firmware's speed PI) run through set-points;
    the state carries from one to the next."""

    def __init__(self, sw: Sweep) -> None:
        self.sw = sw
        self.model = Model(_params_of(sw), SimSettings(h=sw.host.h_s), precision=sw.host.precision)
        self.dtype = np.float64 if sw.host.precision == "double" else np.float32
        self.pi = None
        if sw.model == "rig":
            lib = self.model.lib
            self.steps_per_tick = int(round(1.0 / (CONTROL_RATE_HZ * sw.host.h_s)))
            gains = {n: sw.params.get(n, P.PARAM_BY_NAME[n].default)
                     for n in ("SPEED_KP", "SPEED_KI", "SPEED_RAMP")}
            self.pi = self.model.ffi.new("ss_speed_pi *")
            lib.ss_speed_pi_init(self.pi, gains["SPEED_KP"], gains["SPEED_KI"],
                                 gains["SPEED_RAMP"], 1.0 / CONTROL_RATE_HZ,
                                 self.steps_per_tick, PWM_LEVELS)

    def state(self) -> dict[str, np.ndarray]:
        m = self.model
        st = {"x": m.state, "flags": np.array([m.stuck, m.slip_dir, m.turns, m.steps],
                                              dtype=np.int64)}
        if self.pi is not None:
            p = self.pi
            st["pi"] = np.array([p.setpoint, p.ramp_sp, p.integ, p.duty, p.saturated],
                                dtype=np.float64)
        return st

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        stuck, slip_dir, turns, steps = (int(v) for v in arrays["state_flags"])
        self.model.load_state(arrays["state_x"], stuck=bool(stuck), slip_dir=slip_dir,
                              turns=turns, steps=steps)
        if self.pi is not None:
            sp, ramp_sp, integ, duty, sat = arrays["state_pi"]
            self.pi.setpoint, self.pi.ramp_sp, self.pi.integ = sp, ramp_sp, integ
            self.pi.duty, self.pi.saturated = duty, int(sat)
            self.model.set_input(float(duty), self.model.normal)

    def run_point(self, sp: SetPoint) -> PointSeries:
        sw, m = self.sw, self.model
        n, nx = m.n, m.nx
        n_rec = max(1, int(round(sw.dwell_s * sw.record_rate_hz)))
        if self.pi is not None:
            ffi, lib = m.ffi, m.lib
            ticks_per_rec = CONTROL_RATE_HZ // sw.record_rate_hz
            m.set_input(m.u, sp.load)  # the PI sets the duty from the first tick
            self.pi.setpoint = sp.speed_rpm
            lib.ss_speed_pi_run(self.pi, m.cdata, int(round(sw.settle_s * CONTROL_RATE_HZ)))
            steps0 = m.steps
            xs = np.zeros((n_rec, nx), dtype=self.dtype)
            duty = np.zeros(n_rec, dtype=self.dtype)
            lib.ss_speed_pi_record(self.pi, m.cdata, n_rec, ticks_per_rec,
                                   ffi.from_buffer("ss_real[]", xs),
                                   ffi.from_buffer("ss_real[]", duty))
            per_rec = ticks_per_rec * self.steps_per_tick
            t = (steps0 + per_rec * np.arange(1, n_rec + 1)) * m.h
            x = xs.astype(np.float64)
            return PointSeries(t, x[:, 2 * n - 1], x[:, n], x[:, :n].sum(axis=1),
                               duty.astype(np.float64))
        every = int(round(1.0 / (sw.record_rate_hz * sw.host.h_s)))
        m.set_input(sp.speed_rpm * RPM, sp.load)
        m.advance(int(round(sw.settle_s / sw.host.h_s)))
        rec = m.run(n_rec * every, record_every=every)
        # behind the ideal speed source inertia 0 is the first lumped element, and
        # the drive turns at exactly the set-point; with the PI it is the top drive
        w_drive = rec["w"][:, 0]
        # twists of all segments (phi[:, 0]: the speed drive's spring, else 0)
        return PointSeries(rec["t"], rec["w_last"], w_drive, rec["phi"].sum(axis=1))


Report = Callable[[dict[str, Any]], None]


def run_chain(sw: Sweep, chain: list[SetPoint], out: Path, done: set[str],
              report: Report) -> list[str]:
    """Run one chain from its first unfinished set-point (the state restored from
    the finished one before it), saving each set-point as it completes.
    Returns the keys computed."""
    first = next((i for i, sp in enumerate(chain) if sp.key not in done), None)
    if first is None:
        return []
    sim = HostSim(sw)
    if first > 0:
        _, arrays = load_point(point_path(out, chain[first - 1]))
        sim.restore(arrays)
    keys = []
    for sp in chain[first:]:
        series = sim.run_point(sp)
        report(save_point(out, sw, sp, series, sim.state()))
        keys.append(sp.key)
    return keys


def _queue_report(q: Any) -> Report:
    return q.put


def _run_chain_worker(sw: Sweep, chain: list[SetPoint], out: Path, done: set[str],
                      q: Any) -> list[str]:
    return run_chain(sw, chain, out, done, _queue_report(q))


class MaxPointsReached(Exception):
    """run_host stopped after max_points new set-points (as if interrupted)."""


@dataclass
class HostRun:
    planned: int
    skipped: int  # finished before this run (--resume)
    computed: list[str]  # keys computed by this run
    complete: bool
    wall_s: float = 0.0


def _ignore_sigint() -> None:
    # workers leave Ctrl-C to the parent, which stops them; their files are atomic
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_host(sw: Sweep, out: str | Path, *, jobs: int | None = None, resume: bool = False,
             max_points: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> HostRun:
    """Simulate every set-point on the host with the C model, ``jobs`` processes
    (default: all cores). Chains are sequential inside, independent of each other.

    ``resume``: keep the finished set-points of ``out`` (the same sweep file only)
    and compute the rest. ``max_points``: stop after that many new set-points (the
    index says incomplete; --resume continues). Ctrl-C stops the workers and keeps
    every finished set-point. ``progress(done, planned)`` after each set-point.
    """
    t0 = time.monotonic()
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not resume:
        raise SweepError(str(out), [f"--out {out} exists and is not empty: allowed a new or "
                                    "empty directory, or --resume to continue its sweep"])
    out.mkdir(parents=True, exist_ok=True)
    done = scan(out, sw)
    chains = sw.chains()
    planned = sum(len(c) for c in chains)
    skipped = len(done)
    pending = [c for c in chains if any(sp.key not in done for sp in c)]
    pending.sort(key=len, reverse=True)  # longest first: better balance
    computed: list[str] = []
    write_index(out, sw, done)

    def on_point(meta: dict[str, Any]) -> None:
        done[meta["key"]] = index_entry(meta)
        computed.append(meta["key"])
        write_index(out, sw, done)
        if progress:
            progress(len(done), planned)
        if max_points is not None and len(computed) >= max_points:
            raise MaxPointsReached

    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(pending)))
    keys = set(done)
    try:
        if n_jobs == 1:
            for c in pending:
                run_chain(sw, c, out, keys, on_point)
        else:
            _run_parallel(sw, pending, out, keys, n_jobs, on_point)
    except MaxPointsReached:
        pass
    finally:
        # the workers are gone: a file one of them was writing when it was stopped
        # is incomplete (its set-point is not done)
        for tmp in (out / POINTS_DIR).glob("*.tmp"):
            tmp.unlink()
        write_index(out, sw, done)
    return HostRun(planned, skipped, computed, len(done) == planned, time.monotonic() - t0)


def _run_parallel(sw: Sweep, chains: list[list[SetPoint]], out: Path, done: set[str],
                  n_jobs: int, on_point: Report) -> None:
    """Chains on a pool of forked workers; their per-set-point reports come back
    through a manager queue, so the parent alone writes the index."""
    ctx = mp.get_context("fork")
    mgr = SyncManager(ctx=ctx)
    mgr.start(_ignore_sigint)
    pool = ctx.Pool(n_jobs, initializer=_ignore_sigint)
    try:
        q = mgr.Queue()
        results = [pool.apply_async(_run_chain_worker, (sw, c, out, done, q)) for c in chains]
        while True:
            try:
                on_point(q.get(timeout=0.1))
                continue
            except queue.Empty:
                pass
            for r in results:
                if r.ready() and not r.successful():
                    r.get()  # re-raises the worker's exception
            if all(r.ready() for r in results):
                break
        while True:  # a worker's reports are queued before its result is ready
            try:
                on_point(q.get_nowait())
            except queue.Empty:
                break
        pool.close()
    finally:
        pool.terminate()
        pool.join()
        mgr.shutdown()
