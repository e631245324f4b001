"""Recordings from another rig: one CSV file per run plus a channel map (TOML)
read into a :class:`stickslip.gap.GapRun` for a model's channels
(docs/diagnosis.md, "Recordings from another rig (CSV)").

The CSV has one header row of column names, then one row per sample. The map
says which column holds each of the model's channels, in which unit (the
table :data:`UNITS`), with an optional scale and offset (value = raw * scale
+ offset, in ``unit``) and the sensor's declared noise (``noise_sd`` and/or
``resolution``, in ``unit``); and where the time is (a time column, or a
declared ``rate_hz``). For the rig model (:data:`RIG`) an encoder angle may
stand in for a speed output: the speed is then derived as our own recordings'
(:func:`stickslip.gap_rig.encoder_speed`).

Bad input is refused with the field named, never clamped or dropped: unknown
units, channels, keys or columns, numbers of the map outside their plausible
range (:data:`LIMITS`, :data:`NOISE_MAX_SI`: a wrong unit or a typo, not a
sensor), missing or non-finite values (with the line number), time stamps that
do not increase or are not uniform within the declared tolerance (no
resampling: the samples must be uniform as recorded).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import docfile
from . import gap_rig as GR
from . import recorder
from .gap import GapRun
from .sim import RigParams

#: unit -> (quantity, SI value of one unit); "count" is 2 pi / cpr rad, per channel
UNITS: dict[str, tuple[str, float]] = {
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0), "rev": ("angle", 2.0 * math.pi),
    "count": ("angle", math.nan),
    "rad/s": ("speed", 1.0), "rpm": ("speed", math.pi / 30.0), "deg/s": ("speed", math.pi / 180.0),
    "N": ("force", 1.0), "kN": ("force", 1e3), "lbf": ("force", 4.4482216152605),
    "kgf": ("force", 9.80665),
    "1": ("ratio", 1.0), "%": ("ratio", 0.01),
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6),
}
#: steps may differ from the median step by this fraction (as `stickslip run` recordings)
TIME_TOLERANCE = 0.01
CHANNEL_KEYS = ("column", "unit", "scale", "offset", "cpr", "noise_sd", "resolution")
NOISE_KEYS = ("noise_sd", "resolution")
#: the plausible range of each number of a channel or time table (inclusive;
#: scale by magnitude, either sign): outside it is a wrong unit or a typo
LIMITS: dict[str, tuple[float, float]] = {
    "scale": (1e-9, 1e9), "offset": (-1e9, 1e9), "cpr": (1.0, 1e7), "rate_hz": (0.1, 1e6),
    "tolerance": (1e-6, 0.5)}
_MEANING = {"cpr": " counts per revolution", "rate_hz": " Hz",
            "tolerance": " (a fraction of the median time step)"}
#: the largest declared noise sd or resolution of a sensor, SI, per quantity (one
#: revolution, ~9500 rpm, 100 kN, the full duty); resolutions down to 1e-9 of it
NOISE_MAX_SI = {"angle": 2.0 * math.pi, "speed": 1e3, "force": 1e5, "ratio": 1.0, "time": 1.0}


class CsvRunError(ValueError):
    """A map or CSV file that cannot be read as a run (the message names the field)."""


@dataclass(frozen=True)
class ModelChannels:
    """What a model takes from a run, by name -> quantity (a UNITS quantity);
    ``speed_from``: speed output -> the angle channel that may stand in for it;
    ``ranges``: SI limits of inputs the model cannot run outside (a value
    outside is refused as read: most likely a wrong unit or scale)."""

    inputs: Mapping[str, str]
    outputs: Mapping[str, str]
    signals: Mapping[str, str] = field(default_factory=dict)
    speed_from: Mapping[str, str] = field(default_factory=dict)
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def quantities(self) -> dict[str, str]:
        """Every channel a map may name."""
        return {**self.inputs, **self.outputs, **self.signals,
                **{a: "angle" for a in self.speed_from.values()}}


#: the rig model's channels (gap_rig.RigGapModel)
RIG = ModelChannels({"duty": "ratio", "force_cmd": "force"},
                    {"w_motor": "speed", "w_rotor1": "speed", "force": "force"},
                    {"theta_rotor1": "angle"},
                    {"w_motor": "theta_motor", "w_rotor1": "theta_rotor1"},
                    {"duty": (-1.0, 1.0), "force_cmd": (0.0, RigParams().normal_max)})


@dataclass(frozen=True)
class Channel:
    """One mapped column: SI value = (raw * scale + offset) * factor."""

    name: str
    column: str
    unit: str
    factor: float                    # SI per unit
    scale: float = 1.0
    offset: float = 0.0
    noise_sd: float | None = None    # in unit
    resolution: float | None = None  # in unit

    def to_si(self, raw: np.ndarray) -> np.ndarray:
        return (raw * self.scale + self.offset) * self.factor

    def noise_si(self) -> float | None:
        """Declared noise sd (white noise and the resolution's uniform error), SI."""
        if self.noise_sd is None and self.resolution is None:
            return None
        return math.hypot(self.noise_sd or 0.0, (self.resolution or 0.0) / math.sqrt(12.0)) \
            * self.factor

    def step_si(self) -> float:
        """An angle's quantisation step, rad (one count unless declared; the map
        refuses other units without one), with its white noise folded in as an
        equivalent step: step_eq^2 / 12 = step^2 / 12 + sd^2."""
        res = 1.0 if self.resolution is None else self.resolution
        return math.hypot(res, math.sqrt(12.0) * (self.noise_sd or 0.0)) * self.factor


@dataclass(frozen=True)
class ChannelMap:
    """A parsed channel map: the time (a column, or a rate) and the channels."""

    channels: dict[str, Channel]
    time: Channel | None
    rate_hz: float | None
    tolerance: float = TIME_TOLERANCE


# ---- the map ----------------------------------------------------------------------------


def _number(where: str, key: str, v: Any) -> float:
    lo, hi = LIMITS[key]
    allowed = (f"allowed a number with {lo:g} <= |scale| <= {hi:g}" if key == "scale"
               else f"allowed {lo:g}..{hi:g}{_MEANING.get(key, '')}")
    if not docfile.is_number(v) or not (lo <= (abs(v) if key == "scale" else v) <= hi):
        raise CsvRunError(f"{where}.{key} = {docfile.show(v)}: {allowed}")
    return float(v)


def _noise(where: str, key: str, v: Any, quantity: str, unit: str, factor: float) -> float:
    """A declared noise sd (>= 0) or resolution (> 0) in ``unit``, within NOISE_MAX_SI."""
    hi = NOISE_MAX_SI[quantity] / factor
    lo = 0.0 if key == "noise_sd" else 1e-9 * hi
    if not docfile.is_number(v) or not lo <= v <= hi:
        raise CsvRunError(f"{where}.{key} = {docfile.show(v)}: allowed {lo:g}..{hi:g} {unit} "
                          f"(up to {NOISE_MAX_SI[quantity]:g} in SI for a {quantity})")
    return float(v)


def _string(where: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise CsvRunError(f"{where} = {v!r}: allowed a non-empty string")
    return v


def _units_of(quantity: str) -> list[str]:
    return [u for u, (q, _) in UNITS.items() if q == quantity]


def _channel(where: str, name: str, quantity: str, t: Any) -> Channel:
    if not isinstance(t, dict):
        raise CsvRunError(f"{where}: a table (column = ..., unit = ...) expected, got {t!r}")
    bad = [k for k in t if k not in CHANNEL_KEYS]
    if bad:
        raise CsvRunError(f"{where}.{bad[0]}: unknown key; allowed: {', '.join(CHANNEL_KEYS)}")
    for k in ("column", "unit"):
        if k not in t:
            raise CsvRunError(f"{where}.{k}: missing")
    column = _string(f"{where}.column", t["column"])
    unit = _string(f"{where}.unit", t["unit"])
    allowed = f"allowed for {name} ({quantity}): {', '.join(_units_of(quantity))}"
    if unit not in UNITS:
        raise CsvRunError(f"{where}.unit = {unit!r}: unknown unit; {allowed}")
    if UNITS[unit][0] != quantity:
        raise CsvRunError(f"{where}.unit = {unit!r}: a unit of {UNITS[unit][0]}; {allowed}")
    if unit == "count" and "cpr" not in t:
        raise CsvRunError(f"{where}.cpr: missing: unit 'count' needs the counts per revolution")
    if unit != "count" and "cpr" in t:
        raise CsvRunError(f"{where}.cpr: only for unit 'count' (unit is {unit!r})")
    factor = 2.0 * np.pi / _number(where, "cpr", t["cpr"]) if unit == "count" else UNITS[unit][1]
    opt = {k: _number(where, k, t[k]) for k in ("scale", "offset") if k in t}
    opt.update({k: _noise(where, k, t[k], quantity, unit, factor) for k in NOISE_KEYS if k in t})
    return Channel(name, column, unit, factor, **opt)


def _time(where: str, t: Any) -> tuple[Channel | None, float | None, float]:
    if not isinstance(t, dict):
        raise CsvRunError(f"{where}: a table expected (column and unit, or rate_hz)")
    keys = ("column", "unit", "rate_hz", "tolerance")
    bad = [k for k in t if k not in keys]
    if bad:
        raise CsvRunError(f"{where}.{bad[0]}: unknown key; allowed: {', '.join(keys)}")
    tol = _number(where, "tolerance", t.get("tolerance", TIME_TOLERANCE))
    if ("rate_hz" in t) == ("column" in t):
        raise CsvRunError(f"{where}: give either column (and unit) or rate_hz")
    if "rate_hz" in t:
        if "unit" in t:
            raise CsvRunError(f"{where}.unit: only with column")
        return None, _number(where, "rate_hz", t["rate_hz"]), tol
    ch = _channel(where, "time", "time", {k: t[k] for k in ("column", "unit") if k in t})
    return ch, None, tol


def parse_map(doc: dict[str, Any], source: str, spec: ModelChannels = RIG) -> ChannelMap:
    """A channel map from its TOML document, checked against the model's channels."""
    bad = [k for k in doc if k not in ("time", "channels")]
    if bad:
        raise CsvRunError(f"{source}: {bad[0]}: unknown section; allowed: time, channels")
    for k in ("time", "channels"):
        if k not in doc:
            raise CsvRunError(f"{source}: [{k}]: missing")
    time, rate, tol = _time(f"{source}: time", doc["time"])
    known = spec.quantities()
    if not isinstance(doc["channels"], dict):
        raise CsvRunError(f"{source}: channels: a table of channels expected")
    chans = {}
    for name, t in doc["channels"].items():
        if name not in known:
            raise CsvRunError(f"{source}: channels.{name}: not a channel of the model; "
                              f"allowed: {', '.join(known)}")
        chans[name] = _channel(f"{source}: channels.{name}", name, known[name], t)
    _check_coverage(source, chans, spec)
    return ChannelMap(chans, time, rate, tol)


def _sources(chans: Mapping[str, Channel], spec: ModelChannels) -> dict[str, str]:
    """Output -> the channel it is read from (itself, or the angle it is derived from)."""
    return {o: o if o in chans else spec.speed_from[o]
            for o in spec.outputs if o in chans or spec.speed_from.get(o) in chans}


def _check_coverage(source: str, chans: Mapping[str, Channel], spec: ModelChannels) -> None:
    for name in [*spec.inputs, *spec.signals]:
        if name not in chans:
            raise CsvRunError(f"{source}: channels.{name}: missing ({spec.quantities()[name]})")
    src = _sources(chans, spec)
    for o in spec.outputs:
        if o not in src:
            alt = f", or the angle {spec.speed_from[o]}" if o in spec.speed_from else ""
            raise CsvRunError(f"{source}: channels.{o}: missing ({spec.outputs[o]}{alt})")
    used = {*spec.inputs, *spec.signals, *src.values()}
    for name, ch in chans.items():
        where = f"{source}: channels.{name}"
        if name not in used:
            raise CsvRunError(f"{where}: not used: the output it stands in for is mapped "
                              "itself (map one of them)")
        noise = [k for k in NOISE_KEYS if getattr(ch, k) is not None]
        if noise and name not in src.values():
            raise CsvRunError(f"{where}.{noise[0]}: noise is declared for outputs (and the "
                              "angles they are derived from) only")
    for o, a in src.items():
        ch = chans[a]
        if a != o and ch.unit != "count" and ch.resolution is None:
            raise CsvRunError(f"{source}: channels.{a}.resolution: missing: {o} is derived from "
                              f"this angle, its noise from the encoder's step (in {ch.unit})")


def load_map(path: str | os.PathLike, spec: ModelChannels = RIG) -> ChannelMap:
    """Read and check a channel map (TOML, whatever the suffix)."""
    try:
        doc = docfile.read(path, "toml")
    except docfile.DocumentError as e:
        raise CsvRunError(str(e)) from None
    return parse_map(doc.data, str(path), spec)


# ---- the CSV ----------------------------------------------------------------------------


def _columns(path: Path, wanted: dict[str, str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The wanted columns (name -> the map field naming it) of a CSV file as
    floats (every cell finite), and each row's line number in the file."""
    try:
        raw = docfile.read_bytes(path, None)    # a regular file: never a device or a pipe
        text = raw.decode("utf-8-sig")          # a spreadsheet's BOM
    except docfile.DocumentError as e:
        raise CsvRunError(str(e)) from None
    except UnicodeDecodeError as e:
        raise CsvRunError(f"{path}: not UTF-8 text (byte {e.start})") from None
    rd = csv.reader(io.StringIO(text, newline=""))
    rows, lines = [], []
    try:
        header = [h.strip() for h in next(rd, [])]
        for row in rd:
            if not row:              # a blank line holds no values
                continue
            if len(row) != len(header):
                raise CsvRunError(f"{path} line {rd.line_num}: {len(row)} fields, the header "
                                  f"has {len(header)}")
            rows.append(row)
            lines.append(rd.line_num)
    except csv.Error as e:           # a NUL byte, a field beyond the csv module's limit
        raise CsvRunError(f"{path} line {rd.line_num}: not readable as CSV ({e})") from None
    out = {}
    for c, by in wanted.items():
        if header.count(c) != 1:
            raise CsvRunError(f"{path}: column {c!r} ({by}) " + (
                "appears twice in the header" if header.count(c)
                else f"not in the header ({', '.join(header)})"))
        j = header.index(c)
        try:
            x = np.array([float(r[j]) for r in rows])
        except ValueError:
            k = next(i for i, r in enumerate(rows) if not _is_float(r[j]))
            raise CsvRunError(f"{path} line {lines[k]}: column {c!r} = {rows[k][j]!r}: "
                              "not a number") from None
        bad = np.flatnonzero(~np.isfinite(x))
        if len(bad):
            raise CsvRunError(f"{path} line {lines[bad[0]]}: column {c!r} = {rows[bad[0]][j]!r}:"
                              " missing or not finite (no value is filled in or dropped)")
        out[c] = x
    return out, np.array(lines)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _rate(path: Path, cmap: ChannelMap, cols: dict[str, np.ndarray], lines: np.ndarray
          ) -> float:
    """The sample rate: declared, or from the time column (uniform within the tolerance)."""
    if cmap.time is None:
        assert cmap.rate_hz is not None
        return cmap.rate_hz
    tc = cmap.time
    t = tc.to_si(cols[tc.column])
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if len(back):
        i = int(back[0])
        raise CsvRunError(f"{path} line {lines[i + 1]}: time column {tc.column!r}: not "
                          f"increasing ({cols[tc.column][i + 1]:g} after "
                          f"{cols[tc.column][i]:g} {tc.unit})")
    rate = 1.0 / float(np.median(dt))
    off = np.flatnonzero(np.abs(dt * rate - 1.0) > cmap.tolerance)
    if len(off):
        i = int(off[0])
        raise CsvRunError(f"{path} line {lines[i + 1]}: time column {tc.column!r}: the step "
                          f"to this row is {dt[i] / tc.factor:g} {tc.unit}, the median "
                          f"{1.0 / rate / tc.factor:g} {tc.unit} (time.tolerance "
                          f"{cmap.tolerance:g}): samples must be uniform; resample the run or "
                          "split it at the gap")
    return rate


def read_csv(path: str | os.PathLike, cmap: ChannelMap, spec: ModelChannels = RIG,
             name: str | None = None) -> GapRun:
    """One run from a CSV file through a channel map (name: the file's stem)."""
    p = Path(path)
    used = {c.column: f"channels.{k}.column" for k, c in cmap.channels.items()}
    if cmap.time is not None:
        used.setdefault(cmap.time.column, "time.column")
    cols, lines = _columns(p, used)
    if len(lines) < 3:
        raise CsvRunError(f"{p}: {len(lines)} data rows, need at least 3")
    rate = _rate(p, cmap, cols, lines)
    si = {k: ch.to_si(cols[ch.column]) for k, ch in cmap.channels.items()}
    for k, (lo, hi) in spec.ranges.items():
        out = np.flatnonzero((si[k] < lo) | (si[k] > hi))
        if len(out):
            ch, i = cmap.channels[k], int(out[0])
            raise CsvRunError(f"{p} line {lines[i]}: column {ch.column!r} = "
                              f"{cols[ch.column][i]:g} is {k} = {si[k][i]:g}, outside "
                              f"{lo:g}..{hi:g} (SI): check channels.{k}.unit ({ch.unit!r}), "
                              "scale and offset")
    outputs, noise = {}, {}
    for o, src in _sources(cmap.channels, spec).items():
        ch = cmap.channels[src]
        if src == o:
            outputs[o] = si[o]
            sd = ch.noise_si()
        else:
            outputs[o], sd = GR.encoder_speed(si[src], ch.step_si(), rate)
        if sd is not None:
            noise[o] = sd
    # the angles speeds were derived from stay as signals (the model may restart from them)
    signals = {k: v for k, v in si.items() if k in spec.signals or k in spec.speed_from.values()}
    return GapRun(name or p.stem, rate, {k: si[k] for k in spec.inputs}, outputs,
                  signals, {}, noise)


def read_runs(paths: list[Path], maps: list[Path], spec: ModelChannels = RIG) -> list[GapRun]:
    """Runs from CSV files: one map for all of them, or one per file."""
    if len(maps) not in (1, len(paths)):
        raise CsvRunError(f"--map: {len(maps)} maps for {len(paths)} CSV files (give one for "
                          "all, or one per file)")
    parsed = [load_map(m, spec) for m in maps]
    return [read_csv(p, parsed[i if len(parsed) > 1 else 0], spec)
            for i, p in enumerate(paths)]


# ---- export of our own recordings ---------------------------------------------------------


def export_csv(recording: recorder.Recording | str | os.PathLike, out_csv: str | os.PathLike
               ) -> Path:
    """Write one of our recordings as a CSV file and its channel map (next to
    it, ``.toml``): the board's time and encoder counts as recorded, the
    model's inputs and force reading as :func:`gap_rig.run_from_recording`
    makes them (the counts one row later, as it takes them: each row's counts
    are the state at the end of that row's duty). Returns the map's path."""
    rec = recording if isinstance(recording, recorder.Recording) else recorder.load(recording)
    out = Path(out_csv)
    run = GR.run_from_recording(out.stem, rec)
    params = rec.header.get("params", {})
    d = rec.data
    n = run.n
    table = np.column_stack([d["t_us"][:n], run.inputs["duty"], run.inputs["force_cmd"],
                             d["count_motor"][1:n + 1], d["count_rotor"][1:n + 1],
                             run.outputs["force"]])
    np.savetxt(out, table, fmt=["%d", "%.17g", "%.17g", "%d", "%d", "%.17g"], delimiter=",",
               header="t_us,duty,force_cmd,count_motor,count_rotor1,force", comments="")
    path = out.with_suffix(".toml")
    path.write_text(MAP_TEMPLATE.format(
        source=rec.path, cpr_m=f'{float(params.get("CPR_MOTOR", 2048)):.17g}',
        cpr_r=f'{float(params.get("CPR_ROTOR", 2048)):.17g}', force_sd=run.noise["force"]))
    return path


MAP_TEMPLATE = """\
# channel map of an exported stickslip recording ({source})
# (format: docs/diagnosis.md, "Recordings from another rig (CSV)")

[time]
column = "t_us"            # the board's time stamps
unit = "us"

[channels.duty]            # the applied H-bridge duty, -1..1
column = "duty"
unit = "1"

[channels.force_cmd]       # the schedule's force set-point
column = "force_cmd"
unit = "N"

[channels.theta_motor]     # w_motor is derived from the motor encoder
column = "count_motor"
unit = "count"
cpr = {cpr_m}
offset = 0.5               # a count stands for the middle of its step
# resolution: one count (the default for unit "count")

[channels.theta_rotor1]    # the rotor-1 angle, and w_rotor1 derived from it
column = "count_rotor1"
unit = "count"
cpr = {cpr_r}
offset = 0.5

[channels.force]           # the force reading
column = "force"
unit = "N"
noise_sd = {force_sd!r}    # the reading's noise and resolution, combined
"""


__all__ = ["CHANNEL_KEYS", "Channel", "ChannelMap", "CsvRunError", "ModelChannels", "RIG",
           "TIME_TOLERANCE", "UNITS", "export_csv", "load_map", "parse_map", "read_csv",
           "read_runs"]
