"""``stickslip sweep FILE``: a sweep file on the host (C model, all cores) or on a board.

Host (``--host``): every set-point simulated with sim_c (the rig through the
firmware's speed PI, sim_c/ss_speed_pi.h), one process per core, resumable.
Board (``--port P`` or ``--sim``): the set-points run one after another as an
experiment schedule (board_cli's recorder and Ctrl-C handling), then the recording
is cut into the set-points' dwell windows and stored like the host's results.

Exit codes: 0 done (or stopped by --max-points), 1 board/link failure, 2 bad file
or arguments (nothing ran), 130 interrupted (finished set-points are kept).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import board_cli
from . import experiment as X
from . import recorder, recording_plot
from . import sweep as S
from .board_cli import _err
from .cli_common import EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, number_in
from .link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S
from .stream_counts import unwrap_u32

DUTY_Q15 = 32767.0  # fw_telemetry.duty: q15


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="run a sweep file (set-point grid, up/down) on the host or a board",
        description="Run a sweep file (TOML/JSON: model, axes, direction, start, settle_s, "
                    "dwell_s, repeats, record_rate_hz, [host], [params]; see "
                    "stickslip.sweep) and store one result per set-point (series of the dwell "
                    "window, severity, stick fraction, limit cycle, bifurcation and Poincare "
                    "samples) under --out, with index.json. The file is validated completely "
                    "before anything runs.")
    p.add_argument("sweep", type=Path, help="sweep file (.toml or .json)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--host", action="store_true",
                   help="simulate on the host (sim_c, one process per core)")
    g.add_argument("--port", help="serial port of a board running the rig image")
    g.add_argument("--sim", action="store_true",
                   help="start the simulated board (out/bin/simboard with out/firmware/rig.elf)")
    p.add_argument("--out", type=Path, default=None,
                   help="results directory (default out/sweeps/<file stem>)")
    p.add_argument("--jobs", type=int, default=None,
                   help="--host: worker processes (default: all cores)")
    p.add_argument("--resume", action="store_true",
                   help="--host: keep the finished set-points in --out (same sweep file only) "
                        "and compute the rest")
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="--host: stop after N new set-points (continue later with --resume)")
    p.add_argument("--check", action="store_true", help="only validate the file")
    p.add_argument("--allow-defaults", action="store_true",
                   help="board sweeps: run even when the board reports its EEPROM defaults "
                        "(lost calibration)")
    p.add_argument("--retries", type=number_in(0, 100, integer=True), default=DEFAULT_RETRIES,
                   help="board sweeps: resend a command this often when its reply is lost "
                        "(default %(default)s)")
    p.add_argument("--timeout", type=number_in(0.001, 60.0), default=DEFAULT_TIMEOUT_S,
                   help="board: reply timeout per attempt, s (default %(default)s)")


class Progress:
    """A one-line progress bar on stderr (redrawn at most 10 times a second)."""

    def __init__(self, width: int = 30) -> None:
        self.width = width
        self.t0 = time.monotonic()
        self.last = 0.0
        self.first: int | None = None  # done at the first call (kept by --resume)

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if done < total and now - self.last < 0.1:
            return
        self.last = now
        if self.first is None:
            self.first = done - 1
        frac = done / total if total else 1.0
        el = now - self.t0
        rate = (done - self.first) / el if el > 0 else 0.0
        eta = f", {(total - done) / rate:5.1f} s left" if rate > 0 and done < total else ""
        bar = "#" * int(frac * self.width)
        print(f"\r  sweep [{bar:<{self.width}}] {done}/{total} set-points, {el:6.1f} s{eta}",
              end="", file=sys.stderr, flush=True)


def run_command(args: argparse.Namespace) -> int:
    try:
        return command(args)
    except KeyboardInterrupt:
        print("", file=sys.stderr)
        _err("interrupted: the finished set-points are kept; continue with --resume (host)")
        return EXIT_INTERRUPTED


def command(args: argparse.Namespace) -> int:
    try:
        sw = S.load(args.sweep)
    except S.SweepError as e:
        _err(str(e))
        return EXIT_USAGE
    if args.check:
        print(f"{args.sweep}: {sw.describe()}: valid")
        return EXIT_OK
    out = args.out or Path("out/sweeps") / args.sweep.stem
    if args.host:
        return _host(sw, args, out)
    if args.port or args.sim:
        for opt in ("jobs", "resume", "max_points"):
            if getattr(args, opt):
                _err(f"--{opt.replace('_', '-')} is for --host sweeps (a board runs the "
                     "set-points in real time, one after another)")
                return EXIT_USAGE
        return board(sw, args, out)
    _err("sweep: give --host, --port PORT (e.g. /dev/ttyACM0) or --sim")
    return EXIT_USAGE


def _host(sw: S.Sweep, args: argparse.Namespace, out: Path) -> int:
    if args.jobs is not None and args.jobs < 1:
        _err(f"--jobs {args.jobs}: allowed an integer >= 1")
        return EXIT_USAGE
    if args.max_points is not None and args.max_points < 1:
        _err(f"--max-points {args.max_points}: allowed an integer >= 1")
        return EXIT_USAGE
    print(f"sweep {sw.describe()} -> {out}", file=sys.stderr)
    try:
        r = S.run_host(sw, out, jobs=args.jobs, resume=args.resume, max_points=args.max_points,
                       progress=Progress())
    except S.SweepError as e:
        _err(str(e))
        return EXIT_USAGE
    print("", file=sys.stderr)
    state = "complete" if r.complete else (f"stopped: {r.planned - r.skipped - len(r.computed)} "
                                           "set-points missing, continue with --resume")
    print(f"{len(r.computed)} set-points computed, {r.skipped} kept, {r.planned} planned "
          f"({r.wall_s:.1f} s): {state}; {out / S.INDEX}")
    return EXIT_OK


# ---- on a board --------------------------------------------------------------------


def board_schedule(sw: S.Sweep) -> tuple[X.Experiment, list[S.SetPoint]]:
    """The sweep as an experiment schedule: one step (settle + dwell) per set-point,
    all chains one after another (a board has one physical state)."""
    problems = []
    if sw.model != "rig":
        problems.append(f"model = {sw.model!r}: a board runs the rig (model = \"rig\"); "
                        "drill-string sweeps run on the host (--host)")
    if sw.start == "rest":
        problems.append("start = \"rest\": on a board each set-point starts from the state "
                        "the previous one left; allowed: start = \"continue\" (or --host)")
    if problems:
        raise S.SweepError(sw.source, problems)
    points = [sp for c in sw.chains() for sp in c]
    exp = X.parse({"rate_hz": sw.record_rate_hz, "params": sw.params,
                   "steps": [{"duration_s": sw.settle_s + sw.dwell_s, "speed_rpm": sp.speed_rpm,
                              "force_n": sp.load} for sp in points]}, sw.source)
    return exp, points


def check_against_board(sw: S.Sweep, board_params: dict[str, float]) -> None:
    """The axes against the board's limits (with the file's params applied)."""
    eff = {**board_params, **sw.params}
    problems = []
    osp, fmax = eff.get("OVERSPEED_RPM"), eff.get("MAX_FORCE")
    bad = [v for v in sw.speed_rpm if osp is not None and abs(v) >= osp]
    if bad:
        problems.append(f"axes.speed_rpm = {bad[0]:g}: allowed |speed| < OVERSPEED_RPM = "
                        f"{osp:g} RPM (the board's over-speed cutoff)")
    bad = [v for v in sw.load if fmax is not None and v > fmax]
    if bad:
        problems.append(f"axes.force_n = {bad[0]:g}: allowed 0 .. MAX_FORCE = {fmax:g} N")
    if problems:
        raise S.SweepError(sw.source, problems)


def board(sw: S.Sweep, args: argparse.Namespace, out: Path) -> int:
    """Board, link and firmware errors as `stickslip run` reports them."""
    return board_cli._board_errors(lambda a: _board(sw, a, out))(args)


def _board(sw: S.Sweep, args: argparse.Namespace, out: Path) -> int:
    try:
        exp, points = board_schedule(sw)
    except S.SweepError as e:
        _err(str(e))
        return EXIT_USAGE
    if out.exists() and any(out.iterdir()):
        _err(f"--out {out} exists and is not empty; choose another directory")
        return EXIT_USAGE
    rec_dir = out / "recording"
    with board_cli.connect(args) as rig:
        if not board_cli.board_ready(rig, args.allow_defaults):
            return EXIT_USAGE
        try:
            check_against_board(sw, rig.params())   # nothing has moved yet
        except S.SweepError as e:
            _err(str(e))
            return EXIT_USAGE
        rig.set_params(exp.params)                  # all of them or none
        rc = board_cli._run_schedule(rig, exp, rec_dir, rig.params())
    try:
        n = split_recording(sw, points, rec_dir, out)
    except recorder.RecordingError as e:     # what the board sent cannot be cut into windows
        _err(str(e))
        return EXIT_FAIL
    print(f"{n} of {len(points)} set-points from the recording; {out / S.INDEX}")
    return rc if rc != EXIT_OK or n == len(points) else EXIT_FAIL


def split_recording(sw: S.Sweep, points: list[S.SetPoint], rec_dir: Path, out: Path) -> int:
    """Cut a recording of the schedule into the set-points' dwell windows (board time
    from the telemetry, as the schedule was timed) and store them as results.
    Returns the number of complete windows."""
    rec = recorder.load(rec_dir)
    d = rec.data
    if not len(d):
        S.write_index(out, sw, {}, recording=str(rec_dir))
        return 0
    # the schedule's clock: board time since the first recorded frame
    t = (unwrap_u32(d["t_us"]) - int(d["t_us"][0])) * 1e-6
    # twist and stuck samples from the encoder counts: the firmware's speed estimate
    # decays like 1/t after the last edge and never reads 0 in a short stick
    enc = recording_plot.analyse(rec)
    # each step as planned on the board's clock (its set-points came late by
    # late_s; the window is its last dwell_s, so it never reaches into the next step)
    starts = {int(e["step"]): float(e["board_time_s"]) - float(e.get("late_s", 0.0))
              for e in rec.events if e.get("kind") == "setpoint"}
    done: dict[str, dict[str, Any]] = {}
    for i, sp in enumerate(points):
        if i not in starts:
            break
        a = starts[i] + sw.settle_s
        b = a + sw.dwell_s
        sel = (t >= a) & (t < b)
        if t[-1] < b - 1.5 / sw.record_rate_hz or sel.sum() < 10:
            break  # cut short (interrupted): not a whole window
        series = S.PointSeries(t[sel], d["w_rotor"][sel].astype(np.float64),
                               d["w_motor"][sel].astype(np.float64), enc["twist"][sel],
                               d["duty"][sel].astype(np.float64) / DUTY_Q15, enc["stuck"][sel])
        done[sp.key] = S.index_entry(S.save_point(out, sw, sp, series))
    S.write_index(out, sw, done, recording=str(rec_dir))
    return len(done)
