"""Rig client: the board's commands as Python calls.

>>> with Rig("/dev/ttyACM0") as rig:          # or the pty of the simulated board
...     rig.set_mode("rig"); rig.set_speed_rpm(55); rig.set_force(7.5)
...     tel = rig.stream(1000, duration_s=5)   # numpy arrays, units, lost-frame counts
...     rig.stop()

Firmware NACKs raise :class:`FirmwareError` (code name, field, allowed range);
a board speaking another protocol version raises :class:`ProtocolVersionError`
at connect. Leaving the ``with`` block stops the motor (FW_CMD_STOP), stops
streaming and closes the port.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import protocol as P
from .link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, Link, LinkError, LinkTimeout, Reply
from .stream_counts import StreamGaps, unwrap_u32

L = P.lib

#: Units of the fw_telemetry fields (protocol.h states them in comments only;
#: the import fails if the struct gains or loses a field without this table).
TELEMETRY_UNITS: dict[str, str] = {
    "step": "control steps",
    "t_us": "us",
    "count_motor": "encoder counts (x4)",
    "count_rotor": "encoder counts (x4)",
    "w_motor": "rad/s",
    "w_rotor": "rad/s",
    "force": "N",
    "duty": "q15 (32767 = 1)",
    "servo_us": "us",
    "flags": "fw_flag bits",
}
#: Units of the fw_hil_telemetry fields (HIL image).
HIL_TELEMETRY_UNITS: dict[str, str] = {
    "step": "model steps",
    "t_us": "us",
    "count_top": "encoder counts (x4, CPR_MOTOR)",
    "count_bit": "encoder counts (x4, CPR_ROTOR)",
    "force": "N",
    "u": "duty -1..1 (rig) or rad/s (strings)",
    "normal": "N",
    "input_step": "model steps",
    "step_cycles": "CPU cycles",
    "flags": "fw_flag bits",
    "slip_dir": "-1, 0, +1",
    "stuck": "0/1",
    "x_off": "index into x",
    "x_count": "values",
    "x": "ss_model.h state units",
}
UNITS_OF: dict[str, dict[str, str]] = {"fw_telemetry": TELEMETRY_UNITS,
                                       "fw_hil_telemetry": HIL_TELEMETRY_UNITS}
for _ctype, _units in UNITS_OF.items():
    if list(_units) != P.fields(_ctype):  # pragma: no cover - header changed
        raise ImportError(f"rig units table does not match {_ctype} in protocol.h: "
                          f"{P.fields(_ctype)}")

Q15 = 32767


_BUSY = "not while the motor or a loop runs (HIL: while the model steps); stop first"
#: why the board answers FW_E_STATE to a command (firmware/README.md, protocol rules)
_STATE_HINTS: dict[int, str] = {
    L.FW_CMD_SET_DUTY: "needs mode rig and no over-speed trip (STOP clears it)",
    L.FW_CMD_SET_SPEED: "needs mode rig and no over-speed trip (STOP clears it)",
    L.FW_CMD_SET_FORCE: "needs mode rig and no over-speed trip (STOP clears it)",
    L.FW_CMD_SET_PARAM: _BUSY, L.FW_CMD_SET_PARAMS: _BUSY, L.FW_CMD_SAVE_PARAMS: _BUSY,
    L.FW_CMD_CAL_TARE: _BUSY,
    L.FW_CMD_CAL_GAIN: _BUSY + "; or no load seen above the tare",
}


class FirmwareError(RuntimeError):
    """The board refused a command (FW_MSG_NACK)."""

    def __init__(self, cmd: int, error: int, field: int = 0, lo: float = 0.0,
                 hi: float = 0.0) -> None:
        self.cmd = int(cmd)
        self.cmd_name = P.name_of(P.CMD_NAME, cmd, "command")
        self.error = int(error)
        self.code = P.name_of(P.ERROR_NAME, error, "fw_error")   #: e.g. "FW_E_RANGE"
        self.field = int(field)
        self.field_name: str | None = None
        if (self.cmd in (L.FW_CMD_GET_PARAM, L.FW_CMD_SET_PARAM, L.FW_CMD_SET_PARAMS)
                and field in P.PARAM_BY_ID):
            self.field_name = P.PARAM_BY_ID[field].name
        self.lo, self.hi = float(lo), float(hi)
        what = f"field {self.field}" + (f" ({self.field_name})" if self.field_name else "")
        msg = f"{self.cmd_name} rejected by the board: {self.code}, {what}"
        if self.error == L.FW_E_RANGE:
            msg += f", allowed {self.lo:g} .. {self.hi:g}"
        elif self.error == L.FW_E_LIMIT:
            msg += (f", allowed {self.lo:g} .. {self.hi:g} now: a running set-point needs it "
                    f"(lower the set-point first)")
        elif self.error == L.FW_E_STATE:
            hint = _STATE_HINTS.get(self.cmd)
            if hint:
                msg += f": {hint}"
        super().__init__(msg)

    @classmethod
    def from_reply(cls, rep: Reply) -> "FirmwareError":
        try:
            n = P.unpack("fw_nack", rep.payload)
        except P.FrameError:
            return cls(rep.cmd, 0)
        return cls(n["cmd"], n["error"], n["field"], n["lo"], n["hi"])


class ProtocolVersionError(RuntimeError):
    """The board speaks another protocol version than this host package."""


class ProtocolError(RuntimeError):
    """A reply that does not fit the command (wrong id or length)."""


def _scalar(ctype: str, data: bytes) -> Any:
    """One C scalar from its little-endian bytes, via ffi (no hand-written format)."""
    n = P.ffi.sizeof(ctype)
    if len(data) != n:
        raise ProtocolError(f"reply of {len(data)} bytes, expected one {ctype} ({n} bytes)")
    p = P.ffi.new(f"{ctype} *")
    P.ffi.memmove(p, data, n)
    return p[0]


def _scalar_bytes(ctype: str, value: Any) -> bytes:
    p = P.ffi.new(f"{ctype} *", value)
    return bytes(P.ffi.buffer(p))


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r} is not a finite number")
    return v


def mode_value(mode: int | str) -> int:
    if isinstance(mode, str):
        key = mode.strip().upper()
        for cand in (key, "FW_MODE_" + key):
            if cand in P.MODE:
                return P.MODE[cand]
        allowed = ", ".join(n[8:].lower() for n, _ in sorted(P.MODE.items(), key=lambda kv: kv[1]))
        raise ValueError(f"mode {mode!r} is not one of: {allowed}")
    return int(mode)


@dataclass
class Telemetry:
    """Telemetry of one stream: ``data`` is a structured array (fw_telemetry fields),
    ``t`` the board time in seconds (t_us unwrapped, from the first frame)."""

    data: np.ndarray
    rate_hz: int
    lost: dict[str, int] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=lambda: dict(TELEMETRY_UNITS))

    @property
    def t(self) -> np.ndarray:
        return unwrap_u32(self.data["t_us"]) * 1e-6

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.t if name == "t" else self.data[name]

    def as_dict(self) -> dict[str, np.ndarray]:
        d = {"t": self.t}
        d.update({n: self.data[n].copy() for n in self.data.dtype.names})
        return d


class BoardResetError(RuntimeError):
    """The board restarted while the host was using it (its uptime went back)."""


class Rig:
    """Client of one board. ``Rig(port)`` opens and connects (version check)."""

    def __init__(self, port: str | Any, *, timeout: float = DEFAULT_TIMEOUT_S,
                 boot_timeout: float = 3.0, connect: bool = True, link: Link | None = None,
                 retries: int = DEFAULT_RETRIES,
                 board_clock: Callable[[], float] | None = None) -> None:
        self.link = link if link is not None else Link(port, timeout=timeout, retries=retries,
                                                       board_clock=board_clock)
        self.port = self.link.port
        self.info: dict[str, Any] = {}
        self._uptime_ms: int | None = None
        self._stream_rate = 0
        self._stream_t0_stats: dict[str, int] = {}
        if connect:
            try:
                self.connect(boot_timeout)
            except BaseException:
                self.link.close()
                raise

    # ---- plumbing ----------------------------------------------------------------

    def command(self, cmd: int, payload: bytes = b"", timeout: float | None = None,
                retries: int | None = None) -> bytes:
        """Send a command, return the ACK's reply payload; NACK -> FirmwareError."""
        rep = self.link.request(cmd, payload, timeout, retries)
        if not rep.ok:
            raise FirmwareError.from_reply(rep)
        if rep.cmd != cmd:
            raise ProtocolError(f"ACK for {P.name_of(P.CMD_NAME, rep.cmd, 'command')} in reply "
                                f"to {P.name_of(P.CMD_NAME, cmd, 'command')}")
        return rep.payload

    def connect(self, boot_timeout: float = 3.0) -> dict[str, Any]:
        """Ping until the board answers (a real Uno resets when the port opens and
        its bootloader takes ~1-2 s), then check the protocol version."""
        deadline = time.monotonic() + boot_timeout
        while True:
            try:
                self.ping(timeout=min(0.3, self.link.timeout), retries=0)
                break
            except LinkTimeout:
                if time.monotonic() >= deadline:
                    raise LinkTimeout(f"no answer from a board on {self.port} within "
                                      f"{boot_timeout:g} s") from None
        v = self.version()
        if v["protocol"] != P.PROTOCOL_VERSION:
            raise ProtocolVersionError(
                f"the board on {self.port} speaks protocol version {v['protocol']} (firmware "
                f"{v['fw_major']}.{v['fw_minor']}, build {v['build_id']:08x}); this host "
                f"package speaks version {P.PROTOCOL_VERSION}: flash a matching firmware "
                f"(stickslip flash) or install a matching host package")
        if v["n_params"] != len(P.PARAMS):
            raise ProtocolVersionError(
                f"the board has {v['n_params']} parameters, protocol.h {len(P.PARAMS)}")
        self.info = v
        return v

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc: Any) -> None:
        try:
            if self.link.alive:
                if self._stream_rate:
                    self.stop_stream()
                self.stop()
        except (LinkError, FirmwareError, ProtocolError):
            pass
        finally:
            self.close()

    # ---- commands -------------------------------------------------------------------

    def ping(self, timeout: float | None = None, retries: int | None = None) -> float:
        """Round-trip time, seconds."""
        t0 = time.monotonic()
        self.command(L.FW_CMD_PING, timeout=timeout, retries=retries)
        return time.monotonic() - t0

    def version(self) -> dict[str, Any]:
        v = P.unpack("fw_version", self.command(L.FW_CMD_VERSION))
        v["mode_name"] = P.name_of(P.MODE_NAME, v["mode"], "fw_mode")
        v["reset_names"] = P.flag_names(v["reset_cause"], P.RESET)
        return v

    def status(self) -> dict[str, Any]:
        """fw_status with names; :class:`BoardResetError` when the board's uptime
        went back since the last call (it restarted: motor and loops are off)."""
        s = P.unpack("fw_status", self.command(L.FW_CMD_STATUS))
        s["flag_names"] = P.flag_names(s["flags"])
        s["mode_name"] = P.name_of(P.MODE_NAME, s["mode"], "fw_mode")
        s["reset_names"] = P.flag_names(s["reset_cause"], P.RESET)
        prev, self._uptime_ms = self._uptime_ms, int(s["uptime_ms"])
        if prev is not None and 0 < (prev - self._uptime_ms) % (1 << 32) < (1 << 31):
            raise BoardResetError(
                f"the board on {self.port} restarted (uptime {prev / 1000:.3f} s, now "
                f"{self._uptime_ms / 1000:.3f} s; reset cause "
                f"{', '.join(s['reset_names']) or 'unknown'}): its motor and loops are off")
        return s

    def set_mode(self, mode: int | str) -> int:
        m = mode_value(mode)
        return int(_scalar("uint8_t", self.command(L.FW_CMD_SET_MODE, _scalar_bytes("uint8_t", m))))

    def set_duty(self, duty: float) -> float:
        """Open-loop duty, -1..1 (sent as q15); returns the applied duty."""
        d = _finite("duty", duty)
        if not -1.0 <= d <= 1.0:
            raise ValueError(f"duty = {duty!r} is out of range [-1, 1]")
        q = int(round(d * Q15))
        got = _scalar("int16_t", self.command(L.FW_CMD_SET_DUTY, _scalar_bytes("int16_t", q)))
        return got / Q15

    def set_speed_rpm(self, rpm: float) -> float:
        v = _finite("speed_rpm", rpm)
        return float(_scalar("float", self.command(L.FW_CMD_SET_SPEED, _scalar_bytes("float", v))))

    def set_force(self, force_n: float) -> float:
        v = _finite("force_n", force_n)
        return float(_scalar("float", self.command(L.FW_CMD_SET_FORCE, _scalar_bytes("float", v))))

    def stop(self) -> None:
        """Motor off, brake released, set-points cleared."""
        self.command(L.FW_CMD_STOP)

    def tare(self) -> float:
        """Zero the force sensor; returns the new offset, ADC counts."""
        return float(_scalar("float", self.command(L.FW_CMD_CAL_TARE)))

    def calibrate(self, known_load_n: float) -> float:
        """Gain from a known load now on the sensor; returns N/count."""
        v = _finite("known_load_n", known_load_n)
        return float(_scalar("float", self.command(L.FW_CMD_CAL_GAIN, _scalar_bytes("float", v))))

    # ---- parameters -------------------------------------------------------------------

    def get_param(self, name: str | int) -> float:
        info = P.param(name)
        r = P.unpack("fw_param_value",
                     self.command(L.FW_CMD_GET_PARAM, _scalar_bytes("uint8_t", info.id)))
        return P._f32(r["value"])

    def set_param(self, name: str | int, value: float, *, check: bool = True) -> float:
        """Set one parameter; returns the applied value. ``check`` tests the range
        of protocol.h first (ValueError); the board checks it anyway (FirmwareError)."""
        info = P.param(name)
        if check:
            info.check(value)
        r = P.unpack("fw_param_value", self.command(
            L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=info.id, value=float(value))))
        return P._f32(r["value"])

    def set_params(self, values: dict[str | int, float], *, check: bool = True) -> dict[str, float]:
        """Set several parameters at once: the board applies all of them or none
        (FirmwareError naming the first one it refused). Returns the values read back."""
        if not values:
            return {}
        infos = [(P.param(k), v) for k, v in values.items()]
        if check:
            for info, v in infos:
                info.check(v)
        payload = b"".join(P.pack("fw_param_value", id=info.id, value=float(v)) for info, v in infos)
        n = _scalar("uint8_t", self.command(L.FW_CMD_SET_PARAMS, payload))
        if n != len(infos):
            raise ProtocolError(f"SET_PARAMS applied {n} of {len(infos)} parameters")
        return {info.name: self.get_param(info.id) for info, _ in infos}

    def params(self) -> dict[str, float]:
        """Every parameter, read from the board."""
        return {p.name: self.get_param(p.id) for p in P.PARAMS}

    def save_params(self) -> None:
        """Write parameters and calibration to the board's EEPROM."""
        self.command(L.FW_CMD_SAVE_PARAMS, timeout=max(2.0, self.link.timeout))

    # ---- streaming ------------------------------------------------------------------

    def start_stream(self, rate_hz: int) -> dict[str, Any]:
        if not isinstance(rate_hz, (int, np.integer)) or isinstance(rate_hz, bool):
            raise ValueError(f"rate_hz = {rate_hz!r} must be an integer")
        self.link.reset_telemetry()
        self._stream_t0_stats = {"lost": self.link.stats.telemetry_lost,
                                 "overflow": self.link.stats.telemetry_overflow}
        r = P.unpack("fw_stream", self.command(L.FW_CMD_STREAM,
                                               P.pack("fw_stream", on=1, rate_hz=int(rate_hz))))
        self._stream_rate = int(r["rate_hz"])
        return r

    def stop_stream(self) -> None:
        self.command(L.FW_CMD_STREAM, P.pack("fw_stream", on=0, rate_hz=0))
        self._stream_rate = 0

    @property
    def telemetry_type(self) -> str:
        """Payload struct of this board's telemetry: fw_hil_telemetry from an HIL image."""
        return "fw_hil_telemetry" if self.info.get("image") == L.FW_IMAGE_HIL else "fw_telemetry"

    def read_stream(self) -> np.ndarray:
        """Telemetry frames received since the last call (structured array of
        :attr:`telemetry_type`); frames of another type or size count as bad replies."""
        ctype = self.telemetry_type
        size = P.sizeof(ctype)
        pk = self.link.take_telemetry()
        good = [p.payload for _, p in pk
                if P.TELEMETRY_TYPES[p.id] == ctype and len(p.payload) == size]
        if len(good) != len(pk):
            self.link.stats.bad_replies += len(pk) - len(good)
        return P.telemetry_array(good, ctype)

    def stream_losses(self, data: StreamGaps | np.ndarray | dict[str, np.ndarray]
                      ) -> dict[str, int]:
        """Lost frames of the current/last stream: seq gaps counted by the link,
        step-counter gaps in ``data`` (the frames, or a :class:`StreamGaps` fed
        with them), host-queue overflows, frames the board flagged FW_F_TX_DROP."""
        gaps = data if isinstance(data, StreamGaps) else StreamGaps()
        if not isinstance(data, StreamGaps):
            gaps.add(data)
        st = self.link.stats
        out = {"seq_lost": st.telemetry_lost - self._stream_t0_stats.get("lost", 0),
               "host_overflow": st.telemetry_overflow - self._stream_t0_stats.get("overflow", 0)}
        out.update(gaps.result())
        out["tx_drop_flagged"] = gaps.tx_drop_flagged
        out["lost"] = max(out["seq_lost"], out["step_lost"]) + out["host_overflow"]
        out["frames"] = gaps.frames
        return out

    def stream(self, rate_hz: int, duration_s: float | None = None, *,
               n_frames: int | None = None, keepalive_s: float = 0.1, timeout_s: float = 60.0,
               on_chunk: Callable[[np.ndarray], None] | None = None) -> Telemetry:
        """Stream and return every frame received, until ``duration_s`` seconds of
        the host clock have passed or ``n_frames`` frames have arrived (the first
        of the two given; ``timeout_s`` bounds the wait for frames).

        The host pings every ``keepalive_s`` so the board's host-silence timeout
        does not trip. Losses are counted (``Telemetry.lost``), never filled in.
        """
        if duration_s is None and n_frames is None:
            raise ValueError("give duration_s or n_frames")
        applied = self.start_stream(rate_hz)
        chunks: list[np.ndarray] = []
        gaps = StreamGaps()
        got = 0

        def take() -> None:
            nonlocal got
            c = self.read_stream()
            if len(c):
                chunks.append(c)
                gaps.add(c)
                got += len(c)
                if on_chunk:
                    on_chunk(c)

        try:
            t0 = time.monotonic()
            t_end = t0 + (float(duration_s) if duration_s is not None else float(timeout_s))
            while True:
                now = time.monotonic()
                if now >= t_end or (n_frames is not None and got >= n_frames):
                    break
                time.sleep(min(keepalive_s, t_end - now, 0.02 if n_frames else keepalive_s))
                self.ping()
                take()
        finally:
            if self.link.alive:
                self.stop_stream()
        take()
        data = (np.concatenate(chunks) if chunks
                else np.zeros(0, P.numpy_dtype(self.telemetry_type)))
        if n_frames is not None and duration_s is None and len(data) < n_frames:
            raise LinkTimeout(f"{len(data)} of {n_frames} telemetry frames within {timeout_s:g} s")
        return Telemetry(data, int(applied["rate_hz"]), self.stream_losses(gaps),
                         dict(UNITS_OF[self.telemetry_type]))
