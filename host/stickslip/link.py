"""The board link: framing over a serial port, request/response by seq, telemetry.

:class:`Link` is the same on a real port (``/dev/ttyACM0``) and on the simulated
board's pty: it only knows a port name. A reader thread feeds every byte into a
:class:`~stickslip.protocol.FrameSplitter`; replies (ACK/NACK) are matched to the
waiting request by seq, telemetry goes to its own queue. Nothing is
interpolated or hidden: every lost telemetry frame (gap in the telemetry seq),
every bad frame, CRC error, reply nobody waited for, retry and request that
timed out is counted in :meth:`Link.stats`.

Retries: a request whose reply does not come within the timeout, or that the
board answers with an untrusted-header NACK (its frame was damaged on the way),
is sent again as the identical frame, up to ``retries`` times. The board
answers a repeat of a state-changing command with its first reply and does not
act twice (protocol.h, "Repeats"); read-only commands it simply answers again.

Timeouts: with ``board_clock`` (a callable giving the board's own time in
seconds, as the simulated board offers) a timeout passes only when both the
wall clock and the board's clock have advanced by it, so a board that falls
behind the wall clock (a loaded machine) is given its own time to answer.

Command seqs run 1..255 from a random start (0 is skipped: the board answers a
frame whose header it cannot trust with a NACK carrying cmd 0 and seq 0, counted
as ``untrusted_nacks``); a new link therefore seldom repeats the last frame of
the one before it. One request is in flight at a time (a lock), so a reply can
only belong to it.
"""

from __future__ import annotations

import collections
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from . import protocol as P


#: per attempt: a real Uno answers in 1-16 ms over USB; a retry of a reply that was
#: only late costs nothing (the board answers the repeat without acting again)
DEFAULT_TIMEOUT_S = 0.2
#: enough that a link losing a third of its replies (a bit-error rate of 1e-3 and a
#: long reply) still gets every request through: 0.37 ** 9 ~ 1e-4
DEFAULT_RETRIES = 8
#: a board whose clock stands still (stopped, dead) is given at most this much wall
#: time per attempt: BOARD_WAIT_FACTOR timeouts, and no less than BOARD_WAIT_MIN_S
BOARD_WAIT_FACTOR = 20.0
BOARD_WAIT_MIN_S = 5.0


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
    retries: int = 0           #: frames sent again (no reply in time, or a damaged frame)
    retried_requests: int = 0  #: requests answered only after a retry
    timeouts: int = 0          #: requests with no reply after every retry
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

    def __init__(self, port: Any, baud: int = P.BAUD, *, timeout: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES, board_clock: Callable[[], float] | None = None,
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
        if not (timeout > 0):
            raise ValueError(f"timeout = {timeout!r}: allowed > 0 s")
        if not (isinstance(retries, int) and 0 <= retries <= 100):
            raise ValueError(f"retries = {retries!r}: allowed an integer 0..100")
        self.timeout = timeout
        self.retries = retries
        self.board_clock = board_clock
        self.stats = LinkStats()
        self._splitter = P.FrameSplitter()
        self._tx_lock = threading.Lock()
        self._req_lock = threading.Lock()
        self._cv = threading.Condition()
        self._pending_seq: int | None = None
        self._reply: Reply | None = None
        self._seq = random.randrange(255)
        self._untrusted_seen = 0   # untrusted NACKs so far (a request retries on a new one)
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
                with self._cv:
                    st.untrusted_nacks += 1
                    self._cv.notify_all()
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

    def request(self, cmd: int, payload: bytes = b"", timeout: float | None = None,
                retries: int | None = None) -> Reply:
        """Send command ``cmd`` and wait for its ACK or NACK (matched by seq),
        sending the same frame again up to ``retries`` times (default: the link's).

        Raises :class:`LinkTimeout` when no attempt is answered within ``timeout``
        seconds (default: the link's) of the wall clock and of the board's clock,
        :class:`LinkError` when the port fails.
        """
        tmo = self.timeout if timeout is None else timeout
        tries = 1 + (self.retries if retries is None else retries)
        with self._req_lock:
            self._check()
            seq = self._next_seq()
            frame = P.encode_frame(cmd, seq, payload)
            rep = None
            for attempt in range(tries):
                if attempt:
                    self.stats.retries += 1
                with self._cv:
                    self._pending_seq = seq
                    self._reply = None
                    self._untrusted_seen = self.stats.untrusted_nacks
                self.write_raw(frame)
                self.stats.tx_frames += 1
                rep = self._wait_reply(tmo)
                if rep is not None:
                    break
            with self._cv:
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
                                  f"on {self.port}, {tries} attempt(s){extra}")
            if attempt:
                self.stats.retried_requests += 1
            return rep

    def board_time(self) -> float | None:
        """The board's clock, s (None without ``board_clock``)."""
        return None if self.board_clock is None else float(self.board_clock())

    def _wait_reply(self, tmo: float) -> Reply | None:
        """The reply to the pending request, or None when the timeout passed on
        both clocks or an untrusted-header NACK says the frame was damaged."""
        t0 = time.monotonic()
        b0 = self.board_time()
        with self._cv:
            while self._reply is None:
                if self._error is not None or self._closed:
                    break
                if self.stats.untrusted_nacks != self._untrusted_seen:
                    break  # the board got a damaged frame: most likely this one
                now = time.monotonic()
                left = t0 + tmo - now
                if left <= 0:
                    if (b0 is None or self.board_time() - b0 >= tmo  # type: ignore[operator]
                            or now - t0 >= max(BOARD_WAIT_FACTOR * tmo, BOARD_WAIT_MIN_S)):
                        break
                    left = 0.01  # the board is behind the wall clock: give it its time
                self._cv.wait(left)
            rep, self._reply = self._reply, None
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
