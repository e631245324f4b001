"""The board subcommands of the CLI: flash, status, run (see :mod:`stickslip.cli`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from . import experiment as X
from . import protocol as P
from .cli_common import EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, error
from .link import LinkError
from .recorder import Recorder
from .rig import TELEMETRY_UNITS, FirmwareError, ProtocolError, ProtocolVersionError, Rig

_err = error


def run_command(args: argparse.Namespace) -> int:
    fx = getattr(args, "sim_effects", None)
    if fx is not None and (not getattr(args, "sim", False) or not fx.is_file()):
        _err(f"--sim-effects {fx}: allowed an existing effects file, with --sim")
        return EXIT_USAGE
    try:
        if args.command == "flash":
            return flash(args)
        if args.command == "status":
            return status(args)
        if args.command == "run":
            return run(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED
    _err(f"unknown command {args.command!r}")
    return EXIT_USAGE


# ---- flash ----------------------------------------------------------------------


def avrdude_command(port: str, hexfile: Path) -> list[str]:
    return ["avrdude", "-p", "m328p", "-c", "arduino", "-b", "115200", "-P", port, "-D",
            "-U", f"flash:w:{hexfile}:i"]


def flash(args: argparse.Namespace) -> int:
    cmd = avrdude_command(args.port, args.hex)
    print(" ".join(cmd))
    if args.dry_run:
        return EXIT_OK
    if not args.hex.is_file():
        _err(f"hex file not found: {args.hex} (build it with `make firmware`)")
        return EXIT_USAGE
    if shutil.which("avrdude") is None:
        _err("avrdude not found on PATH (install it: apt-get install avrdude, or make setup)")
        return EXIT_FAIL
    rc = subprocess.run(cmd).returncode
    if rc != 0:
        _err(f"avrdude failed with exit code {rc}")
        return EXIT_FAIL
    return EXIT_OK


# ---- board access ----------------------------------------------------------------


@contextlib.contextmanager
def board_port(args: argparse.Namespace, elf: Path | None = None,
               options: tuple[str, ...] = ("--rig", "--quiet", "--realtime")) -> Iterator[str]:
    """The port to use: --port as given, or a simulated board started for it
    (by default the rig image with the virtual rig, paced to the wall clock
    like a real board)."""
    if args.port:
        yield args.port
        return
    from .simboard import SimBoard

    fx = getattr(args, "sim_effects", None)
    opts = list(options) + (["--effects", str(fx)] if fx is not None and "--rig" in options else [])
    with SimBoard(elf, options=opts) as sb:
        assert sb.port is not None
        yield sb.port


def _need_board(args: argparse.Namespace) -> bool:
    if not args.port and not args.sim:
        _err(f"{args.command}: give --port PORT (e.g. /dev/ttyACM0) or --sim")
        return False
    return True


def _board_errors(fn: Any) -> Any:
    def wrapped(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except X.ExperimentError as e:
            _err(str(e))
            return EXIT_USAGE
        except ProtocolVersionError as e:
            _err(str(e))
            return EXIT_FAIL
        except FirmwareError as e:
            _err(str(e))
            return EXIT_FAIL
        except (LinkError, ProtocolError, OSError, RuntimeError) as e:
            _err(f"{type(e).__name__}: {e}")
            return EXIT_FAIL
    return wrapped


@_board_errors
def status(args: argparse.Namespace) -> int:
    if not _need_board(args):
        return EXIT_USAGE
    with board_port(args) as port, Rig(port, timeout=args.timeout) as rig:
        v = rig.info
        s = rig.status()
        params = rig.params()
        if args.json:
            print(json.dumps({"port": port, "version": v, "status": s, "params": params},
                             default=str))
            return EXIT_OK
        print(f"board on {port}: protocol {v['protocol']}, firmware {v['fw_major']}."
              f"{v['fw_minor']}, build {v['build_id']:08x}, mode {v['mode_name']}, "
              f"last reset {','.join(v['reset_names']) or '-'}")
        print(f"flags    {', '.join(s['flag_names']) or '-'}")
        print(f"uptime   {s['uptime_ms'] / 1000:.3f} s, {s['steps']} steps, "
              f"{s['overruns']} overruns, worst step {s['worst_step_cycles']} cycles")
        print(f"link     rx errors {s['rx_errors']}, telemetry dropped {s['tx_dropped']}")
        print(f"setpoint {s['speed_setpoint_rpm']:g} RPM, {s['force_setpoint_n']:g} N")
        for p in P.PARAMS:
            print(f"  {p.name:14} {params[p.name]:<12g} {p.unit:14} "
                  f"[{p.lo:g} .. {p.hi:g}], default {p.default:g}")
    return EXIT_OK


# ---- run --------------------------------------------------------------------------


def _default_out(exp_path: Path) -> Path:
    return Path("out/runs") / f"{exp_path.stem}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"


@_board_errors
def run(args: argparse.Namespace) -> int:
    exp = X.load(args.experiment)  # ExperimentError -> exit 2, nothing runs
    if args.check:
        print(f"{args.experiment}: {len(exp.steps)} steps, {exp.duration_s:g} s, "
              f"{exp.rate_hz} Hz: valid")
        return EXIT_OK
    if not _need_board(args):
        return EXIT_USAGE
    out = args.out or _default_out(args.experiment)
    if out.exists() and any(out.iterdir()):
        _err(f"--out {out} exists and is not empty; choose another directory")
        return EXIT_USAGE
    with board_port(args) as port, Rig(port, timeout=args.timeout) as rig:
        board_params = rig.params()
        exp.check_against_board(board_params)   # still nothing has moved
        for name, value in exp.params.items():
            rig.set_param(name, value)
        params = rig.params()
        return _run_schedule(rig, exp, out, params)


class _BoardClock:
    """Board time in seconds from the telemetry t_us (wrap-aware)."""

    def __init__(self) -> None:
        self.last_raw: int | None = None
        self.us = 0
        self.host_seen = time.monotonic()

    def update(self, t_us: np.ndarray) -> None:
        if len(t_us) == 0:
            return
        for raw in (int(t_us[0]), int(t_us[-1])):
            if self.last_raw is not None:
                self.us += (raw - self.last_raw) % (1 << 32)
            self.last_raw = raw
        self.host_seen = time.monotonic()

    @property
    def s(self) -> float:
        return self.us * 1e-6


NO_TELEMETRY_S = 3.0
KEEPALIVE_S = 0.1


def _run_schedule(rig: Rig, exp: X.Experiment, out: Path, params: dict[str, float]) -> int:
    """Steps last their duration on the board's clock (telemetry t_us), so a board
    that runs faster or slower than the host (the simulator) keeps the schedule."""
    rec = Recorder(out, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=exp.rate_hz,
                   firmware=rig.info, params=params, schedule=exp.as_dict(),
                   flush_interval_s=exp.flush_interval_s,
                   meta={"port": rig.port, "experiment_file": exp.source,
                         "protocol_version": P.PROTOCOL_VERSION,
                         "schedule_clock": "board (telemetry t_us)"})
    print(f"recording to {out} ({len(exp.steps)} steps, {exp.duration_s:g} s at "
          f"{exp.rate_hz} Hz)", file=sys.stderr)
    steps_seen: list[np.ndarray] = []
    flags_seen: list[np.ndarray] = []
    reason = "completed"
    summary: dict[str, Any] = {}
    clock = _BoardClock()
    trips = {"FW_F_TIMEOUT": 0, "FW_F_OVERSPEED": 0, "FW_F_OVERRUN": 0, "FW_F_TX_DROP": 0}
    frames = 0

    def drain() -> int:
        c = rig.read_stream()
        if len(c):
            rec.append(c)
            steps_seen.append(c["step"].copy())
            flags_seen.append(c["flags"].copy())
            clock.update(c["t_us"])
            for name in trips:
                n = int(np.sum((c["flags"] & P.FLAG[name]) != 0))
                if n and not trips[name]:
                    print(f"  warning: the board reports {name} "
                          f"({'host silent too long: motor off' if name == 'FW_F_TIMEOUT' else 'see status'})",
                          file=sys.stderr)
                trips[name] += n
        return len(c)

    # Ctrl-C only sets a flag, acted on between two drains: a KeyboardInterrupt
    # raised anywhere (e.g. between taking frames from the link and recording them)
    # would lose received frames and count them as lost
    sigint: list[int] = []
    own_sigint = threading.current_thread() is threading.main_thread()
    if own_sigint:
        old_handler = signal.signal(signal.SIGINT, lambda signum, frame: sigint.append(signum))

    def check_interrupt() -> None:
        if sigint:
            raise KeyboardInterrupt

    try:
        rig.set_mode(exp.mode)
        rec.event("mode", mode=exp.mode)
        applied = rig.start_stream(exp.rate_hz)
        rec.event("stream", rate_hz=int(applied["rate_hz"]))
        t_run0 = None
        last_ping = time.monotonic()
        for i, step in enumerate(exp.steps):
            if step.speed_rpm is not None:
                got = {"speed_rpm": rig.set_speed_rpm(step.speed_rpm)}
            else:
                got = {"duty": rig.set_duty(step.duty)}  # type: ignore[arg-type]
            got["force_n"] = rig.set_force(step.force_n)
            frames += drain()
            t0 = clock.s
            if t_run0 is None:
                t_run0 = t0
            rec.event("setpoint", step=i, board_time_s=t0, requested=step.__dict__, applied=got)
            next_print = 0.0
            while True:
                check_interrupt()
                el = clock.s - t0
                if el >= next_print:
                    lost = rig.link.stats.telemetry_lost - rig._stream_t0_stats.get("lost", 0)
                    print(f"  step {i + 1}/{len(exp.steps)} ({step.describe()}): "
                          f"{min(el, step.duration_s):6.1f} s, run {clock.s - t_run0:7.1f}/"
                          f"{exp.duration_s:g} s, frames {frames}, lost {lost}",
                          file=sys.stderr, flush=True)
                    next_print = el + 1.0
                if el >= step.duration_s:
                    break
                if time.monotonic() - clock.host_seen > NO_TELEMETRY_S:
                    raise LinkError(f"no telemetry from {rig.port} for {NO_TELEMETRY_S:g} s")
                time.sleep(0.01)
                if time.monotonic() - last_ping >= KEEPALIVE_S:
                    rig.ping()  # keep the board's host-silence timeout from tripping
                    last_ping = time.monotonic()
                frames += drain()
    except KeyboardInterrupt:
        reason = "interrupted"
    except BaseException as exc:
        reason = f"error: {type(exc).__name__}: {exc}"
        raise
    finally:
        try:
            if rig.link.alive:
                rig.stop()
                rig.stop_stream()
                drain()
                rec.event("stop", board_time_s=clock.s)
                summary["board_status"] = rig.status()
        except (LinkError, FirmwareError, ProtocolError) as exc:
            summary["stop_error"] = str(exc)
        data = {"step": np.concatenate(steps_seen) if steps_seen else np.zeros(0, np.uint32),
                "flags": np.concatenate(flags_seen) if flags_seen else np.zeros(0, np.uint16)}
        summary["losses"] = rig.stream_losses(data)
        summary["flagged_frames"] = trips
        summary["link"] = rig.link.stats.as_dict()
        try:
            rec.close(reason, summary)
        finally:
            if own_sigint:
                signal.signal(signal.SIGINT, old_handler)
    lo = summary["losses"]
    print(f"{reason}: {lo['frames']} frames, {lo['lost']} lost (seq gaps {lo['seq_lost']}, "
          f"step gaps {lo['step_lost']}), recording {out}", file=sys.stderr)
    if trips["FW_F_TIMEOUT"] or trips["FW_F_OVERSPEED"]:
        print(f"  safety trips during the run: {trips}", file=sys.stderr)
    if reason == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK
