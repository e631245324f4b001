"""A fault-injecting relay between the host and a board, with exact accounting.

:class:`FaultRelay` opens the board's port (``/dev/ttyACM0`` or the simulated
board's pty) with pyserial and creates a new raw pseudo-terminal for the host
(:attr:`FaultRelay.port`). A thread forwards bytes both ways and damages them
on the way, independently per direction (``down`` host -> board, ``up``
board -> host), as :class:`Faults` says: each bit flipped with probability
``ber``, each byte dropped with probability ``drop``; and :class:`Silence`
intervals discard every byte of a direction, as a pulled cable does. Faults are
drawn from numpy Generators seeded from ``seed``, as events on the index of
the bytes they apply to, so a given byte stream is damaged the same way however
the reads cut it into chunks.

Accounting, per direction, independent of the host's decoder: the stream as
sent and the stream as delivered are split into frames at 0x00 (a frame may
start with a 0x00 too; empty frames are idle fill) and decoded
(``id | seq | payload | crc16 LE``, firmware/protocol.h). Counts: packets sent
by kind, delivered intact (byte-identical to a sent one), lost (sent - intact),
corrupted but valid (passing the CRC but never sent: the only ones a receiver
could act on), bits flipped, bytes dropped, bytes silenced, bad frames and CRC
errors produced.

Matching rule (memory bounded): faults never reorder or insert bytes, so a sent
packet arrives intact only as the delivered frame that ends at the first kept
byte after its last byte. Delivered packets are matched in order against the
sent packets still pending (the oldest identical one; the pending ones before
it can no longer arrive and are lost), and once any later byte has been kept,
or the packet's own last byte was discarded, its fate is decided. So at most
one packet stays pending between chunks (one whose delimiter was lost and
whose next kept byte has not come yet), whatever the run's length.

Lost packets are also listed (:meth:`FaultRelay.lost_packets`: kind, id, seq,
telemetry step), the most recent ``keep_lost`` of them, so that a test can say
exactly which telemetry frames the host must miss; the counts stay exact when
the list overflows.

A silence applies to whole reads (bytes are classified by the time they were
read). A receiver that does not read holds the sender back (the relay stops
reading it once 64 KB wait), as the simulated board pauses for a slow host.

>>> with SimBoard(options=["--quiet", "--realtime"]) as sb, \\
...         FaultRelay(sb.port, up=Faults(ber=1e-3), seed=1) as relay:
...     with Rig(relay.port, timeout=2.0) as rig:
...         tel = rig.stream(1000, n_frames=2000)
...     relay.stats()["up"]["lost"]["telemetry"], relay.lost_packets("up")
"""

from __future__ import annotations

import binascii
import collections
import errno
import os
import select
import termios
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from . import protocol as P

DOWN, UP = "down", "up"
DIRECTIONS = (DOWN, UP)
TELEMETRY_IDS = frozenset(P.TELEMETRY_TYPES)
REPLY_IDS = frozenset((P.lib.FW_MSG_ACK, P.lib.FW_MSG_NACK))
KINDS = {DOWN: ("command",), UP: ("telemetry", "reply", "other")}

_READ_SIZE = 65536
_HIGH_WATER = 65536      # bytes waiting for the receiver before the sender is no longer read
_MAX_GAP = 1 << 50       # bits between two events at most (beyond any run; avoids overflow)


def check_probability(what: str, value: float) -> float:
    """``value`` as a float in 0..1, else ValueError naming ``what``."""
    v = float(value)
    if not 0.0 <= v <= 1.0:  # also refuses nan
        raise ValueError(f"{what} = {value!r}: allowed a probability 0..1")
    return v


@dataclass(frozen=True)
class Faults:
    """Random faults of one direction. ``msg_ids``: only the frames whose packet
    id is one of these are damaged, from their id byte to their last byte (not
    their COBS code byte, whose frame is not known yet when it passes, nor their
    delimiters, so no other frame is harmed); None damages every byte."""

    ber: float = 0.0                    #: probability of each bit flipping
    drop: float = 0.0                   #: probability of each byte being lost
    msg_ids: frozenset[int] | None = None

    def __post_init__(self) -> None:
        check_probability("Faults.ber", self.ber)
        check_probability("Faults.drop", self.drop)
        if self.msg_ids is not None:
            ids = frozenset(int(i) for i in self.msg_ids)
            if not ids or any(not 0 <= i <= 255 for i in ids):
                raise ValueError(f"Faults.msg_ids = {sorted(ids)}: allowed packet ids 0..255, "
                                 "at least one")
            object.__setattr__(self, "msg_ids", ids)

    @property
    def active(self) -> bool:
        return self.ber > 0.0 or self.drop > 0.0


@dataclass(frozen=True)
class Silence:
    """Every byte of ``direction`` (down, up or both) read during
    [start, start + duration) seconds after the relay started is discarded."""

    start: float
    duration: float
    direction: str = "both"

    def __post_init__(self) -> None:
        for name in ("start", "duration"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"silence {name} = {getattr(self, name)!r}: allowed a finite "
                                 "number of seconds >= 0")
        if self.direction not in (DOWN, UP, "both"):
            raise ValueError(f"silence direction {self.direction!r}: allowed down, up or both")

    @classmethod
    def parse(cls, text: str, what: str = "--silence") -> "Silence":
        """``START:DURATION[:down|up|both]`` (seconds), else ValueError naming ``what``."""
        parts = text.split(":")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            return cls(float(parts[0]), float(parts[1]), *parts[2:])
        except ValueError:
            raise ValueError(f"{what} {text!r}: allowed START:DURATION[:down|up|both], START and "
                             "DURATION finite seconds >= 0 (from the relay's start)") from None

    def covers(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True)
class LostPacket:
    direction: str
    kind: str          #: command, telemetry, reply or other
    id: int
    seq: int
    step: int | None   #: telemetry: its step counter (the payload's first u32)


def packet_kind(direction: str, pid: int) -> str:
    if direction == DOWN:
        return "command"
    if pid in TELEMETRY_IDS:
        return "telemetry"
    return "reply" if pid in REPLY_IDS else "other"


# ---- decoding (independent of stickslip.protocol's FrameSplitter) ------------------

OK, CRC_ERROR, BAD = "ok", "crc", "bad"


def cobs_decode(frame: bytes) -> bytes | None:
    """The packet in one COBS frame (no delimiters), None when malformed."""
    out = bytearray()
    i, n = 0, len(frame)
    while i < n:
        code = frame[i]
        end = i + code
        if code == 0 or end > n:
            return None
        out += frame[i + 1:end]
        i = end
        if code != 0xFF and i < n:  # a block shorter than 254 bytes stood for a zero
            out.append(0)
    return bytes(out)


def check_frame(frame: bytes) -> tuple[str, bytes]:
    """(OK, packet), (CRC_ERROR, packet) or (BAD, b"") for one non-empty frame."""
    raw = cobs_decode(frame)
    if raw is None or not 4 <= len(raw) <= P.MAX_PACKET:
        return BAD, b""
    if binascii.crc_hqx(raw[:-2], 0xFFFF) != int.from_bytes(raw[-2:], "little"):
        return CRC_ERROR, raw
    return OK, raw


class Splitter:
    """Bytes in, frames out: (status, packet, stream index of the 0x00 ending it).
    A frame longer than any packet's is bad without being kept."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overlong = False
        self._pos = 0  # stream index of the next byte

    def feed(self, data: bytes) -> list[tuple[str, bytes, int]]:
        out: list[tuple[str, bytes, int]] = []
        start = 0
        while True:
            z = data.find(0, start)
            self._add(data[start:] if z < 0 else data[start:z])
            if z < 0:
                break
            if self._overlong:
                out.append((BAD, b"", self._pos + z))
            elif self._buf:
                out.append((*check_frame(bytes(self._buf)), self._pos + z))
            self._buf.clear()
            self._overlong = False
            start = z + 1
        self._pos += len(data)
        return out

    def _add(self, chunk: bytes) -> None:
        if self._overlong or not chunk:
            return
        self._buf += chunk
        if len(self._buf) > P.MAX_FRAME:
            self._overlong = True
            self._buf.clear()


# ---- fault injection -----------------------------------------------------------


class _Events:
    """Independent events of probability ``p`` at each index 0, 1, 2, ... of an
    endless sequence, drawn as geometric gaps: the same indices come out however
    the sequence is cut into chunks."""

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self._p = p
        self._rng = rng
        self._base = 0                          # index of the next chunk's first element
        self._last = -1                         # the last event drawn (absolute index)
        self._ahead = np.empty(0, np.int64)     # events drawn, not yet reached

    def take(self, n: int) -> np.ndarray:
        """The events among the next ``n`` elements, as indices into them."""
        end = self._base + n
        if self._p == 0.0 or n == 0:
            self._base = end
            return self._ahead[:0]
        while self._last < end:
            k = int((end - self._last) * self._p * 1.25) + 16
            gaps = np.minimum(self._rng.geometric(self._p, k), _MAX_GAP)
            drawn = self._last + np.cumsum(gaps)
            self._ahead = np.concatenate((self._ahead, drawn))
            self._last = int(drawn[-1])
        i = int(np.searchsorted(self._ahead, end))
        out = self._ahead[:i] - self._base
        self._ahead = self._ahead[i:]
        self._base = end
        return out


class _FrameIds:
    """Follows the sent stream's frames across chunks and marks the bytes of the
    frames whose packet id is selected (id byte to last byte, see :class:`Faults`)."""

    def __init__(self, ids: frozenset[int]) -> None:
        self._ids = ids
        self._flen = 0   # bytes of the unfinished frame seen so far
        self._fid = -1   # its id, once seen

    def mask(self, data: bytes) -> np.ndarray:
        out = np.zeros(len(data), bool)
        start, fid = -self._flen, self._fid   # code byte of the frame in progress
        while True:
            z = data.find(0, max(start, 0))
            stop = len(data) if z < 0 else z   # its delimiter, or the chunk's end
            id_at = start + 1
            if stop > id_at:
                fid = data[id_at] if id_at >= 0 else fid
                if fid in self._ids:
                    out[max(id_at, 0):stop] = True
            else:
                fid = -1
            if z < 0:
                break
            start = z + 1
        self._flen, self._fid = len(data) - start, fid
        return out


@dataclass
class _Sent:
    packet: bytes
    end: int   # stream index of the delimiter that ended it


class _Direction:
    """One direction: damages its bytes and keeps its accounts (callers hold the lock)."""

    def __init__(self, name: str, faults: Faults, silences: Sequence[Silence],
                 seeds: Sequence[np.random.SeedSequence], keep_lost: int) -> None:
        self.name = name
        self.faults = faults
        self.silences = [s for s in silences if s.direction in (name, "both")]
        self._drops = _Events(faults.drop, np.random.default_rng(seeds[0]))
        self._flips = _Events(faults.ber, np.random.default_rng(seeds[1]))
        self._ids = _FrameIds(faults.msg_ids) if faults.msg_ids is not None else None
        self._sent_frames, self._got_frames = Splitter(), Splitter()
        self._pending: collections.deque[_Sent] = collections.deque()
        self._pos = 0          # sent-stream index of the next byte
        self._last_kept = -1   # sent-stream index of the last byte passed on
        self.out = bytearray()  # damaged bytes waiting for the receiver
        self.lost: collections.deque[LostPacket] = collections.deque(maxlen=keep_lost)
        self.counts = dict.fromkeys(("bytes_in", "bytes_out", "bits_flipped", "bytes_dropped",
                                     "bytes_silenced", "corrupted_valid", "bad_frames",
                                     "crc_errors", "sent_bad_frames", "sent_crc_errors"), 0)
        self.sent = dict.fromkeys(KINDS[name], 0)
        self.intact = dict.fromkeys(KINDS[name], 0)

    def process(self, data: bytes, t: float) -> None:
        """Damage one chunk read at ``t`` s, queue it for the receiver, account for it."""
        c = self.counts
        c["bytes_in"] += len(data)
        mask = self._ids.mask(data) if self._ids is not None else None
        if any(s.covers(t) for s in self.silences):
            out, last = b"", -1
            c["bytes_silenced"] += len(data)
        elif self.faults.active:
            out, last = self._damage(data, mask)
        else:
            out, last = data, len(data) - 1
        for status, packet, end in self._sent_frames.feed(data):
            if status == OK:
                self.sent[packet_kind(self.name, packet[0])] += 1
                self._pending.append(_Sent(packet, end))
            else:
                c["sent_crc_errors" if status == CRC_ERROR else "sent_bad_frames"] += 1
        for status, packet, _ in self._got_frames.feed(out):
            if status == OK:
                self._match(packet)
            else:
                c["crc_errors" if status == CRC_ERROR else "bad_frames"] += 1
        if last >= 0:
            self._last_kept = self._pos + last
        self._pos += len(data)
        self._settle()
        c["bytes_out"] += len(out)
        self.out += out

    def _damage(self, data: bytes, mask: np.ndarray | None) -> tuple[bytes, int]:
        """Drops, then bit flips among the bytes kept; the bytes passed on and the
        chunk index of the last one (-1: none)."""
        arr = np.frombuffer(data, np.uint8).copy()
        subject = np.arange(arr.size) if mask is None else np.flatnonzero(mask)
        dropped = subject[self._drops.take(subject.size)]
        keep = np.ones(arr.size, bool)
        keep[dropped] = False
        alive = subject[keep[subject]] if dropped.size else subject
        bits = self._flips.take(8 * alive.size)
        if bits.size:
            np.bitwise_xor.at(arr, alive[bits >> 3], (1 << (bits & 7)).astype(np.uint8))
        self.counts["bytes_dropped"] += int(dropped.size)
        self.counts["bits_flipped"] += int(bits.size)
        kept = np.flatnonzero(keep) if dropped.size else None
        last = arr.size - 1 if kept is None else (int(kept[-1]) if kept.size else -1)
        return (arr.tobytes() if kept is None else arr[kept].tobytes()), last

    def _match(self, packet: bytes) -> None:
        """A delivered packet that passes its CRC: the oldest identical pending one."""
        for k, s in enumerate(self._pending):
            if s.packet == packet:
                for _ in range(k):  # sent before it, so they can no longer arrive
                    self._lose(self._pending.popleft())
                self._pending.popleft()
                self.intact[packet_kind(self.name, packet[0])] += 1
                return
        self.counts["corrupted_valid"] += 1

    def _settle(self) -> None:
        """Lose every pending packet whose fate is decided: all but one whose last
        byte is the last byte passed on (its delimiter lost, the next kept byte to come)."""
        keep = [s for s in self._pending if s.end - 1 == self._last_kept]
        for s in self._pending:
            if s.end - 1 != self._last_kept:
                self._lose(s)
        self._pending = collections.deque(keep)

    def _lose(self, s: _Sent) -> None:
        kind = packet_kind(self.name, s.packet[0])
        step = (int.from_bytes(s.packet[2:6], "little")
                if kind == "telemetry" and len(s.packet) >= 8 else None)
        self.lost.append(LostPacket(self.name, kind, s.packet[0], s.packet[1], step))

    def finish(self) -> None:
        """The run is over: what is still pending is lost."""
        while self._pending:
            self._lose(self._pending.popleft())

    def stats(self) -> dict:
        """Counts; packets by kind and "total"; ``lost`` is sent - intact, so it includes
        the ``undecided`` one (if any) whose next kept byte has not come yet."""
        sent, intact = dict(self.sent), dict(self.intact)
        lost = {k: sent[k] - intact[k] for k in sent}
        for d in (sent, intact, lost):
            d["total"] = sum(d.values())
        return {**self.counts, "sent": sent, "intact": intact, "lost": lost,
                "undecided": len(self._pending)}


# ---- the relay --------------------------------------------------------------------


def make_raw(fd: int) -> None:
    """cfmakeraw(3) on a terminal: no echo, no line discipline, 8 bits, no parity."""
    iflag, oflag, cflag, lflag, ispeed, ospeed, cc = termios.tcgetattr(fd)
    iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP
               | termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON)
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag = (cflag & ~(termios.CSIZE | termios.PARENB)) | termios.CS8
    cc[termios.VMIN], cc[termios.VTIME] = 1, 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, ispeed, ospeed, cc])


class FaultRelay:
    """``with FaultRelay(upstream, down=Faults(...), up=Faults(...), seed=1) as relay:``
    the host opens :attr:`port`; :meth:`stats` at any time, :meth:`lost_packets`.

    ``silence`` times are seconds of ``clock`` since :meth:`start`; ``keep_lost``
    bounds the list of lost packets kept (the counts are exact regardless).
    ``link``: also make this path a symlink to the pty (removed at close).
    """

    def __init__(self, upstream: str, *, down: Faults = Faults(), up: Faults = Faults(),
                 silence: Sequence[Silence] = (), seed: int = 0, keep_lost: int = 10_000,
                 link: str | os.PathLike | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.upstream = upstream
        self.link = None if link is None else os.fspath(link)
        self._clock = clock
        seeds = np.random.SeedSequence(seed).spawn(4)
        self._dirs = {DOWN: _Direction(DOWN, down, silence, seeds[:2], keep_lost),
                      UP: _Direction(UP, up, silence, seeds[2:], keep_lost)}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._t0 = 0.0
        self._ser = None
        self.port: str | None = None

    # ---- lifecycle -------------------------------------------------------------

    def start(self) -> str:
        """Open the upstream port, create the pty, start forwarding; the pty path."""
        import serial  # pyserial

        if self._thread is not None:
            raise RuntimeError("the relay is already running")
        self._master, self._slave = os.openpty()
        self._wake_r, self._wake_w = os.pipe()
        try:
            make_raw(self._slave)   # the slave stays open here: hosts may open and close it
            os.set_blocking(self._master, False)
            self.port = os.ttyname(self._slave)
            self._ser = serial.Serial(self.upstream, P.BAUD, timeout=0)
            self._up_fd = self._ser.fileno()
            os.set_blocking(self._up_fd, False)
            if self.link is not None:
                if os.path.islink(self.link):
                    os.unlink(self.link)
                os.symlink(self.port, self.link)
        except BaseException:
            self._release()
            raise
        self._t0 = self._clock()
        self._thread = threading.Thread(target=self._run, name=f"faultlink-{self.upstream}",
                                        daemon=True)
        self._thread.start()
        return self.port

    def close(self) -> None:
        """Stop forwarding; every packet still pending is then lost."""
        if self._thread is None:
            return
        os.write(self._wake_w, b"x")
        self._thread.join()
        self._thread = None
        with self._lock:
            for d in self._dirs.values():
                d.finish()
        self._release()

    def _release(self) -> None:
        if self.link is not None and os.path.islink(self.link) \
                and os.readlink(self.link) == self.port:
            os.unlink(self.link)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            os.close(fd)
        if self._ser is not None:
            self._ser.close()
            self._ser = None

    def __enter__(self) -> "FaultRelay":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        """Forwarding (False after close, or when the upstream port failed: :attr:`error`)."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        return self._error

    # ---- results -----------------------------------------------------------------

    def stats(self) -> dict:
        """Counts of both directions (a snapshot; safe from any thread)."""
        with self._lock:
            out = {d: self._dirs[d].stats() for d in DIRECTIONS}
        out["elapsed_s"] = self._clock() - self._t0
        return out

    def lost_packets(self, direction: str = UP) -> list[LostPacket]:
        """The most recent lost packets of ``direction`` whose fate is decided, oldest
        first (all of them after :meth:`close`, unless more than ``keep_lost``)."""
        with self._lock:
            return list(self._dirs[direction].lost)

    # ---- forwarding ---------------------------------------------------------------

    def _run(self) -> None:
        poller = select.poll()
        poller.register(self._wake_r, select.POLLIN)
        # direction -> (fd read from, fd written to)
        ends = {DOWN: (self._master, self._up_fd), UP: (self._up_fd, self._master)}
        try:
            while True:
                want = {self._master: 0, self._up_fd: 0}
                for name, (src, dst) in ends.items():
                    if len(self._dirs[name].out) < _HIGH_WATER:
                        want[src] |= select.POLLIN
                    if self._dirs[name].out:
                        want[dst] |= select.POLLOUT
                for fd, ev in want.items():
                    poller.register(fd, ev)
                ready = dict(poller.poll())
                if self._wake_r in ready:
                    return
                for name, (src, dst) in ends.items():
                    ev = ready.get(src, 0)
                    if ev & (select.POLLIN | select.POLLHUP | select.POLLERR):
                        self._read(name, src)
                    if ready.get(dst, 0) & select.POLLOUT:
                        self._write(name, dst)
        except Exception as exc:  # noqa: BLE001 - a failed port ends the relay
            self._error = exc

    def _read(self, name: str, fd: int) -> None:
        try:
            data = os.read(fd, _READ_SIZE)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:
                raise ConnectionError(f"{self._port_name(fd)} closed") from exc
            raise
        if not data:
            raise ConnectionError(f"{self._port_name(fd)} closed")
        t = self._clock() - self._t0
        with self._lock:
            self._dirs[name].process(data, t)

    def _write(self, name: str, fd: int) -> None:
        out = self._dirs[name].out
        try:
            n = os.write(fd, out)
        except BlockingIOError:
            return
        del out[:n]

    def _port_name(self, fd: int) -> str:
        return self.upstream if fd == self._up_fd else f"pty {self.port}"
