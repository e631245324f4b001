"""The simulated board: the firmware ELF under simavr, its UART on a pty.

The only host module that knows about the simulator. It runs
``out/bin/simboard [options] out/firmware/rig.elf``, reads the line
``PTY <slave path>`` the program prints on stdout at start, and hands that path
out as :attr:`SimBoard.port`; everything else (Link, Rig, CLI) sees a serial port.
:meth:`SimBoard.board_seconds` is the board's own clock (simulated time), which
a :class:`~stickslip.link.Link` takes as ``board_clock`` so that its timeouts
give a board that falls behind the wall clock its own time.

``calibrated=True`` boots the board with an EEPROM in which the firmware has
saved its parameters, as on a rig that has been set up: the simulated rig's
sensors match the firmware's defaults, so those are its calibration. Without it
the EEPROM is blank and the board reports FW_F_EEPROM_DEFAULTS, as a board whose
EEPROM was lost.

>>> with SimBoard() as sb:
...     with Rig(sb.port, board_clock=sb.board_seconds) as rig: ...
"""

from __future__ import annotations

import hashlib
import mmap
import os
import select
import shutil
import struct
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Sequence

REPO = Path(__file__).resolve().parents[2]
DEFAULT_EXE = REPO / "out" / "bin" / "simboard"
DEFAULT_ELF = REPO / "out" / "firmware" / "rig.elf"
CALIBRATED_DIR = REPO / "out" / "sim"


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
                 options: Sequence[str] = (), start_timeout: float = 10.0,
                 calibrated: bool = False) -> None:
        self.exe = Path(exe or os.environ.get("STICKSLIP_SIMBOARD", DEFAULT_EXE))
        self.elf = Path(elf or os.environ.get("STICKSLIP_ELF", DEFAULT_ELF))
        self.options = list(options)
        self.start_timeout = start_timeout
        self.calibrated = calibrated
        self.proc: subprocess.Popen[bytes] | None = None
        self.port: str | None = None
        self.log: list[str] = []
        self._drain: list[threading.Thread] = []
        self._tmp: str | None = None
        self._clock: mmap.mmap | None = None

    @property
    def command(self) -> list[str]:
        extra = []
        if self._tmp is not None:
            extra += ["--clock", os.path.join(self._tmp, "clock")]
            if self.calibrated:
                extra += ["--eeprom", os.path.join(self._tmp, "eeprom.bin")]
        return [str(self.exe), *extra, *self.options, str(self.elf)]

    def board_seconds(self) -> float:
        """Simulated time since the board's reset, s (0 before its first pump)."""
        m = self._clock
        if m is None:
            raise SimBoardError("simulated board not running")
        while True:  # two reads agree: not torn by a concurrent write
            a = struct.unpack_from("<QQ", m)
            if struct.unpack_from("<QQ", m) == a:
                break
        cycles, hz = a
        return cycles / hz if hz else 0.0

    def start(self) -> str:
        if self.proc is not None:
            raise SimBoardError("simulated board already running")
        for what, p in (("simulator", self.exe), ("firmware ELF", self.elf)):
            if not p.is_file():
                raise SimBoardError(f"{what} not found: {p} (build it: make firmware simboard)")
        image = calibrated_eeprom(self.exe, self.elf) if self.calibrated else None
        self._tmp = tempfile.mkdtemp(prefix="simboard-")
        if image is not None:
            shutil.copyfile(image, os.path.join(self._tmp, "eeprom.bin"))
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
        with open(os.path.join(self._tmp, "clock"), "rb") as f:  # created before the PTY line
            self._clock = mmap.mmap(f.fileno(), 16, access=mmap.ACCESS_READ)
        return self.port  # type: ignore[return-value]

    def _collect(self, stream: Any) -> None:
        for line in iter(stream.readline, b""):
            self.log.append(line.decode(errors="replace").rstrip("\n"))
            del self.log[:-200]

    def _stop_and_collect(self) -> str:
        """Kill a simulator that failed to start; its stderr (last 2000 chars)."""
        p, self.proc = self.proc, None
        self._remove_tmp()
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
            self._remove_tmp()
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
        self._remove_tmp()
        return p.returncode

    def _remove_tmp(self) -> None:
        if self._clock is not None:
            self._clock.close()
            self._clock = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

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


def calibrated_eeprom(exe: Path, elf: Path) -> Path:
    """An EEPROM image in which this firmware saved its own parameters (made
    once per ELF, by the firmware's SAVE_PARAMS, and kept under out/sim/)."""
    from .rig import Rig

    digest = hashlib.sha256(elf.read_bytes()).hexdigest()[:16]
    path = CALIBRATED_DIR / f"calibrated-{digest}.eeprom"
    if path.is_file():
        return path
    CALIBRATED_DIR.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="eeprom-", dir=CALIBRATED_DIR))
    try:
        image = tmp / "eeprom.bin"
        sb = SimBoard(elf, exe=exe, options=["--quiet", "--eeprom", str(image)])
        with sb:
            with Rig(sb.port, timeout=2.0, board_clock=sb.board_seconds) as rig:
                rig.save_params()
        if not image.is_file():
            raise SimBoardError(f"the simulated board wrote no EEPROM image ({sb.log[-3:]})")
        os.replace(image, path)  # atomic: a concurrent maker writes the same bytes
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path
