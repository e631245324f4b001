"""What every ``stickslip`` subcommand shares: its exit codes and its error line."""

from __future__ import annotations

import functools
import sys
from typing import Callable

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def error(msg: str, command: str | None = None) -> None:
    """One line on stderr: ``stickslip: [command: ]msg``."""
    print(f"stickslip: {command + ': ' if command else ''}{msg}", file=sys.stderr)


def error_for(command: str) -> Callable[[str], None]:
    """:func:`error` with the subcommand's name filled in."""
    return functools.partial(error, command=command)
