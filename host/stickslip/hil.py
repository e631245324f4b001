"""Hardware in the loop: the board steps a sim_c model, the host checks it.

A run (:func:`run_scenario`) drives an HIL image (a real Uno or the simulated
board) through a scenario's set-points while it streams ``fw_hil_telemetry``;
then it takes one-step samples (pause, read the board's whole state, step once,
read again). :func:`compare` replays exactly the inputs the board reports it
applied, from the step it applied them, on the host with sim_c in float (the
board's arithmetic) and with the independent double-precision reference, and
returns verdicts; :mod:`stickslip.hil_report` writes the report.

Lost frames are counted from the step counter and the frame seq, and the
comparisons use only the frames that arrived: nothing is interpolated.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import experiment as X
from . import metrics as M
from . import protocol as P
from . import reference as R
from .rig import Rig
from .stream_counts import unwrap_u32
from .sim import DS2Params, DSNParams, Model, ParameterError, RigParams, SimSettings

L = P.lib

MODEL_IDS = {"rig": L.FW_HIL_RIG, "ds2": L.FW_HIL_DS2, "dsn": L.FW_HIL_DSN}
MODEL_NAMES = {v: k for k, v in MODEL_IDS.items()}
RPM = 2.0 * np.pi / 60.0

#: Tolerances of the comparisons (what each verdict checks is in compare()).
ONE_STEP_REL_TOL = 1e-6        # one step from the board's own state
TRAJ_FLOAT_REL_TOL = 1e-5      # board vs host float over the short horizon
TRAJ_HORIZON_S = 2.0
STATS_FLOAT_REL_TOL = 1e-3     # severity, period, amplitude: board vs host float
STATS_REF_REL_TOL = 0.05       # board vs double reference (Euler at the board's step)
STICK_FRACTION_ABS_TOL = 0.03
LATENCY_P99_TOL_S = 0.05


class HilError(RuntimeError):
    """The board is not an HIL image, or a HIL run could not be carried out."""


def model_params(model: str, n_dof: int = 0) -> RigParams | DS2Params | DSNParams:
    """The parameter set the board compiles in: sim_c's defaults."""
    if model == "rig":
        return RigParams()
    if model == "ds2":
        return DS2Params()
    if model == "dsn":
        return DSNParams(n_dof=n_dof)
    raise ValueError(f"model {model!r} is not one of {', '.join(MODEL_IDS)}")


def host_model(model: str, rate_hz: int, n_dof: int = 0, precision: str = "float") -> Model:
    """The host twin of the board's model: same parameters, h = 1.0f / rate."""
    return Model(model_params(model, n_dof), SimSettings(h=1.0 / rate_hz), precision=precision)


def drive_input(model: str, step: X.Step) -> float:
    """ss_model input u of a scenario step, as the board computes it (float)."""
    if model == "rig":
        return float(np.float32(round(step.duty * 32767) / np.float32(32767.0)))
    return float(np.float32(step.speed_rpm) * np.float32(RPM))


# ---- the board side ------------------------------------------------------------------


@dataclass
class HilState:
    """The board's whole model state at one step (fw_hil_state, all chunks)."""

    step: int
    model: int
    n: int
    x: np.ndarray  # float32, length nx
    slip_dir: int
    stuck: int
    turns: int
    u: float
    normal: float
    running: bool


class HilBoard:
    """HIL commands on a connected :class:`Rig` whose board runs the HIL image."""

    def __init__(self, rig: Rig) -> None:
        if rig.info.get("image") != L.FW_IMAGE_HIL:
            raise HilError(f"the board on {rig.port} runs the rig image, not the HIL image: "
                           "flash out/firmware/hil.hex (make firmware) or use --sim")
        self.rig = rig

    def configure(self, model: str, rate_hz: int, n_dof: int = 0) -> dict[str, Any]:
        cfg = P.pack("fw_hil_config", model=MODEL_IDS[model], n_dof=n_dof, rate_hz=rate_hz)
        return P.unpack("fw_hil_config", self.rig.command(L.FW_CMD_HIL_CONFIG, cfg))

    def run(self, steps: int | None = None) -> dict[str, Any]:
        """Run ``steps`` more steps then pause (None: run on)."""
        n = L.FW_HIL_RUN_FREE if steps is None else int(steps)
        return P.unpack("fw_hil_run", self.rig.command(L.FW_CMD_HIL_RUN, n.to_bytes(4, "little")))

    def pause(self) -> int:
        return int(P.unpack("fw_hil_run", self.rig.command(L.FW_CMD_HIL_RUN, bytes(4)))["step"])

    def state(self) -> HilState:
        chunks: list[dict[str, Any]] = []
        off = 0
        while True:
            c = P.unpack("fw_hil_state", self.rig.command(L.FW_CMD_HIL_STATE, bytes([off])))
            if chunks and (c["step"] != chunks[0]["step"]):
                raise HilError("the board stepped while its state was read; pause it first")
            chunks.append(c)
            off += c["x_count"]
            if off >= c["nx"] or c["x_count"] == 0:
                break
        x = np.concatenate([np.asarray(c["x"][: c["x_count"]], dtype=np.float32) for c in chunks])
        c = chunks[0]
        return HilState(int(c["step"]), int(c["model"]), int(c["n"]), x, int(c["slip_dir"]),
                        int(c["stuck"]), int(c["turns"]), float(c["u"]), float(c["normal"]),
                        bool(c["running"]))

    def wait_paused(self, timeout_s: float = 10.0) -> HilState:
        end = time.monotonic() + timeout_s
        while True:
            s = self.state_head()
            if not s["running"]:
                return self.state()
            if time.monotonic() > end:
                raise HilError(f"the board did not pause within {timeout_s:g} s")
            time.sleep(0.002)

    def state_head(self) -> dict[str, Any]:
        return P.unpack("fw_hil_state", self.rig.command(L.FW_CMD_HIL_STATE, b"\x00"))

    def set_inputs(self, model: str, step: X.Step) -> None:
        if model == "rig":
            self.rig.set_duty(step.duty)
        else:
            self.rig.set_speed_rpm(step.speed_rpm)
        self.rig.set_force(step.force_n)


@dataclass
class HilRun:
    """Everything a HIL run recorded (inputs to :func:`compare`)."""

    spec: X.HilSpec
    scenario: dict[str, Any]
    config: dict[str, Any]
    version: dict[str, Any]
    frames: np.ndarray                   # fw_hil_telemetry structured array, as received
    rx_time: np.ndarray                  # host receive time of each frame, s (monotonic)
    losses: dict[str, int]
    one_step: list[tuple[HilState, HilState]]
    pings_s: np.ndarray
    status_before: dict[str, Any]
    status_after: dict[str, Any]
    input_commands: int                  # input changes the board acknowledged
    link_stats: dict[str, Any] = field(default_factory=dict)
    one_step_retaken: int = 0            # samples whose inputs changed under them


def check_scenario(exp: X.Experiment) -> None:
    """Set-points against the model's own limits (the C validation), before
    anything runs: ExperimentError naming the step."""
    spec = exp.hil
    if spec is None:
        raise X.ExperimentError(exp.source, ['mode = "hil" and a [hil] table are needed'])
    try:
        m = host_model(spec.model, spec.step_rate_hz, spec.n_dof)
    except ParameterError as e:
        raise X.ExperimentError(exp.source, [f"hil: {e}"]) from None
    problems = []
    for i, s in enumerate(exp.steps):
        try:
            m.set_input(drive_input(spec.model, s), s.force_n)
        except ParameterError as e:
            problems.append(f"steps[{i}]: {e}")
    if problems:
        raise X.ExperimentError(exp.source, problems)


def run_scenario(rig: Rig, exp: X.Experiment, *, n_pings: int = 50,
                 progress: Callable[[float, float], None] | None = None) -> HilRun:
    """Run a HIL scenario on the board behind ``rig``. Step durations are counted
    in model steps (the board's clock), so a simulated board that runs faster
    than real time keeps the schedule."""
    check_scenario(exp)
    hb = HilBoard(rig)
    # the board's host-silence timeout counts board time, which a simulated board
    # runs several times faster than the wall clock: a host stall of a fraction
    # of a second would zero the inputs mid-scenario. The longest timeout for the
    # run, the previous one restored after.
    timeout_ms = rig.get_param("TIMEOUT_MS")
    rig.set_param("TIMEOUT_MS", P.param("TIMEOUT_MS").hi)
    try:
        return _run_scenario(rig, exp, hb, n_pings, progress)
    finally:
        if rig.link.alive:
            rig.set_param("TIMEOUT_MS", timeout_ms)


def _run_scenario(rig: Rig, exp: X.Experiment, hb: HilBoard, n_pings: int,
                  progress: Callable[[float, float], None] | None) -> HilRun:
    spec = exp.hil
    assert spec is not None
    rig.set_mode("hil")
    cfg = hb.configure(spec.model, spec.step_rate_hz, spec.n_dof)
    status_before = rig.status()
    pings = [rig.ping() for _ in range(n_pings)]
    rig.start_stream(exp.rate_hz)
    frames: list[np.ndarray] = []
    rx: list[np.ndarray] = []
    last_step = 0

    def take() -> None:
        nonlocal last_step
        pk = rig.link.take_telemetry()
        good = [(t, p.payload) for t, p in pk if p.id == L.FW_MSG_HIL_TELEMETRY
                and len(p.payload) == P.sizeof("fw_hil_telemetry")]
        if len(good) != len(pk):
            rig.link.stats.bad_replies += len(pk) - len(good)
        if good:
            a = P.telemetry_array([g for _, g in good], "fw_hil_telemetry")
            frames.append(a)
            rx.append(np.array([t for t, _ in good]))
            last_step = int(a["step"][-1])

    n_inputs = 0
    total = sum(round(s.duration_s * spec.step_rate_hz) for s in exp.steps)
    target = 0
    try:
        for s in exp.steps:
            # two inputs change at one step boundary: pause around the change
            # (the model does not see the pause; the board timestamps the change)
            hb.pause()
            hb.set_inputs(spec.model, s)
            hb.run(None)
            n_inputs += 1
            target += round(s.duration_s * spec.step_rate_hz)
            t_wait = time.monotonic()
            while last_step < target:
                time.sleep(0.01)
                pings.append(rig.ping())
                before = last_step
                take()
                if progress:
                    progress(last_step, total)
                if last_step > before:
                    t_wait = time.monotonic()
                elif time.monotonic() - t_wait > 5.0:
                    raise HilError(f"no telemetry for 5 s at step {last_step} of {total}")
        hb.pause()
    finally:
        if rig.link.alive:
            rig.stop_stream()
    take()
    data = (np.concatenate(frames) if frames else np.zeros(0, P.HIL_TELEMETRY_DTYPE))
    rx_time = np.concatenate(rx) if rx else np.zeros(0)
    losses = rig.stream_losses(data)

    one: list[tuple[HilState, HilState]] = []
    gaps = np.random.default_rng(1).integers(1, max(2, spec.step_rate_hz // 20), spec.one_step_checks)
    retaken = 0
    for g in gaps:
        for _ in range(3):
            hb.run(int(g))
            s0 = hb.wait_paused()
            hb.run(1)
            s1 = hb.wait_paused()
            # a sample whose inputs changed under it (the host-silence timeout
            # zeroes them when the host stalls) says nothing about the step
            if s1.step == s0.step + 1 and (s1.u, s1.normal) == (s0.u, s0.normal):
                one.append((s0, s1))
                break
            retaken += 1
            hb.set_inputs(spec.model, exp.steps[-1])
    status_after = rig.status()
    return HilRun(spec, exp.as_dict(), cfg, dict(rig.info), data, rx_time, losses, one,
                  np.asarray(pings), status_before, status_after, n_inputs,
                  rig.link.stats.as_dict(), retaken)


# ---- the host side ---------------------------------------------------------------------


def input_schedule(frames: np.ndarray) -> list[tuple[int, float, float]]:
    """(step, u, normal): the inputs the board reports, from the step it applied them."""
    seen: dict[int, tuple[float, float]] = {}
    for s, u, nf in zip(frames["input_step"], frames["u"], frames["normal"]):
        seen.setdefault(int(s), (float(u), float(nf)))
    return [(s, u, nf) for s, (u, nf) in sorted(seen.items())]


def replay_float(run: HilRun, frames: np.ndarray) -> dict[str, np.ndarray]:
    """sim_c float on the host, fed the board's inputs at the board's steps,
    sampled at every received frame's step."""
    spec = run.spec
    m = host_model(spec.model, spec.step_rate_hz, spec.n_dof)
    sched = input_schedule(frames)
    steps = unwrap_u32(frames["step"])
    cpr_top = int(run.scenario.get("params", {}).get("CPR_MOTOR", 0)) or _param_default("CPR_MOTOR")
    cpr_bit = int(run.scenario.get("params", {}).get("CPR_ROTOR", 0)) or _param_default("CPR_ROTOR")
    nx, n = m.nx, m.n
    xs = np.zeros((len(steps), nx), dtype=np.float32)
    counts = np.zeros((len(steps), 2), dtype=np.int64)
    stuck = np.zeros(len(steps), dtype=np.int8)
    slip = np.zeros(len(steps), dtype=np.int8)
    k = 0

    def apply_due() -> None:
        nonlocal k
        while k < len(sched) and sched[k][0] <= m.steps:
            m.set_input(sched[k][1], sched[k][2])
            k += 1

    for i, target in enumerate(steps):
        apply_due()
        while m.steps < target:
            nxt = sched[k][0] if k < len(sched) else target
            m.advance(int(min(target, nxt) - m.steps))
            apply_due()
        xs[i] = m.state
        counts[i] = (m.encoder_count(0, cpr_top), m.encoder_count(n - 1, cpr_bit))
        stuck[i], slip[i] = m.stuck, m.slip_dir
    return {"steps": steps, "x": xs, "counts": counts, "stuck": stuck, "slip_dir": slip,
            "n": np.array(n)}


def _param_default(name: str) -> int:
    return int(P.PARAM_BY_NAME[name].default)


def replay_reference(run: HilRun, frames: np.ndarray) -> dict[str, Any]:
    """The double-precision reference (scipy, exact stick/slip events) with the
    same piecewise-constant inputs, at every received frame's time."""
    spec = run.spec
    h = float(np.float32(1.0 / spec.step_rate_hz))
    t = unwrap_u32(frames["step"]) * h
    sched = [(s * h, u, nf) for s, u, nf in input_schedule(frames)]
    return R.simulate_schedule(model_params(spec.model, spec.n_dof), sched, t,
                               SimSettings(h=h))


def board_x(frames: np.ndarray, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """The state values each frame carries, as an (F, nx) array with a mask of
    which entries the frame had (the chunk rotates when nx > FW_HIL_TLM_X)."""
    F = len(frames)
    x = np.zeros((F, nx), dtype=np.float32)
    have = np.zeros((F, nx), dtype=bool)
    for i in range(F):
        o, c = int(frames["x_off"][i]), int(frames["x_count"][i])
        c = min(c, nx - o)
        x[i, o:o + c] = frames["x"][i][:c]
        have[i, o:o + c] = True
    return x, have


def state_groups(n: int) -> list[tuple[str, slice]]:
    return [("twists", slice(0, n)), ("speeds", slice(n, 2 * n)), ("drive/LuGre", slice(2 * n, 2 * n + 3))]


def rel_error(a: np.ndarray, b: np.ndarray, n: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Per sample: largest over the state groups (twists, speeds, drive state) of
    max |a - b| / max |b| within the group (the last angle is compared through
    the encoder counts, being wrapped)."""
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    m = np.ones_like(a, dtype=bool) if mask is None else np.atleast_2d(mask)
    out = np.zeros(a.shape[0])
    for _, sl in state_groups(n):
        d = np.where(m[:, sl], np.abs(a[:, sl] - b[:, sl]), 0.0).max(axis=1)
        scale = np.where(m[:, sl], np.abs(b[:, sl]), 0.0).max(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(scale > 0, d / np.where(scale > 0, scale, 1.0), np.where(d > 0, np.inf, 0.0))
        out = np.maximum(out, r)
    return out


@dataclass
class Verdict:
    name: str
    value: str
    tolerance: str
    passed: bool | None  # None: information only
    detail: str = ""

    @property
    def mark(self) -> str:
        return {True: "PASS", False: "FAIL", None: "info"}[self.passed]


@dataclass
class Comparison:
    verdicts: list[Verdict]
    t: np.ndarray                 # model time of each received frame, s
    board: dict[str, np.ndarray]  # bit and top speeds, counts
    host: dict[str, np.ndarray]
    ref: dict[str, np.ndarray]
    err_host: np.ndarray          # relative state error board vs host float per frame
    one_step_err: np.ndarray
    one_step_bitexact: int
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(v.passed is not False for v in self.verdicts)


def one_step(run: HilRun) -> tuple[np.ndarray, int, int]:
    """Relative error of each one-step sample, bit-identical count, stick-mode mismatches."""
    spec = run.spec
    m = host_model(spec.model, spec.step_rate_hz, spec.n_dof)
    errs, exact, modes = [], 0, 0
    for s0, s1 in run.one_step:
        m.set_input(s0.u, s0.normal)
        m.load_state(s0.x, stuck=bool(s0.stuck), slip_dir=s0.slip_dir, turns=s0.turns,
                     steps=s0.step)
        m.step()
        xh = m.state.astype(np.float32)
        exact += int(np.array_equal(xh.view(np.uint32), s1.x.view(np.uint32))
                     and m.turns == s1.turns)
        modes += int(m.stuck != bool(s1.stuck) or m.slip_dir != s1.slip_dir)
        errs.append(float(rel_error(s1.x, xh, m.n)[0]))
    return np.asarray(errs), exact, modes


def _stats(t: np.ndarray, w: np.ndarray) -> M.LimitCycle:
    return M.limit_cycle(t, w, fraction=0.5, stick_threshold=1e-3, prominence=0.05)


def _rel(a: float, b: float) -> float:
    if not (np.isfinite(a) and np.isfinite(b)):
        return 0.0 if (np.isnan(a) and np.isnan(b)) else np.inf
    return abs(a - b) / abs(b) if b else (0.0 if a == b else np.inf)


def compare(run: HilRun, *, with_reference: bool = True) -> Comparison:
    """Every comparison of a HIL run, each with its tolerance and verdict."""
    spec = run.spec
    fr = run.frames
    order = np.argsort(unwrap_u32(fr["step"]), kind="stable")
    fr = fr[order]
    steps = unwrap_u32(fr["step"])
    h = float(np.float32(1.0 / spec.step_rate_hz))
    t = steps * h
    host = replay_float(run, fr)
    n = int(host["n"])
    nx = host["x"].shape[1]
    bx, have = board_x(fr, nx)
    err = rel_error(bx, host["x"], n, have)
    counts_b = np.stack([fr["count_top"], fr["count_bit"]], axis=1).astype(np.int64)
    dcount = np.abs(counts_b - host["counts"]).max(axis=1) if len(fr) else np.zeros(0)
    V: list[Verdict] = []

    # one step from the board's own state
    e1, exact, modes = one_step(run)
    if len(e1):
        V.append(Verdict("one step from the board's state (host sim_c float)",
                         f"max rel. error {e1.max():.2e}; {exact}/{len(e1)} bit-identical; "
                         f"{modes} stick-mode mismatches"
                         + (f"; {run.one_step_retaken} retaken (inputs changed under them)"
                            if run.one_step_retaken else ""),
                         f"<= {ONE_STEP_REL_TOL:g}, modes equal",
                         bool(e1.max() <= ONE_STEP_REL_TOL and modes == 0)))

    # trajectory over a short horizon: board vs host float replay
    short = t <= t[0] + TRAJ_HORIZON_S if len(t) else np.zeros(0, bool)
    bad = np.nonzero((err > TRAJ_FLOAT_REL_TOL) | (dcount > 1))[0]
    first_div = float(t[bad[0]]) if bad.size else None
    if len(t):
        V.append(Verdict(f"trajectory, first {TRAJ_HORIZON_S:g} s (host sim_c float replay)",
                         f"max rel. error {err[short].max():.2e}, encoder counts off by at most "
                         f"{int(dcount[short].max())}",
                         f"<= {TRAJ_FLOAT_REL_TOL:g}, counts within 1",
                         bool(err[short].max() <= TRAJ_FLOAT_REL_TOL and dcount[short].max() <= 1)))
        V.append(Verdict("trajectory, whole run (host sim_c float replay)",
                         f"max rel. error {err.max():.2e}; "
                         + ("no divergence" if first_div is None
                            else f"first beyond tolerance at t = {first_div:.3f} s"),
                         "information: float round-off may grow in long runs", None))

    # the bit speed, as the board's state says and as the replays say
    w_idx = 2 * n - 1
    wb = np.where(have[:, w_idx], bx[:, w_idx], np.nan).astype(np.float64)
    wh = host["x"][:, w_idx].astype(np.float64)
    board = {"w_bit": wb, "count_top": counts_b[:, 0], "count_bit": counts_b[:, 1],
             "u": fr["u"].astype(np.float64), "normal": fr["normal"].astype(np.float64)}
    ref: dict[str, np.ndarray] = {}
    ok = np.isfinite(wb)
    summary: dict[str, Any] = {}
    if with_reference and len(t):
        r = replay_reference(run, fr)
        ref = {"w_bit": r["w_last"], "t": r["t"]}
        wr = r["w_last"]
        scale = max(float(np.nanmax(np.abs(wr))), 1e-9)
        e_ref = np.abs(wb - wr) / scale
        V.append(Verdict(f"trajectory, first {TRAJ_HORIZON_S:g} s (double reference)",
                         f"max |w_bit error| {np.nanmax(e_ref[short]) * 100:.2f} % of max |w_bit|",
                         f"<= {STATS_REF_REL_TOL * 100:g} %",
                         bool(np.nanmax(e_ref[short]) <= STATS_REF_REL_TOL)))
        ref["err"] = e_ref
    # statistics over the steady part of the last set-point (limit_cycle: its second half)
    seg_start = max(s for s, _, _ in input_schedule(fr)) * h if len(fr) else 0.0
    sel = ok & (t >= seg_start)
    if sel.sum() > 20:
        sb, sh = _stats(t[sel], wb[sel]), _stats(t[sel], wh[sel])
        summary["board"] = sb
        summary["host"] = sh
        cmp = [("severity", sb.severity, sh.severity), ("period, s", sb.period, sh.period),
               ("amplitude, rad/s", sb.amplitude, sh.amplitude)]
        worst = max(_rel(a, b) for _, a, b in cmp)
        V.append(Verdict("statistics of the last set-point (host sim_c float)",
                         ", ".join(f"{k} {a:.4g} vs {b:.4g}" for k, a, b in cmp)
                         + f"; stick fraction {sb.stick_fraction:.3f} vs {sh.stick_fraction:.3f}",
                         f"<= {STATS_FLOAT_REL_TOL:g} relative, stick fraction within "
                         f"{STICK_FRACTION_ABS_TOL:g}",
                         bool(worst <= STATS_FLOAT_REL_TOL and
                              abs(sb.stick_fraction - sh.stick_fraction) <= STICK_FRACTION_ABS_TOL)))
        if ref:
            sr = _stats(t[sel], ref["w_bit"][sel])
            summary["ref"] = sr
            cmp = [("severity", sb.severity, sr.severity), ("period, s", sb.period, sr.period),
                   ("amplitude, rad/s", sb.amplitude, sr.amplitude)]
            worst = max(_rel(a, b) for _, a, b in cmp)
            V.append(Verdict("statistics of the last set-point (double reference)",
                             ", ".join(f"{k} {a:.4g} vs {b:.4g}" for k, a, b in cmp)
                             + f"; stick fraction {sb.stick_fraction:.3f} vs "
                               f"{sr.stick_fraction:.3f}",
                             f"<= {STATS_REF_REL_TOL * 100:g} % relative, stick fraction within "
                             f"{STICK_FRACTION_ABS_TOL:g}",
                             bool(worst <= STATS_REF_REL_TOL and
                                  abs(sb.stick_fraction - sr.stick_fraction)
                                  <= STICK_FRACTION_ABS_TOL)))

    # the inputs the board reports are those the host sent (one change per scenario step)
    seen = len(input_schedule(fr))
    V.append(Verdict("inputs seen in telemetry", f"{seen} changes for {run.input_commands} "
                     "set-point steps", "equal", seen == run.input_commands))

    # the link and the board's real-time behaviour
    lost = int(run.losses.get("lost", 0))
    V.append(Verdict("telemetry frames lost", f"{lost} of {lost + len(fr)} "
                     f"(seq gaps {run.losses.get('seq_lost', 0)}, step gaps "
                     f"{run.losses.get('step_lost', 0)}, CRC errors "
                     f"{run.link_stats.get('crc_errors', 0)}, bad frames "
                     f"{run.link_stats.get('bad_frames', 0)})", "0 (clean link); never "
                     "interpolated", lost == 0))
    over = int(run.status_after["overruns"]) - int(run.status_before["overruns"])
    V.append(Verdict("step overruns", f"{over} in {int(steps[-1]) if len(steps) else 0} steps",
                     "0", over == 0))
    cyc = fr["step_cycles"].astype(np.float64)
    budget = 16e6 / spec.step_rate_hz
    if len(cyc):
        V.append(Verdict("cycles per step (board)", f"mean {cyc.mean():.0f}, worst {cyc.max():.0f}"
                         f" (status: {run.status_after['worst_step_cycles']}) = "
                         f"{cyc.max() / budget * 100:.0f} % of {budget:.0f}",
                         "information", None))
    pings = run.pings_s
    if len(pings):
        p99 = float(np.percentile(pings, 99))
        V.append(Verdict("link latency (ping round trip)",
                         f"mean {pings.mean() * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms, max "
                         f"{pings.max() * 1e3:.2f} ms over {len(pings)}",
                         f"p99 <= {LATENCY_P99_TOL_S * 1e3:g} ms", p99 <= LATENCY_P99_TOL_S))
    if len(fr) > 2:
        tb = unwrap_u32(fr["t_us"]) * 1e-6
        # the board clock runs on while the model is paused for a set-point
        # change: compare within each run of frames under the same inputs
        dev = np.zeros_like(tb)
        for k in np.unique(fr["input_step"]):
            sel = fr["input_step"] == k
            d = tb[sel] - tb[sel][0] - (steps[sel] - steps[sel][0]) * h
            dev[sel] = d - np.median(d)
        jit = run.rx_time[order] - tb
        jit = jit - np.median(jit)
        V.append(Verdict("step timing on the board (t_us vs step * h, per set-point)",
                         f"max |deviation| {np.abs(dev).max() * 1e6:.0f} us",
                         f"< h / 2 = {h / 2 * 1e6:.0f} us", bool(np.abs(dev).max() < h / 2)))
        V.append(Verdict("frame arrival jitter (host clock vs board clock)",
                         f"p1..p99 {np.percentile(jit, 1) * 1e3:.2f} .. "
                         f"{np.percentile(jit, 99) * 1e3:.2f} ms", "information (a simulated "
                         "board runs off the wall clock unless --realtime)", None))
    summary.update({"frames": len(fr), "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
                    "first_divergence_s": first_div})
    return Comparison(V, t, board, {"w_bit": wh, "counts": host["counts"]}, ref, err, e1, exact,
                      summary)


def verdict_rows(c: Comparison) -> list[dict[str, Any]]:
    return [dataclasses.asdict(v) | {"mark": v.mark} for v in c.verdicts]


__all__ = ["Comparison", "HilBoard", "HilError", "HilRun", "HilState", "Verdict", "compare",
           "check_scenario", "host_model", "input_schedule", "model_params", "replay_float",
           "replay_reference", "run_scenario"]
