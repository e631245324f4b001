"""The simulated board: the firmware ELF under simavr, its UART on a pty.

The only host module that knows about the simulator. It runs
``out/bin/simboard [options] out/firmware/rig.elf``, reads the line
``PTY <slave path>`` the program prints on stdout at start, and hands that path
out as :attr:`SimBoard.port`; everything else (Link, Rig, CLI) sees a serial port.

>>> with SimBoard() as sb:
...     with Rig(sb.port) as rig: ...
"""

from __future__ import annotations

import os
import select
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Sequence

REPO = Path(__file__).resolve().parents[2]
DEFAULT_EXE = REPO / "out" / "bin" / "simboard"
DEFAULT_ELF = REPO / "out" / "firmware" / "rig.elf"


class SimBoardError(RuntimeError):
    pass


def available(exe: str | os.PathLike | None = None, elf: str | os.PathLike | None = None) -> bool:
    """True when the simulator program and the firmware ELF are built."""
    e = Path(exe or os.environ.get("STICKSLIP_SIMBOARD", DEFAULT_EXE))
    f = Path(elf or os.environ.get("STICKSLIP_ELF", DEFAULT_ELF))
    return e.is_file() and os.access(e, os.X_OK) and f.is_file()


class SimBoard:
    """Start with :meth:`start` (or ``with``); :meth:`stop` terminates it.

    ``options`` are passed to the simulator before the ELF path. Its stdout
    after the PTY line and its stderr are kept (last lines) in :attr:`log`.
    """

    def __init__(self, elf: str | os.PathLike | None = None, *, exe: str | os.PathLike | None = None,
                 options: Sequence[str] = (), start_timeout: float = 10.0) -> None:
        self.exe = Path(exe or os.environ.get("STICKSLIP_SIMBOARD", DEFAULT_EXE))
        self.elf = Path(elf or os.environ.get("STICKSLIP_ELF", DEFAULT_ELF))
        self.options = list(options)
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.port: str | None = None
        self.log: list[str] = []
        self._drain: list[threading.Thread] = []

    @property
    def command(self) -> list[str]:
        return [str(self.exe), *self.options, str(self.elf)]

    def start(self) -> str:
        if self.proc is not None:
            raise SimBoardError("simulated board already running")
        for what, p in (("simulator", self.exe), ("firmware ELF", self.elf)):
            if not p.is_file():
                raise SimBoardError(f"{what} not found: {p} (build it: make firmware simboard)")
        self.proc = subprocess.Popen(self.command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        assert self.proc.stdout is not None and self.proc.stderr is not None
        fd = self.proc.stdout.fileno()
        buf = b""
        deadline = time.monotonic() + self.start_timeout
        while b"\n" not in buf or not any(l.startswith(b"PTY ") for l in buf.split(b"\n")[:-1]):
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                err = self._stop_and_collect()
                raise SimBoardError(f"{' '.join(self.command)} printed no 'PTY <path>' line "
                                    f"within {self.start_timeout:g} s; output: {buf!r} {err}")
            r, _, _ = select.select([fd], [], [], left)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    continue
                buf += chunk
        lines = buf.split(b"\n")
        for i, line in enumerate(lines[:-1]):
            if line.startswith(b"PTY "):
                self.port = line[4:].decode().strip()
                self.log += [l.decode(errors="replace") for l in lines[:i]]
                rest = b"\n".join(lines[i + 1:])
                if rest:
                    self.log.append(rest.decode(errors="replace"))
                break
        for stream in (self.proc.stdout, self.proc.stderr):
            t = threading.Thread(target=self._collect, args=(stream,), daemon=True)
            t.start()
            self._drain.append(t)
        return self.port  # type: ignore[return-value]

    def _collect(self, stream: Any) -> None:
        for line in iter(stream.readline, b""):
            self.log.append(line.decode(errors="replace").rstrip("\n"))
            del self.log[:-200]

    def _stop_and_collect(self) -> str:
        """Kill a simulator that failed to start; its stderr (last 2000 chars)."""
        p, self.proc = self.proc, None
        if p is None:
            return ""
        if p.poll() is None:
            p.kill()
        try:
            _, err = p.communicate(timeout=3)
        except (subprocess.TimeoutExpired, ValueError):
            err = b""
        return f"(exit code {p.returncode}) stderr: {(err or b'').decode(errors='replace')[-2000:]}"

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 3.0) -> int | None:
        """Terminate (SIGTERM, then SIGKILL); returns the exit code."""
        p, self.proc = self.proc, None
        if p is None:
            return None
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout)
        for t in self._drain:  # the exit summary into self.log
            t.join(timeout)
        self._drain = []
        for s in (p.stdout, p.stderr):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        return p.returncode

    def __enter__(self) -> "SimBoard":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.stop()
        except Exception:  # noqa: BLE001
            pass
