"""The board link: framing over a serial port, request/response by seq, telemetry.

:class:`Link` is the same on a real port (``/dev/ttyACM0``) and on the simulated
board's pty: it only knows a port name. A reader thread feeds every byte into a
:class:`~stickslip.protocol.FrameSplitter`; replies (ACK/NACK) are matched to the
waiting request by seq, telemetry goes to its own queue. Nothing is retried,
interpolated or hidden: every lost telemetry frame (gap in the telemetry seq),
every bad frame, CRC error, reply nobody waited for and request that timed out
is counted in :meth:`Link.stats`.

Command seqs run 1..255 (0 is skipped: the board answers a frame whose header it
cannot trust with a NACK carrying cmd 0 and seq 0, counted as ``untrusted_nacks``).
One request is in flight at a time (a lock), so a reply can only belong to it.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from . import protocol as P


class LinkError(RuntimeError):
    """The port failed or closed."""


class LinkTimeout(LinkError, TimeoutError):
    """No reply to a command within the timeout."""


@dataclass
class Reply:
    ok: bool          #: ACK (True) or NACK (False)
    cmd: int          #: the command id the reply is about
    seq: int
    payload: bytes    #: ACK: the reply payload after the command id; NACK: fw_nack bytes
    t_host: float     #: time.monotonic() at reception


@dataclass
class LinkStats:
    tx_frames: int = 0
    rx_frames: int = 0
    bad_frames: int = 0        #: COBS errors, bad lengths, over-long frames
    crc_errors: int = 0
    telemetry: int = 0         #: telemetry frames received
    telemetry_lost: int = 0    #: telemetry frames missing (seq gaps, mod 256)
    telemetry_overflow: int = 0  #: telemetry frames dropped because the host queue was full
    replies: int = 0
    unmatched_replies: int = 0  #: replies with no waiting request (late, duplicate)
    untrusted_nacks: int = 0   #: NACK cmd 0 / seq 0: the board could not trust a header
    timeouts: int = 0
    unknown_msgs: int = 0
    bad_replies: int = 0       #: ACK without the command id
    last_untrusted: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["last_untrusted"] = list(self.last_untrusted)
        return d


class Link:
    """One open port. ``Link(port)`` opens it; :meth:`close` (or ``with``) closes.

    ``port`` is a device name, or an object with pyserial's ``read``/``write``/
    ``in_waiting``/``close`` (for tests).
    """

    def __init__(self, port: Any, baud: int = P.BAUD, *, timeout: float = 0.5,
                 telemetry_queue: int = 1_000_000, read_timeout: float = 0.02) -> None:
        if isinstance(port, str):
            import serial  # pyserial

            try:
                self._ser = serial.Serial(port, baud, timeout=read_timeout)
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"cannot open {port}: {exc}") from exc
            self.port = port
        else:
            self._ser = port
            self.port = getattr(port, "name", repr(port))
        self.timeout = timeout
        self.stats = LinkStats()
        self._splitter = P.FrameSplitter()
        self._tx_lock = threading.Lock()
        self._req_lock = threading.Lock()
        self._cv = threading.Condition()
        self._pending_seq: int | None = None
        self._reply: Reply | None = None
        self._seq = 0
        self._tele: collections.deque[tuple[float, P.Packet]] = collections.deque()
        self._tele_max = telemetry_queue
        self._tele_last_seq: int | None = None
        self._closed = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._reader, name=f"link-{self.port}",
                                        daemon=True)
        self._thread.start()

    # ---- lifecycle ----------------------------------------------------------

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._thread.join(timeout=2.0)
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing a dead port
            pass

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        return not self._closed and self._error is None

    # ---- reading -----------------------------------------------------------------

    def _reader(self) -> None:
        ser = self._ser
        try:
            while not self._closed:
                n = getattr(ser, "in_waiting", 0)
                data = ser.read(n if n > 0 else 1)
                if not data:
                    continue
                t = time.monotonic()
                sp = self._splitter
                for pkt in sp.feed(data):
                    self._dispatch(pkt, t)
                self.stats.bad_frames = sp.bad_frames
                self.stats.crc_errors = sp.crc_errors
                self.stats.rx_frames = sp.frames
        except Exception as exc:  # noqa: BLE001 - any port failure ends the link
            if not self._closed:
                self._error = exc
        finally:
            with self._cv:
                self._cv.notify_all()

    def _dispatch(self, pkt: P.Packet, t: float) -> None:
        st = self.stats
        if pkt.id in P.TELEMETRY_TYPES:  # rig or HIL telemetry: one seq counter
            st.telemetry += 1
            if self._tele_last_seq is not None:
                st.telemetry_lost += (pkt.seq - self._tele_last_seq - 1) & 0xFF
            self._tele_last_seq = pkt.seq
            if len(self._tele) >= self._tele_max:
                st.telemetry_overflow += 1
                return
            self._tele.append((t, pkt))
            return
        if pkt.id == P.lib.FW_MSG_ACK:
            if not pkt.payload:
                st.bad_replies += 1
                return
            rep = Reply(True, pkt.payload[0], pkt.seq, pkt.payload[1:], t)
        elif pkt.id == P.lib.FW_MSG_NACK:
            cmd = pkt.payload[0] if pkt.payload else 0
            rep = Reply(False, cmd, pkt.seq, pkt.payload, t)
            if pkt.seq == 0 and cmd == 0:
                st.untrusted_nacks += 1
                try:
                    info = P.unpack("fw_nack", pkt.payload)
                    info["error_name"] = P.name_of(P.ERROR_NAME, info["error"], "fw_error")
                except P.FrameError:
                    info = {"raw": pkt.payload.hex()}
                st.last_untrusted = (st.last_untrusted + [info])[-8:]
                return
        else:
            st.unknown_msgs += 1
            return
        st.replies += 1
        with self._cv:
            if self._pending_seq is not None and rep.seq == self._pending_seq:
                self._reply = rep
                self._pending_seq = None
                self._cv.notify_all()
            else:
                st.unmatched_replies += 1

    # ---- writing -------------------------------------------------------------------

    def write_raw(self, data: bytes) -> None:
        """Put bytes on the wire as they are (tests: garbage, resync)."""
        self._check()
        with self._tx_lock:
            self._ser.write(data)
            flush = getattr(self._ser, "flush", None)
            if flush:
                flush()

    def send(self, pid: int, seq: int, payload: bytes = b"") -> None:
        """Send one packet (no reply awaited)."""
        self.write_raw(P.encode_frame(pid, seq, payload))
        self.stats.tx_frames += 1

    def _next_seq(self) -> int:
        self._seq = self._seq % 255 + 1  # 1..255
        return self._seq

    def request(self, cmd: int, payload: bytes = b"", timeout: float | None = None) -> Reply:
        """Send command ``cmd`` and wait for its ACK or NACK (matched by seq).

        Raises :class:`LinkTimeout` when none arrives in ``timeout`` seconds
        (default: the link's), :class:`LinkError` when the port fails.
        """
        tmo = self.timeout if timeout is None else timeout
        with self._req_lock:
            self._check()
            seq = self._next_seq()
            with self._cv:
                self._pending_seq = seq
                self._reply = None
            self.send(cmd, seq, payload)
            deadline = time.monotonic() + tmo
            with self._cv:
                while self._reply is None:
                    left = deadline - time.monotonic()
                    if left <= 0 or self._error is not None or self._closed:
                        break
                    self._cv.wait(left)
                rep, self._reply = self._reply, None
                self._pending_seq = None
            if rep is None:
                self._check()
                self.stats.timeouts += 1
                name = P.name_of(P.CMD_NAME, cmd, "command")
                extra = ""
                if self.stats.untrusted_nacks:
                    extra = (f"; the board reported {self.stats.untrusted_nacks} frame(s) "
                             f"it could not trust so far")
                raise LinkTimeout(f"no reply to {name} (seq {seq}) within {tmo:g} s "
                                  f"on {self.port}{extra}")
            return rep

    def _check(self) -> None:
        if self._error is not None:
            raise LinkError(f"{self.port}: {self._error}") from self._error
        if self._closed:
            raise LinkError(f"{self.port}: link closed")

    # ---- telemetry ------------------------------------------------------------------

    def reset_telemetry(self) -> None:
        """Forget queued telemetry and the last seq (before a new stream)."""
        self._tele.clear()
        self._tele_last_seq = None

    def telemetry_pending(self) -> int:
        return len(self._tele)

    def take_telemetry(self, max_n: int | None = None) -> list[tuple[float, P.Packet]]:
        """Queued telemetry packets (host reception time, packet), oldest first."""
        out = []
        q = self._tele
        n = len(q) if max_n is None else min(max_n, len(q))
        for _ in range(n):
            out.append(q.popleft())
        return out

    def wait_telemetry(self, n: int = 1, timeout: float = 1.0) -> bool:
        """Wait until at least ``n`` telemetry frames are queued (polling)."""
        deadline = time.monotonic() + timeout
        while len(self._tele) < n:
            self._check()
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.002)
        return True
