"""``stickslip hil SCENARIO``: run a HIL scenario on the board and check it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import experiment as X
from . import hil as H
from . import hil_report
from .board_cli import _board_errors, _err, _need_board, connect
from .cli_common import EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, number_in
from .simboard import REPO

DEFAULT_HIL_ELF = REPO / "out" / "firmware" / "hil.elf"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hil", help="run a HIL scenario: the board simulates, the host checks",
        description="Run a HIL scenario file (mode = \"hil\", a [hil] table with model, "
                    "step_rate_hz, n_dof for dsn, and [[steps]]) on a board running the HIL "
                    "image, replay the inputs it reports on the host (sim_c float and the double "
                    "reference), and write a report with a verdict per comparison. Exit code 0 "
                    "when every verdict passes, 1 when one fails, 2 on bad input.")
    p.add_argument("scenario", type=Path, help="scenario file (.toml or .json)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--port", help="serial port of a board running the HIL image")
    g.add_argument("--sim", action="store_true",
                   help="start the simulated board with the HIL image (out/firmware/hil.elf)")
    p.add_argument("--elf", type=Path, default=DEFAULT_HIL_ELF,
                   help="--sim: firmware ELF (default out/firmware/hil.elf)")
    p.add_argument("--fast", action="store_true",
                   help="--sim: run the simulated board flat out instead of in real time")
    p.add_argument("--sim-option", action="append", default=[], metavar="OPT",
                   help="--sim: extra simboard option (repeatable), e.g. "
                        "--sim-option=--drop-tx-frame-every=50")
    p.add_argument("--no-reference", action="store_true",
                   help="skip the double-precision reference (faster)")
    p.add_argument("--out", type=Path, default=Path("out/hil"), help="report folder (default out/hil)")
    p.add_argument("--timeout", type=number_in(0.001, 60.0), default=1.0,
                   help="reply timeout per attempt, s (default 1)")


@_board_errors
def command(args: argparse.Namespace) -> int:
    exp = X.load(args.scenario)
    if exp.mode != "hil":
        _err(f"{args.scenario}: mode = {exp.mode!r}: `stickslip hil` needs mode = \"hil\" and a "
             "[hil] table")
        return EXIT_USAGE
    H.check_scenario(exp)        # ExperimentError -> exit 2 before anything runs
    if not _need_board(args):
        return EXIT_USAGE
    options = ["--quiet", *([] if args.fast else ["--realtime"]), *args.sim_option]
    total = [0.0]

    def progress(step: float, of: float) -> None:
        if of and step - total[0] >= of / 20:
            total[0] = step
            print(f"\r  hil: step {int(step)}/{int(of)} ({100 * step / of:3.0f} %)", end="",
                  file=sys.stderr, flush=True)

    with connect(args, args.elf, tuple(options)) as rig:
        run = H.run_scenario(rig, exp, progress=progress)
    print("", file=sys.stderr)
    c = H.compare(run, with_reference=not args.no_reference)
    path = hil_report.write(run, c, args.out)
    for v in c.verdicts:
        print(f"{v.mark:4}  {v.name}: {v.value}  [{v.tolerance}]")
    print(f"{'PASS' if c.passed else 'FAIL'}: report {path}")
    return EXIT_OK if c.passed else EXIT_FAIL


def run_command(args: argparse.Namespace) -> int:
    try:
        return command(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED
