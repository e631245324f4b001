"""What every ``stickslip`` subcommand shares: its exit codes and its error line."""

from __future__ import annotations

import argparse
import functools
import math
import sys
from typing import Callable

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def error(msg: str, command: str | None = None) -> None:
    """One line on stderr: ``stickslip: [command: ]msg``."""
    print(f"stickslip: {command + ': ' if command else ''}{msg}", file=sys.stderr)


def error_for(command: str) -> Callable[[str], None]:
    """:func:`error` with the subcommand's name filled in."""
    return functools.partial(error, command=command)


def number_in(lo: float, hi: float, *, integer: bool = False) -> Callable[[str], float]:
    """An argparse type: a number in lo..hi (an integer when asked), else a usage
    error naming the allowed range."""
    def parse(text: str) -> float:
        try:
            v: float = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{text}: allowed {lo:g} .. {hi:g}")
        return v
    return parse
