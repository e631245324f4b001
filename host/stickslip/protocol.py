"""The wire format of the board link: codec only (no I/O).

Everything about the format is read from ``firmware/protocol.h`` through the
cffi module ``stickslip._proto`` (see ``_build_proto.py``): ids, error codes,
flags, limits, the packed payload structs and the parameter table
(:data:`PARAMS`: id, name, unit, default, min, max). This module adds the
algorithms the header describes in words:

* :func:`crc16` -- CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
  no final xor), over id, seq and payload;
* :func:`cobs_encode` / :func:`cobs_decode` -- Consistent Overhead Byte Stuffing;
* :func:`build_packet` / :func:`parse_packet` -- ``id | seq | payload | crc16 LE``;
* :func:`encode_frame` -- 0x00 + COBS(packet) + 0x00;
* :class:`FrameSplitter` -- incremental: bytes in, :class:`Packet` out, counting
  bad frames and CRC errors;
* :func:`pack` / :func:`unpack` -- payload structs by C type name;
  :data:`TELEMETRY_DTYPE` -- numpy dtype of ``fw_telemetry`` built from the
  cffi field offsets, for decoding many frames at once.
"""

from __future__ import annotations

import binascii
import math
import os
import sys
import warnings
from dataclasses import dataclass
from typing import Any, Iterable, NamedTuple

import numpy as np

try:
    from ._proto import ffi, lib
except ImportError as exc:  # pragma: no cover - build missing
    raise ImportError(
        f"the compiled wire format stickslip._proto is missing ({exc}); build it with "
        "`pip install --no-build-isolation -e host` from the repository root "
        "(or `python host/stickslip/_build_proto.py`)."
    ) from exc

if sys.byteorder != "little":  # pragma: no cover - all supported hosts are
    raise ImportError("stickslip.protocol assumes a little-endian host (the wire is little-endian)")


def build_is_current() -> bool | None:
    """True if stickslip._proto was built from the firmware/protocol.h now in the
    tree, None when the header is not there (an installed wheel)."""
    from . import _build_proto

    if not os.path.isfile(_build_proto.HEADER):
        return None
    return ffi.string(lib.fw_host_header_hash()).decode() == _build_proto.header_hash()


def _check_current() -> None:
    if build_is_current() is False:
        warnings.warn(
            "stickslip._proto was built from an older firmware/protocol.h; rebuild with "
            "`pip install --no-build-isolation -e host`",
            RuntimeWarning,
            stacklevel=3,
        )


_check_current()


def _enum(ctype: str) -> dict[str, int]:
    return dict(ffi.typeof(ctype).relements)


LIMITS = _enum("enum fw_limits")
CMD = _enum("enum fw_cmd")          #: "FW_CMD_PING" -> 1, ...
MSG = _enum("enum fw_msg")          #: "FW_MSG_ACK" -> 0x80, ...
ERROR = _enum("enum fw_error")      #: "FW_E_RANGE" -> 3, ...
MODE = _enum("enum fw_mode")        #: "FW_MODE_RIG" -> 1, ...
FLAG = _enum("enum fw_flag")        #: "FW_F_STREAMING" -> 1, ...
RESET = _enum("enum fw_reset")

PROTOCOL_VERSION: int = lib.FW_PROTOCOL_VERSION
MAX_PAYLOAD: int = lib.FW_MAX_PAYLOAD
MAX_PACKET: int = lib.FW_MAX_PACKET
MAX_FRAME: int = lib.FW_MAX_FRAME
BAUD: int = lib.FW_KBAUD * 1000

CMD_NAME = {v: k for k, v in CMD.items()}
MSG_NAME = {v: k for k, v in MSG.items()}
ERROR_NAME = {v: k for k, v in ERROR.items()}
MODE_NAME = {v: k for k, v in MODE.items()}


def name_of(table: dict[int, str], value: int, what: str) -> str:
    return table.get(int(value), f"{what}({int(value)})")


def flag_names(bits: int, table: dict[str, int] = FLAG) -> list[str]:
    """Names of the bits set in ``bits`` (fw_flag or fw_reset)."""
    return [n for n, v in sorted(table.items(), key=lambda kv: kv[1]) if bits & v]


# ---- parameters (FW_PARAM_LIST) ------------------------------------------------


@dataclass(frozen=True)
class ParamInfo:
    id: int
    name: str     #: e.g. "SPEED_KP" (the X-macro name, without FW_P_)
    unit: str
    default: float
    lo: float
    hi: float
    idle_only: bool = False  #: FW_PW_IDLE: the board refuses a change while anything runs

    def check(self, value: float) -> None:
        """ValueError naming the parameter, the value and the allowed range."""
        v = float(value)
        if not (math.isfinite(v) and self.lo <= np.float32(v) <= self.hi):
            raise ValueError(
                f"parameter {self.name} = {value!r} is out of range "
                f"[{self.lo:g}, {self.hi:g}] {self.unit}"
            )


def _f32(v: float) -> float:
    """The shortest decimal that reads back as the same float32 (0.004f -> 0.004)."""
    return float(str(np.float32(v)))


def _load_params() -> tuple[ParamInfo, ...]:
    table = lib.fw_host_param_table()
    out = []
    for i in range(lib.fw_host_param_table_len()):
        r = table[i]
        out.append(ParamInfo(int(r.id), ffi.string(r.name).decode(), ffi.string(r.unit).decode(),
                             _f32(getattr(r, "def")), _f32(r.lo), _f32(r.hi),
                             int(r.when) == lib.FW_PW_IDLE))
    return tuple(out)


PARAMS: tuple[ParamInfo, ...] = _load_params()
PARAM_BY_NAME: dict[str, ParamInfo] = {p.name: p for p in PARAMS}
PARAM_BY_ID: dict[int, ParamInfo] = {p.id: p for p in PARAMS}


def param(name_or_id: str | int) -> ParamInfo:
    """The parameter by id or (case-insensitive) name, with or without ``FW_P_``."""
    if isinstance(name_or_id, str):
        key = name_or_id.strip().upper()
        key = key[5:] if key.startswith("FW_P_") else key
        try:
            return PARAM_BY_NAME[key]
        except KeyError:
            raise KeyError(f"unknown parameter {name_or_id!r}; one of: "
                           f"{', '.join(PARAM_BY_NAME)}") from None
    try:
        return PARAM_BY_ID[int(name_or_id)]
    except KeyError:
        raise KeyError(f"unknown parameter id {name_or_id!r}") from None


# ---- CRC and COBS ----------------------------------------------------------------


def _crc_table() -> list[int]:
    t = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t.append(c & 0xFFFF)
    return t


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``crc16(b"123456789") == 0x29B1``).

    binascii.crc_hqx is this CRC (poly 0x1021, MSB first, no final xor) with the
    init as its argument; :func:`crc16_table` is the same in Python (tests).
    """
    return binascii.crc_hqx(data, crc)


def crc16_table(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """Table-driven CRC-16/CCITT-FALSE in Python (reference of :func:`crc16`)."""
    t = _CRC_TABLE
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ t[(crc >> 8) ^ b]
    return crc


class FrameError(ValueError):
    """A frame that is not valid COBS or whose packet is too short/long."""


class CrcError(ValueError):
    """A packet whose CRC does not match."""


def cobs_encode(data: bytes | bytearray) -> bytes:
    """COBS encoding of ``data`` (no 0x00 in the output; delimiter not added).

    Canonical form: a run of 254 non-zero bytes is a 0xFF block, and no empty
    block follows one that ends the data.
    """
    data = bytes(data)
    out = bytearray()
    i, n = 0, len(data)
    while True:
        j = data.find(0, i, i + 254)
        if j >= 0:
            out.append(j - i + 1)
            out += data[i:j]
            i = j + 1
            if i == n:  # the data ends with a zero: a last, empty block
                out.append(1)
                break
            continue
        end = min(i + 254, n)
        out.append(end - i + 1)
        out += data[i:end]
        full = end - i == 254
        i = end
        if not full or i >= n:
            break
    return bytes(out)


def cobs_decode(frame: bytes | bytearray) -> bytes:
    """Inverse of :func:`cobs_encode` (frame without its delimiter).

    Raises :class:`FrameError` on a zero byte or a block that runs past the end.
    """
    frame = bytes(frame)
    if not frame:
        raise FrameError("empty COBS frame")
    if 0 in frame:
        raise FrameError("zero byte inside a COBS frame")
    out = bytearray()
    i, n = 0, len(frame)
    while i < n:
        code = frame[i]
        end = i + code
        if end > n:
            raise FrameError(f"COBS block of {code - 1} bytes runs past the end of the frame")
        out += frame[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# ---- packets -----------------------------------------------------------------------


class Packet(NamedTuple):
    id: int
    seq: int
    payload: bytes


def build_packet(pid: int, seq: int, payload: bytes = b"") -> bytes:
    """``id | seq | payload | crc16 LE`` (not COBS-encoded)."""
    if not 0 <= pid <= 255 or not 0 <= seq <= 255:
        raise ValueError(f"id {pid} and seq {seq} must be 0..255")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes, at most {MAX_PAYLOAD} (FW_MAX_PAYLOAD)")
    body = bytes((pid, seq)) + bytes(payload)
    return body + crc16(body).to_bytes(2, "little")


def parse_packet(raw: bytes) -> Packet:
    """Check length and CRC of a decoded packet; :class:`FrameError`, :class:`CrcError`."""
    if len(raw) < 4:
        raise FrameError(f"packet of {len(raw)} bytes, at least 4 (id, seq, crc16)")
    if len(raw) > MAX_PACKET:
        raise FrameError(f"packet of {len(raw)} bytes, at most {MAX_PACKET} (FW_MAX_PACKET)")
    body, crc = raw[:-2], int.from_bytes(raw[-2:], "little")
    got = crc16(body)
    if got != crc:
        raise CrcError(f"CRC 0x{crc:04X} in the packet, 0x{got:04X} computed")
    return Packet(body[0], body[1], bytes(body[2:]))


def encode_frame(pid: int, seq: int, payload: bytes = b"") -> bytes:
    """The bytes to put on the wire: 0x00 + COBS(packet) + 0x00 (the leading
    delimiter ends a frame that a lost byte left unfinished)."""
    return b"\x00" + cobs_encode(build_packet(pid, seq, payload)) + b"\x00"


def decode_frame(frame: bytes) -> Packet:
    """One frame (with or without its delimiters) back to a :class:`Packet`."""
    return parse_packet(cobs_decode(frame.strip(b"\x00")))


class FrameSplitter:
    """Incremental decoder: :meth:`feed` bytes as they arrive, get whole packets.

    Frames end at 0x00 (and start after one). Counters (never reset by
    themselves): ``frames`` good packets, ``bad_frames`` COBS errors or bad
    lengths (a frame longer than FW_MAX_FRAME is discarded up to the next delimiter),
    ``crc_errors``, ``bytes_in``. Empty frames (0x00 0x00) are idle fill and are
    not counted.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overlong = False
        self.frames = 0
        self.bad_frames = 0
        self.crc_errors = 0
        self.bytes_in = 0

    def feed(self, data: bytes | bytearray) -> list[Packet]:
        self.bytes_in += len(data)
        out: list[Packet] = []
        start = 0
        data = bytes(data)
        while True:
            z = data.find(0, start)
            if z < 0:
                self._append(data[start:])
                break
            self._append(data[start:z])
            start = z + 1
            if self._overlong:
                self.bad_frames += 1
            elif self._buf:
                try:
                    out.append(parse_packet(cobs_decode(self._buf)))
                    self.frames += 1
                except CrcError:
                    self.crc_errors += 1
                except FrameError:
                    self.bad_frames += 1
            self._buf.clear()
            self._overlong = False
        return out

    def _append(self, chunk: bytes) -> None:
        if self._overlong or not chunk:
            return
        self._buf += chunk
        if len(self._buf) > MAX_FRAME - 2:  # the delimiters are not in the buffer
            self._overlong = True
            self._buf.clear()

    @property
    def pending(self) -> int:
        """Bytes of an unfinished frame held."""
        return len(self._buf)

    def counters(self) -> dict[str, int]:
        return {"frames": self.frames, "bad_frames": self.bad_frames,
                "crc_errors": self.crc_errors, "bytes_in": self.bytes_in}


# ---- payload structs -------------------------------------------------------------


def sizeof(ctype: str) -> int:
    return ffi.sizeof(ctype)


def fields(ctype: str) -> list[str]:
    return [name for name, _ in ffi.typeof(ctype).fields]


def pack(ctype: str, values: dict[str, Any] | None = None, **kw: Any) -> bytes:
    """The packed bytes of C struct ``ctype`` with the given fields (others 0).

    Unknown fields raise KeyError; values that do not fit raise ValueError.
    """
    vals = dict(values or {}, **kw)
    p = ffi.new(f"{ctype} *")
    names = fields(ctype)
    for k, v in vals.items():
        if k not in names:
            raise KeyError(f"{ctype} has no field {k!r}; fields: {', '.join(names)}")
        try:
            setattr(p, k, v)
        except OverflowError as exc:
            raise ValueError(f"{ctype}.{k} = {v!r} does not fit its C type") from exc
    return bytes(ffi.buffer(p))


def unpack(ctype: str, data: bytes) -> dict[str, Any]:
    """C struct ``ctype`` from exactly sizeof(ctype) bytes, as a dict."""
    n = ffi.sizeof(ctype)
    if len(data) != n:
        raise FrameError(f"{ctype}: {len(data)} bytes, expected {n}")
    p = ffi.new(f"{ctype} *")
    ffi.memmove(p, data, n)
    return {name: list(getattr(p, name)) if f.type.kind == "array" else getattr(p, name)
            for name, f in ffi.typeof(ctype).fields}


_NP_TYPES = {
    "uint8_t": "<u1", "int8_t": "<i1", "uint16_t": "<u2", "int16_t": "<i2",
    "uint32_t": "<u4", "int32_t": "<i4", "uint64_t": "<u8", "int64_t": "<i8",
    "float": "<f4", "double": "<f8", "char": "S1",
}


def numpy_dtype(ctype: str) -> np.dtype:
    """numpy dtype of a packed payload struct, from cffi's field offsets."""
    t = ffi.typeof(ctype)
    names, formats, offsets = [], [], []
    for name, f in t.fields:
        names.append(name)
        if f.type.kind == "array":
            formats.append((_NP_TYPES[f.type.item.cname], f.type.length))
        else:
            formats.append(_NP_TYPES[f.type.cname])
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": ffi.sizeof(ctype)})


TELEMETRY_DTYPE = numpy_dtype("fw_telemetry")
TELEMETRY_SIZE = ffi.sizeof("fw_telemetry")
HIL_TELEMETRY_DTYPE = numpy_dtype("fw_hil_telemetry")

#: telemetry message id -> its payload struct
TELEMETRY_TYPES: dict[int, str] = {lib.FW_MSG_TELEMETRY: "fw_telemetry",
                                   lib.FW_MSG_HIL_TELEMETRY: "fw_hil_telemetry"}


def telemetry_array(payloads: Iterable[bytes], ctype: str = "fw_telemetry") -> np.ndarray:
    """Structured array (numpy_dtype(ctype)) of telemetry payloads.

    Every payload must be exactly sizeof(ctype) bytes (FrameError otherwise).
    """
    payloads = list(payloads)
    size = ffi.sizeof(ctype)
    for p in payloads:
        if len(p) != size:
            raise FrameError(f"{ctype} payload of {len(p)} bytes, expected {size}")
    return np.frombuffer(b"".join(payloads), dtype=numpy_dtype(ctype)).copy()


def nack_fields(payload: bytes) -> dict[str, Any]:
    return unpack("fw_nack", payload)
