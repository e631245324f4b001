"""Experiment files: a set-point schedule for ``stickslip run``.

TOML (or JSON with the same structure)::

    rate_hz = 1000            # telemetry rate, integer 1..1000: a divisor of the rig
                              # image's 1 kHz control rate (1, 2, 4, 5, 8, 10, ...)
    mode = "rig"              # optional, default "rig" (not "idle": it turns
                              # everything off, set-points included)
    flush_interval_s = 0.2    # optional: recording flush interval, 0.01..10 s
    [params]                  # optional: board parameters, names and ranges from protocol.h
    SPEED_KP = 0.004
    [[steps]]                 # one or more
    duration_s = 5.0          # >= 0.1 s (MIN_STEP_S: each set-point is a command
                              # over the serial link)
    speed_rpm = 55.0          # the speed PI set-point, RPM ...
    force_n = 7.5             # brake normal force, N, >= 0
    [[steps]]
    duration_s = 3.0
    duty = 0.4                # ... or open-loop duty -1..1 (exactly one of the two)
    force_n = 0.0

HIL scenarios (``stickslip hil``) add ``mode = "hil"`` and a table::

    [hil]
    model = "ds2"             # rig | ds2 | dsn: the model the board steps
    step_rate_hz = 1000       # its step rate (2 MHz / rate must be an integer)
    n_dof = 6                 # dsn only: inertias
    one_step_checks = 20      # optional: one-step comparisons from the board's state

and then the rig model takes ``duty`` and ``force_n`` (brake normal force)
per step; the drill strings take ``speed_rpm`` (surface speed) and
``force_n`` (weight on bit, N). ``rate_hz`` is the telemetry rate (it must
divide step_rate_hz); steps are at least MIN_STEP_S long here too.

Every error names the field, the value and what is allowed; they are all
reported at once (:class:`ExperimentError`), before anything runs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from . import docfile
from . import protocol as P
from .docfile import is_int as _int
from .docfile import is_number as _num
from .docfile import show

MAX_DURATION_S = 7 * 24 * 3600.0
#: The rig image's control step rate, Hz: its telemetry rates are the divisors of it.
CONTROL_RATE_HZ = int(P.lib.FW_RIG_CONTROL_HZ)
#: The board's telemetry cap, frames/s (protocol.c, FW_CMD_STREAM; HIL images too).
MAX_RATE_HZ = 1000
#: The shortest step the host can schedule: each set-point goes over the serial
#: link as a command, 1-16 ms each on a real USB port.
MIN_STEP_S = 0.1


class ExperimentError(ValueError):
    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + ("; ".join(problems) if len(problems) == 1 else
                                          "\n  " + "\n  ".join(problems)))


@dataclass
class Step:
    duration_s: float
    force_n: float
    speed_rpm: float | None = None
    duty: float | None = None

    def describe(self) -> str:
        drive = f"{self.speed_rpm:g} RPM" if self.speed_rpm is not None else f"duty {self.duty:g}"
        return f"{drive}, {self.force_n:g} N for {self.duration_s:g} s"


HIL_MODELS = ("rig", "ds2", "dsn")


@dataclass
class HilSpec:
    """The [hil] table: which model the board steps, how fast."""

    model: str
    step_rate_hz: int
    n_dof: int = 0
    one_step_checks: int = 20


@dataclass
class Experiment:
    rate_hz: int
    steps: list[Step]
    mode: str = "rig"
    flush_interval_s: float = 0.2
    params: dict[str, float] = field(default_factory=dict)
    source: str = ""
    hil: HilSpec | None = None

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.steps)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["steps"] = [{k: v for k, v in s.items() if v is not None} for s in d["steps"]]
        return d

    def check_against_board(self, board_params: dict[str, float]) -> None:
        """Set-points against the board's limits (OVERSPEED_RPM, MAX_FORCE), and
        the servo range's order, with the file's own params applied first.
        ExperimentError before anything runs."""
        eff = dict(board_params)
        eff.update(self.params)
        problems = []
        lo, hi = eff.get("SERVO_MIN_US"), eff.get("SERVO_MAX_US")
        if lo is not None and hi is not None and lo > hi:
            given = [k for k in ("SERVO_MIN_US", "SERVO_MAX_US") if k in self.params]
            problems.append(f"params.{given[0] if given else 'SERVO_MIN_US'}: SERVO_MIN_US = "
                            f"{lo:g} > SERVO_MAX_US = {hi:g} (with the board's values): allowed "
                            f"SERVO_MIN_US <= SERVO_MAX_US")
        osp = eff.get("OVERSPEED_RPM")
        fmax = eff.get("MAX_FORCE")
        for i, s in enumerate(self.steps):
            if osp is not None and s.speed_rpm is not None and abs(s.speed_rpm) >= osp:
                problems.append(f"steps[{i}].speed_rpm = {s.speed_rpm:g}: allowed |speed| < "
                                f"OVERSPEED_RPM = {osp:g} RPM (the board's over-speed cutoff)")
            if fmax is not None and s.force_n > fmax:
                problems.append(f"steps[{i}].force_n = {s.force_n:g}: allowed 0 .. "
                                f"MAX_FORCE = {fmax:g} N")
        if problems:
            raise ExperimentError(self.source, problems)


def parse(doc: Any, source: str = "<experiment>") -> Experiment:
    """Validate a parsed document (dict) into an :class:`Experiment`."""
    problems: list[str] = []
    if not isinstance(doc, dict):
        raise ExperimentError(source, [f"the document is a {type(doc).__name__}, allowed: a table"])
    known = {"rate_hz", "mode", "flush_interval_s", "params", "steps", "hil"}
    for k in doc:
        if k not in known:
            problems.append(f"{k} = {show(doc[k])}: unknown field; allowed: "
                            f"{', '.join(sorted(known))}")

    rate = doc.get("rate_hz")
    rate_ok = _int(rate) and 1 <= rate <= MAX_RATE_HZ
    if rate is None:
        problems.append(f"rate_hz is missing: allowed an integer 1..{MAX_RATE_HZ} (telemetry "
                        "frames/s)")
    elif not rate_ok:
        problems.append(f"rate_hz = {show(rate)}: allowed an integer 1..{MAX_RATE_HZ}")

    mode = doc.get("mode", "rig")
    modes = [n[len("FW_MODE_"):].lower() for n, _ in sorted(P.MODE.items(), key=lambda kv: kv[1])]
    if not isinstance(mode, str) or mode.lower() not in modes:
        problems.append(f"mode = {show(mode)}: allowed one of {', '.join(modes)}")
        mode = "rig"
    mode = mode.lower()
    if mode != "hil" and rate_ok and CONTROL_RATE_HZ % rate:
        # the rig image sends one frame every k control steps
        divisors = ", ".join(str(k) for k in range(1, CONTROL_RATE_HZ + 1)
                             if CONTROL_RATE_HZ % k == 0)
        problems.append(f"rate_hz = {rate}: allowed a divisor of {CONTROL_RATE_HZ}: {divisors} "
                        "(the rig image's control rate)")
    hil = _parse_hil(doc.get("hil"), mode, rate, problems)

    fl = doc.get("flush_interval_s", 0.2)
    if not _num(fl) or not 0.01 <= fl <= 10:
        problems.append(f"flush_interval_s = {show(fl)}: allowed a number 0.01..10")

    params: dict[str, float] = {}
    praw = doc.get("params", {})
    if not isinstance(praw, dict):
        problems.append(f"params = {show(praw)}: allowed a table of parameter = value")
        praw = {}
    for name, v in praw.items():
        key = str(name).upper()
        if key not in P.PARAM_BY_NAME:
            problems.append(f"params.{name} = {show(v)}: unknown parameter; allowed: "
                            f"{', '.join(P.PARAM_BY_NAME)}")
            continue
        info = P.PARAM_BY_NAME[key]
        if not _num(v):
            problems.append(f"params.{name} = {show(v)}: allowed a number {info.lo:g}..{info.hi:g} "
                            f"{info.unit}")
            continue
        try:
            info.check(v)
        except ValueError:
            problems.append(f"params.{name} = {show(v)}: allowed {info.lo:g}..{info.hi:g} "
                            f"{info.unit}")
            continue
        params[key] = float(v)

    steps: list[Step] = []
    sraw = doc.get("steps")
    if sraw is None:
        problems.append("steps is missing: allowed a list of one or more steps "
                        "(duration_s, speed_rpm or duty, force_n)")
        sraw = []
    elif not isinstance(sraw, list) or not sraw:
        problems.append(f"steps = {show(sraw)}: allowed a non-empty list of steps")
        sraw = []
    elif mode == "idle":
        problems.append("mode = 'idle': allowed 'rig' for set-point steps (idle turns "
                        "everything off)")
    step_keys = {"duration_s", "speed_rpm", "duty", "force_n"}
    for i, s in enumerate(sraw):
        where = f"steps[{i}]"
        if not isinstance(s, dict):
            problems.append(f"{where} = {show(s)}: allowed a table (duration_s, speed_rpm or duty, "
                            "force_n)")
            continue
        bad = False
        for k in s:
            if k not in step_keys:
                problems.append(f"{where}.{k} = {show(s[k])}: unknown field; allowed: "
                                f"{', '.join(sorted(step_keys))}")
                bad = True
        d = s.get("duration_s")
        if d is None or not _num(d) or not 0 < d <= MAX_DURATION_S:
            problems.append(f"{where}.duration_s = {show(d)}: allowed a number > 0 and <= "
                            f"{MAX_DURATION_S:g} s")
            bad = True
        elif d < MIN_STEP_S:
            problems.append(f"{where}.duration_s = {show(d)}: allowed >= {MIN_STEP_S:g} s: the "
                            "host applies each set-point over the serial link, 1-16 ms per "
                            "command on a real USB port; shorter steps would be stretched")
            bad = True
        f = s.get("force_n")
        if f is None or not _num(f) or f < 0:
            problems.append(f"{where}.force_n = {show(f)}: allowed a number >= 0 (N)")
            bad = True
        sp, du = s.get("speed_rpm"), s.get("duty")
        if (sp is None) == (du is None):
            problems.append(f"{where}: speed_rpm = {show(sp)}, duty = {show(du)}: allowed "
                            "exactly one of speed_rpm (RPM) or duty (-1..1)")
            bad = True
        elif sp is not None and not _num(sp):
            problems.append(f"{where}.speed_rpm = {show(sp)}: allowed a finite number (RPM)")
            bad = True
        elif du is not None and (not _num(du) or not -1 <= du <= 1):
            problems.append(f"{where}.duty = {show(du)}: allowed a number -1..1")
            bad = True
        if not bad and hil is not None:
            need = "duty" if hil.model == "rig" else "speed_rpm"
            if (du if need == "duty" else sp) is None:
                what = ("duty (-1..1): the rig model is driven by the motor duty" if need == "duty"
                        else "speed_rpm: a drill string is driven by its surface speed")
                problems.append(f"{where}: hil.model = {show(hil.model)} needs {what}")
                bad = True
        if not bad:
            steps.append(Step(float(d), float(f), None if sp is None else float(sp),
                              None if du is None else float(du)))
    if problems:
        raise ExperimentError(source, problems)
    return Experiment(int(rate), steps, mode, float(fl), params, source, hil)


def _parse_hil(raw: Any, mode: str, rate: Any, problems: list[str]) -> HilSpec | None:
    if mode != "hil":
        if raw is not None:
            problems.append(f"hil = {show(raw)}: the [hil] table is only allowed with "
                            "mode = \"hil\"")
        return None
    if not isinstance(raw, dict):
        problems.append(f"hil = {show(raw)}: mode = \"hil\" needs a [hil] table (model, "
                        "step_rate_hz, n_dof for dsn)")
        return None
    n_bad = len(problems)
    known = {"model", "step_rate_hz", "n_dof", "one_step_checks"}
    for k in raw:
        if k not in known:
            problems.append(f"hil.{k} = {show(raw[k])}: unknown field; allowed: "
                            f"{', '.join(sorted(known))}")
    model = raw.get("model")
    if model not in HIL_MODELS:
        problems.append(f"hil.model = {show(model)}: allowed one of {', '.join(HIL_MODELS)}")
    sr = raw.get("step_rate_hz")
    if not _int(sr) or not 50 <= sr <= 4000 or 2_000_000 % sr:
        problems.append(f"hil.step_rate_hz = {show(sr)}: allowed an integer 50..4000 that divides "
                        "2000000 (the board's 2 MHz step timer)")
    elif _int(rate) and 1 <= rate <= MAX_RATE_HZ and (rate > sr or sr % rate):
        problems.append(f"rate_hz = {show(rate)}: allowed a divisor of hil.step_rate_hz = {sr} "
                        "(one frame every k steps)")
    nd = raw.get("n_dof", 0)
    if model == "dsn":
        if not _int(nd) or not 2 <= nd <= 64:
            problems.append(f"hil.n_dof = {show(nd)}: allowed an integer 2..64 (the board's "
                            "largest is in its NACK)")
    elif "n_dof" in raw:
        problems.append(f"hil.n_dof = {show(nd)}: only for hil.model = \"dsn\"")
    checks = raw.get("one_step_checks", 20)
    if not _int(checks) or not 0 <= checks <= 1000:
        problems.append(f"hil.one_step_checks = {show(checks)}: allowed an integer 0..1000")
    if len(problems) > n_bad:
        return None
    return HilSpec(str(model), int(sr), int(nd) if model == "dsn" else 0, int(checks))


def load(path: str | Path) -> Experiment:
    """Read and validate an experiment file (.toml or .json)."""
    try:
        doc = docfile.read(path)
    except docfile.DocumentError as e:
        raise ExperimentError(str(path), [e.problem]) from None
    return parse(doc.data, str(path))
