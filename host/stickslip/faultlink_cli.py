"""``stickslip relay``: a fault-injecting link between the host and a board.

Prints one line ``PTY /dev/pts/N`` on stdout (the port for the host), forwards
until SIGINT or SIGTERM, then prints the counts on stderr; ``--stats FILE`` gets
them as JSON every second and at the end. See :mod:`stickslip.faultlink`.

Exit codes: 0 stopped by a signal, 1 the upstream port or the simulated board
failed, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
from pathlib import Path

from . import faultlink as FL
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error_for

_err = error_for("relay")
SIM_OPTIONS = ("--rig", "--quiet", "--realtime")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("relay", help="fault-injecting link between the host and a board",
                       description="Relay between a board's port and a new pty, flipping bits, "
                                   "dropping bytes and going silent on the way, independently "
                                   "host -> board (down) and board -> host (up), and counting "
                                   "every packet sent, delivered intact, lost or corrupted but "
                                   "valid. Prints `PTY <path>`; runs until SIGINT/SIGTERM.")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--port", help="the board's serial port, e.g. /dev/ttyACM0")
    g.add_argument("--sim", action="store_true",
                   help="start the simulated board (out/bin/simboard " + " ".join(SIM_OPTIONS)
                        + " out/firmware/rig.elf)")
    for d, what in (("down", "host -> board"), ("up", "board -> host")):
        p.add_argument(f"--ber-{d}", type=float, default=0.0, metavar="X",
                       help=f"{what}: probability of each bit flipping, 0..1 (default 0)")
        p.add_argument(f"--drop-{d}", type=float, default=0.0, metavar="P",
                       help=f"{what}: probability of each byte being lost, 0..1 (default 0)")
    p.add_argument("--silence", action="append", default=[], metavar="START:DURATION[:DIR]",
                   help="discard every byte from START for DURATION seconds after the start, "
                        "DIR down, up or both (default); repeatable")
    p.add_argument("--fault-msg", action="append", default=None, metavar="ID",
                   help="damage only frames of this packet id (e.g. 0x82, telemetry), never "
                        "their delimiters; repeatable (default: every byte)")
    p.add_argument("--seed", type=int, default=0, help="random seed, >= 0 (default 0)")
    p.add_argument("--stats", type=Path, default=None, metavar="FILE",
                   help="write the counts as JSON to FILE, every second and at the end")
    p.add_argument("--link", type=Path, default=None, metavar="PATH",
                   help="also make PATH a symlink to the pty (removed at exit)")


def _relay_options(args: argparse.Namespace) -> dict:
    """FaultRelay's keyword arguments from the options; ValueError naming the option."""
    ids = None
    if args.fault_msg is not None:
        try:
            ids = frozenset(int(v, 0) for v in args.fault_msg)
        except ValueError:
            raise ValueError(f"--fault-msg {args.fault_msg}: allowed packet ids 0..255 "
                             "(decimal or 0x..)") from None
        if any(not 0 <= i <= 255 for i in ids):
            raise ValueError(f"--fault-msg {args.fault_msg}: allowed packet ids 0..255")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed}: allowed an integer >= 0")
    faults = {d: FL.Faults(FL.check_probability(f"--ber-{d}", getattr(args, f"ber_{d}")),
                           FL.check_probability(f"--drop-{d}", getattr(args, f"drop_{d}")), ids)
              for d in FL.DIRECTIONS}
    return {**faults, "silence": [FL.Silence.parse(s) for s in args.silence],
            "seed": args.seed, "link": args.link}


def command(args: argparse.Namespace) -> int:
    try:
        options = _relay_options(args)
    except ValueError as e:
        _err(str(e))
        return EXIT_USAGE
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _serve(args, options, stop)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _serve(args: argparse.Namespace, options: dict, stop: threading.Event) -> int:
    with contextlib.ExitStack() as stack:
        try:
            upstream = args.port
            if args.sim:
                from .simboard import SimBoard

                upstream = stack.enter_context(SimBoard(options=SIM_OPTIONS)).port
            relay = stack.enter_context(FL.FaultRelay(upstream, **options))
        except (OSError, RuntimeError) as e:  # pyserial's SerialException is an OSError
            _err(f"{type(e).__name__}: {e}")
            return EXIT_FAIL
        print(f"PTY {relay.port}", flush=True)
        rc = EXIT_OK
        while True:
            _write_stats(args.stats, relay.stats())
            if stop.wait(1.0):
                break
            if not relay.alive:
                _err(f"the relay stopped: {relay.error}")
                rc = EXIT_FAIL
                break
    stats = relay.stats()   # after close: every pending packet decided
    _write_stats(args.stats, stats)
    print(summary(stats), file=sys.stderr)
    return rc


def _write_stats(path: Path | None, stats: dict) -> None:
    """Whole files only (a reader never sees half of one)."""
    if path is None:
        return
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(stats, indent=2) + "\n")
    os.replace(tmp, path)


def summary(stats: dict) -> str:
    lines = [f"relay: {stats['elapsed_s']:.1f} s"]
    for d in FL.DIRECTIONS:
        s = stats[d]
        kinds = ", ".join(f"{k} {s['sent'][k]}/{s['intact'][k]}/{s['lost'][k]}"
                          for k in FL.KINDS[d])
        lines.append(
            f"relay: {d}: packets sent/intact/lost {s['sent']['total']}/{s['intact']['total']}/"
            f"{s['lost']['total']} ({kinds}), corrupted but valid {s['corrupted_valid']}; "
            f"{s['bytes_in']} bytes in, {s['bytes_out']} out, {s['bits_flipped']} bits flipped, "
            f"{s['bytes_dropped']} dropped, {s['bytes_silenced']} silenced; bad frames "
            f"{s['bad_frames']}, CRC errors {s['crc_errors']}")
    return "\n".join(lines)
