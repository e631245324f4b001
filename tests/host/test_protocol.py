"""The codec: everything read from firmware/protocol.h; CRC and COBS vectors from
their specifications; round trips; corrupted frames are counted, never delivered."""

from __future__ import annotations

import random
import re
from pathlib import Path

import numpy as np
import pytest

from stickslip import _build_proto
from stickslip import protocol as P

HEADER = Path(_build_proto.HEADER)


def test_cdef_is_the_preprocessed_header() -> None:
    text = _build_proto.preprocessed_header()
    assert "#define" not in text and "#include" not in text
    assert "fw_telemetry" in text and "FW_PARAM_COUNT" in text


def test_build_is_current() -> None:
    assert P.build_is_current(), ("stickslip._proto is older than firmware/protocol.h: "
                                  "pip install --no-build-isolation -e host")


def test_packed_layout_matches_the_c_compiler() -> None:
    for t in ("fw_version", "fw_stream", "fw_param_value", "fw_nack", "fw_status",
              "fw_telemetry", "fw_hil_config", "fw_hil_run", "fw_hil_state", "fw_hil_telemetry"):
        assert P.sizeof(t) == P.lib.fw_host_sizeof_packed(t.encode()), t
    assert P.TELEMETRY_DTYPE.itemsize == P.TELEMETRY_SIZE
    assert list(P.TELEMETRY_DTYPE.names) == P.fields("fw_telemetry")


def test_limits_are_consistent() -> None:
    assert P.MAX_PACKET == P.MAX_PAYLOAD + 4
    # COBS adds one byte per 254 started, plus a delimiter before and after
    assert P.MAX_FRAME == P.MAX_PACKET + (P.MAX_PACKET + 253) // 254 + 2
    assert P.TELEMETRY_SIZE <= P.MAX_PAYLOAD
    assert P.sizeof("fw_status") + 1 <= P.MAX_PAYLOAD  # ACK: command id + reply
    assert P.BAUD == 1_000_000


def test_param_table_comes_from_the_header() -> None:
    assert len(P.PARAMS) == P.lib.FW_PARAM_COUNT
    enum = P._enum("enum fw_param")
    for p in P.PARAMS:
        assert enum["FW_P_" + p.name] == p.id
        assert p.lo <= p.default <= p.hi
    assert [p.id for p in P.PARAMS] == list(range(len(P.PARAMS)))
    # every X( row of the header is in the table (names only: the values are
    # compiled by C, not parsed here)
    rows = re.findall(r"X\((\w+),\s*(\d+),", HEADER.read_text())
    assert {(n, int(i)) for n, i in rows} == {(p.name, p.id) for p in P.PARAMS}
    kp = P.param("speed_kp")
    assert kp is P.param("FW_P_SPEED_KP") is P.param(kp.id)
    assert kp.unit == "duty/RPM"
    with pytest.raises(KeyError, match="unknown parameter"):
        P.param("NOPE")
    with pytest.raises(ValueError, match=r"SPEED_KP = 2 is out of range \[0, 1\]"):
        kp.check(2)
    with pytest.raises(ValueError):
        kp.check(float("nan"))


@pytest.mark.parametrize("data, crc", [
    (b"123456789", 0x29B1),       # the CRC-16/CCITT-FALSE check value
    (b"", 0xFFFF),                # init, no final xor
    (b"A", 0xB915),
    (bytes(range(256)) * 0, 0xFFFF),
])
def test_crc16_vectors(data: bytes, crc: int) -> None:
    assert P.crc16(data) == crc


def test_crc16_bitwise_reference() -> None:
    def slow(data: bytes) -> int:
        c = 0xFFFF
        for b in data:
            c ^= b << 8
            for _ in range(8):
                c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
        return c

    rng = random.Random(3)
    for _ in range(200):
        d = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 120)))
        assert P.crc16(d) == slow(d) == P.crc16_table(d)
    # incremental
    assert P.crc16(b"56789", P.crc16(b"1234")) == 0x29B1


# Examples of the COBS paper / common reference table.
COBS_VECTORS = [
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
]


@pytest.mark.parametrize("raw, enc", COBS_VECTORS)
def test_cobs_vectors(raw: bytes, enc: bytes) -> None:
    assert P.cobs_encode(raw) == enc
    assert P.cobs_decode(enc) == raw


def test_cobs_round_trip_random() -> None:
    rng = random.Random(7)
    for _ in range(3000):
        n = rng.randrange(0, 700)
        d = bytes(rng.choice((0, 0, 1, 255, rng.randrange(256))) for _ in range(n))
        e = P.cobs_encode(d)
        assert 0 not in e
        assert len(e) <= n + 1 + n // 254
        assert P.cobs_decode(e) == d


def test_cobs_decode_rejects_bad_frames() -> None:
    for bad in (b"", b"\x05\x11\x22", b"\x02\x00", b"\x03\x11"):
        with pytest.raises(P.FrameError):
            P.cobs_decode(bad)


def test_packet_round_trip_random() -> None:
    rng = random.Random(11)
    for _ in range(2000):
        pid, seq = rng.randrange(256), rng.randrange(256)
        pl = bytes(rng.randrange(256) for _ in range(rng.randrange(0, P.MAX_PAYLOAD + 1)))
        f = P.encode_frame(pid, seq, pl)
        assert f[0] == 0 and f[-1] == 0 and f.count(0) == 2 and len(f) <= P.MAX_FRAME
        assert P.decode_frame(f) == (pid, seq, pl)


def test_packet_layout() -> None:
    pkt = P.build_packet(0x01, 0x2A, b"")
    assert pkt[:2] == b"\x01\x2a"
    assert int.from_bytes(pkt[2:], "little") == P.crc16(b"\x01\x2a")
    with pytest.raises(ValueError, match="at most 96"):
        P.build_packet(1, 1, bytes(P.MAX_PAYLOAD + 1))
    with pytest.raises(ValueError):
        P.build_packet(256, 0)


def test_every_single_bit_flip_is_caught() -> None:
    """A flipped bit in a frame never yields a different valid packet."""
    pl = P.pack("fw_telemetry", step=123456, t_us=99, w_motor=5.5, force=7.25, flags=3)
    frame = P.encode_frame(P.lib.FW_MSG_TELEMETRY, 200, pl)
    good = P.decode_frame(frame)
    assert good.payload == pl
    for i in range(len(frame) - 1):
        for b in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << b
            sp = P.FrameSplitter()
            out = sp.feed(bytes(bad))
            assert out == []
            assert sp.bad_frames + sp.crc_errors >= 1 or sp.pending > 0


def test_a_frame_broken_by_a_lost_byte_never_takes_the_next_one_with_it() -> None:
    """Any one byte of a frame lost on the wire (its delimiters included) costs
    that frame alone: the next one still arrives."""
    a = P.encode_frame(P.lib.FW_CMD_SET_FORCE, 7, b"\x00\x00\xa0\x41")
    b = P.encode_frame(P.lib.FW_CMD_PING, 8)
    for i in range(len(a)):
        sp = P.FrameSplitter()
        got = sp.feed(a[:i] + a[i + 1:] + b)
        assert got[-1] == (P.lib.FW_CMD_PING, 8, b""), i
        assert all(p != (P.lib.FW_CMD_SET_FORCE, 7, b"\x00\x00\xa0\x41") for p in got) or \
            i in (0, len(a) - 1)  # only a lost delimiter leaves the frame whole


def test_splitter_incremental_and_counters() -> None:
    rng = random.Random(5)
    pkts = [(rng.randrange(256), i % 256, bytes(rng.randrange(256) for _ in range(rng.randrange(40))))
            for i in range(300)]
    stream = b"".join(P.encode_frame(*p) for p in pkts)
    sp = P.FrameSplitter()
    got = []
    i = 0
    while i < len(stream):  # random chunking, down to single bytes
        n = rng.randrange(1, 50)
        got += sp.feed(stream[i:i + n])
        i += n
    assert [tuple(g) for g in got] == pkts
    assert sp.frames == 300 and sp.bad_frames == 0 and sp.crc_errors == 0 and sp.pending == 0


def test_splitter_counts_corruption_and_resyncs() -> None:
    good = P.encode_frame(0x80, 1, b"\x01")
    crc_bad = bytearray(P.encode_frame(0x80, 2, b"\x01\x02\x03"))
    crc_bad[3] ^= 0x40  # a payload byte: valid COBS, wrong CRC
    too_long = bytes([0xFF] * 300) + b"\x00"
    short = P.cobs_encode(b"\x80\x01\x02") + b"\x00"   # 3 bytes: below id+seq+crc
    garbage = b"\x09\x01\x02\x00"                         # block runs past the end
    sp = P.FrameSplitter()
    out = sp.feed(b"\x00\x00" + good + bytes(crc_bad) + too_long + short + garbage + good)
    assert [p.seq for p in out] == [1, 1]
    assert sp.crc_errors == 1
    assert sp.bad_frames == 3
    assert sp.frames == 2


def test_pack_unpack() -> None:
    b = P.pack("fw_nack", cmd=5, error=P.ERROR["FW_E_RANGE"], field=0, lo=-300.0, hi=300.0)
    assert len(b) == 11 and b[:3] == bytes([5, 3, 0])
    assert np.frombuffer(b[3:], "<f4").tolist() == [-300.0, 300.0]
    d = P.unpack("fw_nack", b)
    assert d == {"cmd": 5, "error": 3, "field": 0, "lo": -300.0, "hi": 300.0}
    with pytest.raises(P.FrameError):
        P.unpack("fw_nack", b[:-1])
    with pytest.raises(KeyError):
        P.pack("fw_stream", speed=1)
    with pytest.raises(ValueError, match="does not fit"):
        P.pack("fw_stream", rate_hz=70000)


def test_telemetry_array() -> None:
    pls = [P.pack("fw_telemetry", step=i, t_us=1000 * i, count_motor=-i, w_motor=0.5 * i,
                  duty=-32767, servo_us=1500, flags=1) for i in range(5)]
    a = P.telemetry_array(pls)
    assert a["step"].tolist() == list(range(5))
    assert a["count_motor"].tolist() == [0, -1, -2, -3, -4]
    assert a["w_motor"][4] == 2.0 and a["duty"][0] == -32767 and a["servo_us"][3] == 1500
    with pytest.raises(P.FrameError):
        P.telemetry_array([b"\x00" * 10])


def test_enums_and_flags() -> None:
    assert P.CMD["FW_CMD_PING"] == 1 and P.MSG["FW_MSG_ACK"] == 0x80
    assert P.ERROR_NAME[3] == "FW_E_RANGE"
    assert P.flag_names(P.FLAG["FW_F_STREAMING"] | P.FLAG["FW_F_SATURATED"]) == \
        ["FW_F_STREAMING", "FW_F_SATURATED"]
