"""The board subcommands of the CLI: flash, status, params, calibrate, run (see
:mod:`stickslip.cli`)."""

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
from .link import LinkError, LinkTimeout
from .recorder import Recorder
from .rig import (TELEMETRY_UNITS, BoardResetError, FirmwareError, ProtocolError,
                  ProtocolVersionError, Rig)
from .stream_counts import StreamGaps

_err = error
L = P.lib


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
        if args.command == "params":
            return params(args)
        if args.command == "calibrate":
            return calibrate(args)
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
def connect(args: argparse.Namespace, elf: Path | None = None,
            options: tuple[str, ...] = ("--rig", "--quiet", "--realtime")) -> Iterator[Rig]:
    """A connected :class:`Rig`: on --port as given, or on a simulated board
    started for it (by default the rig image with the virtual rig, paced to the
    wall clock like a real board, its EEPROM holding saved parameters like a
    rig that has been set up). The simulated board's clock paces the link's
    timeouts."""
    kw = {"timeout": args.timeout, "retries": getattr(args, "retries", 3)}
    if args.port:
        with Rig(args.port, **kw) as rig:
            yield rig
        return
    from .simboard import SimBoard

    fx = getattr(args, "sim_effects", None)
    opts = list(options) + (["--effects", str(fx)] if fx is not None and "--rig" in options else [])
    with SimBoard(elf, options=opts, calibrated=True) as sb:
        assert sb.port is not None
        with Rig(sb.port, board_clock=sb.board_seconds, **kw) as rig:
            yield rig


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


def describe_status(s: dict[str, Any]) -> list[str]:
    """The counters of fw_status a person should see, one line each."""
    return [f"flags    {', '.join(s['flag_names']) or '-'}",
            f"uptime   {s['uptime_ms'] / 1000:.3f} s, {s['steps']} steps, "
            f"{s['overruns']} overruns, worst step {s['worst_step_cycles']} cycles",
            f"link     rx errors {s['rx_errors']}, rx bytes lost (buffer full) "
            f"{s['rx_overflows']}, repeats answered {s['repeats']}, telemetry dropped "
            f"{s['tx_dropped']}",
            f"setpoint {s['speed_setpoint_rpm']:g} RPM, {s['force_setpoint_n']:g} N"]


DEFAULTS_WARNING = ("the board runs on its EEPROM defaults (FW_F_EEPROM_DEFAULTS: the saved "
                    "parameters and calibration were lost or never saved)")


@_board_errors
def status(args: argparse.Namespace) -> int:
    if not _need_board(args):
        return EXIT_USAGE
    with connect(args) as rig:
        v = rig.info
        s = rig.status()
        params = rig.params()
        if args.json:
            print(json.dumps({"port": rig.port, "version": v, "status": s, "params": params},
                             default=str))
            return EXIT_OK
        print(f"board on {rig.port}: protocol {v['protocol']}, firmware {v['fw_major']}."
              f"{v['fw_minor']}, build {v['build_id']:08x}, mode {v['mode_name']}, "
              f"last reset {','.join(v['reset_names']) or '-'}")
        for line in describe_status(s):
            print(line)
        if s["flags"] & L.FW_F_EEPROM_DEFAULTS:
            print(f"warning: {DEFAULTS_WARNING}; calibrate and `stickslip params --save`")
        for p in P.PARAMS:
            print(f"  {p.name:14} {params[p.name]:<12g} {p.unit:14} "
                  f"[{p.lo:g} .. {p.hi:g}], default {p.default:g}"
                  f"{', only while stopped' if p.idle_only else ''}")
    return EXIT_OK


def _assignments(items: list[str]) -> dict[str, float]:
    """NAME=VALUE pairs of --set, checked against protocol.h (ValueError names the pair)."""
    out: dict[str, float] = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"--set {item!r}: allowed NAME=VALUE, e.g. SPEED_KP=0.004")
        try:
            info = P.param(name)
        except KeyError as e:
            raise ValueError(f"--set {item!r}: {e.args[0]}") from None
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--set {item!r}: {value!r} is not a number") from None
        info.check(v)
        out[info.name] = v
    return out


@_board_errors
def params(args: argparse.Namespace) -> int:
    """Read, set (all at once, or none) and save the board's parameters."""
    if not _need_board(args):
        return EXIT_USAGE
    try:
        values = _assignments(args.set)
    except ValueError as e:
        _err(str(e))
        return EXIT_USAGE
    with connect(args) as rig:
        if values:
            rig.set_params(values)
        if args.save:
            rig.save_params()
        cur = rig.params()
        for p in P.PARAMS:
            print(f"{p.name:14} {cur[p.name]:<12g} {p.unit}")
        if args.save:
            print("saved to the board's EEPROM", file=sys.stderr)
    return EXIT_OK


@_board_errors
def calibrate(args: argparse.Namespace) -> int:
    """Zero the force sensor, or find its gain from a known load; optionally save."""
    if not _need_board(args):
        return EXIT_USAGE
    with connect(args) as rig:
        if args.tare:
            print(f"FORCE_OFFSET = {rig.tare():g} ADC counts (brake released, sensor unloaded)")
        else:
            print(f"FORCE_GAIN = {rig.calibrate(args.load):g} N/count ({args.load:g} N on the "
                  f"sensor)")
        if args.save:
            rig.save_params()
            print("saved to the board's EEPROM", file=sys.stderr)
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
    with connect(args) as rig:
        if not board_ready(rig, args.allow_defaults):
            return EXIT_USAGE
        exp.check_against_board(rig.params())   # still nothing has moved
        rig.set_params(exp.params)              # all of them or none
        return _run_schedule(rig, exp, out, rig.params())


def board_ready(rig: Rig, allow_defaults: bool) -> bool:
    """Say how the board last reset and whether it lost its saved parameters;
    False (nothing moved) when it runs on defaults and that was not allowed."""
    s = rig.status()
    cause = set(s["reset_names"])
    if cause & {"FW_RESET_WATCHDOG", "FW_RESET_BROWN_OUT"}:
        print(f"  warning: the board's last reset was {', '.join(sorted(cause))}: check its "
              f"supply (brown-out) or report the firmware hang (watchdog)", file=sys.stderr)
    if s["flags"] & L.FW_F_EEPROM_DEFAULTS:
        if not allow_defaults:
            _err(f"{DEFAULTS_WARNING}: nothing was run. Calibrate (`stickslip calibrate`) and "
                 f"save (`stickslip params --save`), or run on the defaults with "
                 f"--allow-defaults")
            return False
        print(f"  warning: {DEFAULTS_WARNING}; running on them (--allow-defaults)",
              file=sys.stderr)
    return True


class _BoardClock:
    """Board time in seconds from the telemetry t_us (wrap-aware), and when the
    last frame came by the wall clock and by the link's board clock."""

    def __init__(self, board_time: Any) -> None:
        self.last_raw: int | None = None
        self.us = 0
        self._board_time = board_time
        self.host_seen = time.monotonic()
        self.board_seen = board_time()

    def update(self, t_us: np.ndarray) -> None:
        if len(t_us) == 0:
            return
        for raw in (int(t_us[0]), int(t_us[-1])):
            if self.last_raw is not None:
                self.us += (raw - self.last_raw) % (1 << 32)
            self.last_raw = raw
        self.host_seen = time.monotonic()
        self.board_seen = self._board_time()

    def silent_for(self, seconds: float) -> bool:
        """No frame for ``seconds`` of the wall clock and of the board's clock."""
        if time.monotonic() - self.host_seen <= seconds:
            return False
        now = self._board_time()
        return now is None or self.board_seen is None or now - self.board_seen > seconds

    @property
    def s(self) -> float:
        return self.us * 1e-6


NO_TELEMETRY_S = 3.0
#: a keep-alive every KEEPALIVE_S (the board stops the motor after TIMEOUT_MS of
#: silence), a status (counters, restarts) every STATUS_S; a keep-alive lost after
#: every retry is counted, the run gives up only after NO_REPLY_S without any reply
KEEPALIVE_S = 0.1
STATUS_S = 1.0
NO_REPLY_S = 3.0
#: the board's counters that a run watches (fw_status field -> what it means)
BOARD_COUNTERS = {"rx_errors": "damaged frames received", "rx_overflows": "received bytes lost "
                  "(RX buffer full)", "tx_dropped": "telemetry frames it could not send",
                  "overruns": "control steps late", "repeats": "repeated commands answered"}
FLAG_WARNINGS = {"FW_F_TIMEOUT": "host silent too long: motor off",
                 "FW_F_OVERSPEED": "over-speed cutoff: motor off",
                 "FW_F_OVERRUN": "control steps late", "FW_F_TX_DROP": "telemetry frames dropped",
                 "FW_F_RX_OVERFLOW": "received bytes lost (RX buffer full)"}


class _Watch:
    """What a run reports as it happens: flags in the telemetry, the board's
    counters from its status (the keep-alive), the link's retries."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.keepalives_lost = 0
        self._last_reply = time.monotonic()
        self._last_status = 0.0
        self.flagged = {name: 0 for name in FLAG_WARNINGS}
        self.first_status: dict[str, Any] | None = None
        self.last_status: dict[str, Any] | None = None
        self._warned: set[str] = set()

    def frames(self, c: np.ndarray) -> None:
        for name in self.flagged:
            n = int(np.sum((c["flags"] & P.FLAG[name]) != 0))
            if n and not self.flagged[name]:
                self._warn(f"the board reports {name} ({FLAG_WARNINGS[name]})")
            self.flagged[name] += n

    def keep_alive(self) -> None:
        """PING, or STATUS every STATUS_S; a lost one is counted, not fatal
        until NO_REPLY_S have passed without any reply."""
        try:
            if time.monotonic() - self._last_status >= STATUS_S:
                self.status()
            else:
                self.rig.ping()
            self._last_reply = time.monotonic()
        except LinkTimeout:
            self.keepalives_lost += 1
            if time.monotonic() - self._last_reply > NO_REPLY_S:
                raise
            self._warn_once("keepalive", "a keep-alive got no reply after every retry (counted)")

    def status(self) -> dict[str, Any]:
        self._last_status = time.monotonic()
        s = self.rig.status()   # BoardResetError when the board restarted
        if self.first_status is None:
            self.first_status = s
        for k, what in BOARD_COUNTERS.items():
            d = (s[k] - self.first_status[k]) % (1 << 16)
            if d and k not in self._warned:
                self._warned.add(k)
                self._warn(f"the board counts {d} {what} since the run started")
        st = self.rig.link.stats
        if st.retries and "retries" not in self._warned:
            self._warned.add("retries")
            self._warn(f"the link retried {st.retries} command(s) (no reply in time, or a "
                       f"damaged frame)")
        self.last_status = s
        return s

    def counters(self) -> dict[str, int]:
        """The board's counters over the run (wrap-aware, u16)."""
        a, b = self.first_status, self.last_status
        if a is None or b is None:
            return {}
        return {k: (b[k] - a[k]) % (1 << 16) for k in BOARD_COUNTERS}

    def _warn_once(self, key: str, msg: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self._warn(msg)

    @staticmethod
    def _warn(msg: str) -> None:
        print(f"  warning: {msg}", file=sys.stderr)


def _run_schedule(rig: Rig, exp: X.Experiment, out: Path, params: dict[str, float]) -> int:
    """Each step starts at its planned time on the board's clock (telemetry t_us,
    from the first step's start), so a board that runs faster or slower than the
    host (the simulator) keeps the schedule and a late step does not push the
    rest; when each step actually started is recorded. Memory stays flat: frames
    go to disk, losses are counted as they arrive."""
    watch = _Watch(rig)
    rec = Recorder(out, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=exp.rate_hz,
                   firmware=rig.info, params=params, schedule=exp.as_dict(),
                   flush_interval_s=exp.flush_interval_s,
                   meta={"port": rig.port, "experiment_file": exp.source,
                         "protocol_version": P.PROTOCOL_VERSION,
                         "schedule_clock": "board (telemetry t_us)",
                         "board_status_at_start": watch.status()})
    print(f"recording to {out} ({len(exp.steps)} steps, {exp.duration_s:g} s at "
          f"{exp.rate_hz} Hz)", file=sys.stderr)
    gaps = StreamGaps()
    reason = "completed"
    summary: dict[str, Any] = {}
    clock = _BoardClock(rig.link.board_time)
    starts: list[dict[str, float]] = []

    def drain() -> int:
        c = rig.read_stream()
        if len(c):
            rec.append(c)
            gaps.add(c)
            clock.update(c["t_us"])
            watch.frames(c)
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
        t_run0: float | None = None
        planned = 0.0
        last_keepalive = time.monotonic()
        frames = 0
        for i, step in enumerate(exp.steps):
            # here at the step's planned start: the previous step waited for it
            before = clock.s
            if step.speed_rpm is not None:
                got = {"speed_rpm": rig.set_speed_rpm(step.speed_rpm)}
            else:
                got = {"duty": rig.set_duty(step.duty)}  # type: ignore[arg-type]
            got["force_n"] = rig.set_force(step.force_n)
            frames += drain()
            t0 = clock.s
            if t_run0 is None:
                t_run0 = t0
            start = {"planned_s": planned, "applied_s": t0 - t_run0,
                     "late_s": t0 - t_run0 - planned, "window_s": t0 - before}
            starts.append(start)
            rec.event("setpoint", step=i, board_time_s=t0, requested=step.__dict__, applied=got,
                      **start)
            planned += step.duration_s
            next_print = 0.0
            while True:
                check_interrupt()
                el = clock.s - t_run0
                if el >= next_print:
                    lost = rig.link.stats.telemetry_lost - rig._stream_t0_stats.get("lost", 0)
                    print(f"  step {i + 1}/{len(exp.steps)} ({step.describe()}): "
                          f"{min(el - start['applied_s'], step.duration_s):6.1f} s, run "
                          f"{min(el, exp.duration_s):7.1f}/{exp.duration_s:g} s, frames {frames}, "
                          f"lost {lost}, retries {rig.link.stats.retries}",
                          file=sys.stderr, flush=True)
                    next_print = el + 1.0
                if el >= planned:
                    break
                if clock.silent_for(NO_TELEMETRY_S):
                    raise LinkError(f"no telemetry from {rig.port} for {NO_TELEMETRY_S:g} s")
                time.sleep(0.01)
                if time.monotonic() - last_keepalive >= KEEPALIVE_S:
                    watch.keep_alive()
                    last_keepalive = time.monotonic()
                frames += drain()
    except KeyboardInterrupt:
        reason = "interrupted"
    except LinkError as exc:
        err = _why_lost(rig, exc)
        reason = f"error: {type(err).__name__}: {err}"
        raise err from exc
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
                summary["board_status"] = watch.status()
        except (LinkError, FirmwareError, ProtocolError, BoardResetError) as exc:
            summary["stop_error"] = str(exc)
        summary["losses"] = rig.stream_losses(gaps)
        summary["flagged_frames"] = watch.flagged
        summary["board_counters"] = watch.counters()
        summary["keepalives_lost"] = watch.keepalives_lost
        summary["link"] = rig.link.stats.as_dict()
        summary["steps"] = starts
        summary["max_late_s"] = max((s["late_s"] for s in starts), default=0.0)
        try:
            rec.close(reason, summary)
            if rec.rows == 0 and reason != "completed":
                shutil.rmtree(out, ignore_errors=True)  # nothing was recorded
                print(f"  no telemetry was recorded: {out} removed", file=sys.stderr)
            else:
                _print_summary(reason, summary, rig, watch, out)
        finally:
            if own_sigint:
                signal.signal(signal.SIGINT, old_handler)
    if reason == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK


def _print_summary(reason: str, summary: dict[str, Any], rig: Rig, watch: _Watch,
                   out: Path) -> None:
    lo = summary["losses"]
    st = rig.link.stats
    print(f"{reason}: {lo['frames']} frames, {lo['lost']} lost (seq gaps {lo['seq_lost']}, "
          f"step gaps {lo['step_lost']}); link: {st.retries} retries, {st.crc_errors} CRC "
          f"errors, {st.bad_frames} bad frames; board: "
          + ", ".join(f"{k} {v}" for k, v in summary["board_counters"].items())
          + f"; latest step start {1e3 * summary['max_late_s']:.0f} ms after plan; "
          f"recording {out}", file=sys.stderr)
    if watch.flagged["FW_F_TIMEOUT"] or watch.flagged["FW_F_OVERSPEED"]:
        print(f"  safety trips during the run: {watch.flagged}", file=sys.stderr)


def _why_lost(rig: Rig, exc: LinkError) -> Exception:
    """After a lost link: did the board restart? (A reset mid-run shows first as
    replies and telemetry that stop.) The error to report."""
    try:
        rig.connect(boot_timeout=3.0)
        rig.status()
    except BoardResetError as reset:
        return reset
    except (LinkError, FirmwareError, ProtocolError, ProtocolVersionError):
        return exc
    return exc
