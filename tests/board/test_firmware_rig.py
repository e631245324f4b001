"""The rig firmware on the simulated board with the virtual rig: safety, control
loops, calibration, and that the encoder wiring of simboard counts what the
plant does. Codec and constants come from firmware/protocol.h through
stickslip.protocol; the link here is a deliberately small synchronous one, so
that these tests do not depend on the host's client.

Run by `make board-test` (part of `make test`), after `make firmware simboard`.
"""

from __future__ import annotations

import csv
import os
import struct
import subprocess
import time
from pathlib import Path

import pytest
import serial

from stickslip import protocol as P

L = P.lib
ROOT = Path(__file__).resolve().parents[2]
SIMBOARD = ROOT / "out" / "bin" / "simboard"
ELF = ROOT / "out" / "firmware" / "rig.elf"
WDT_ELF = ROOT / "out" / "firmware" / "rig_wdt_test.elf"   # hangs once at 200 ms


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    # `make test` builds them first; a missing build is a failure, never a skip
    assert SIMBOARD.exists() and ELF.exists(), "run `make firmware simboard` first"


class Board:
    """simboard --rig, plus a minimal request/response link over its pty."""

    def __init__(self, *options: str, elf: Path = ELF) -> None:
        self.proc = subprocess.Popen([str(SIMBOARD), "--rig", "--quiet", *options, str(elf)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        line = self.proc.stdout.readline().decode()
        assert line.startswith("PTY "), line
        self.port = serial.Serial(line.split()[1], 1000000, timeout=0.05)
        self.split = P.FrameSplitter()
        self.seq = 0
        self.telemetry: list[dict] = []
        self.replies: list[P.Packet] = []

    def close(self) -> str:
        self.port.close()
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=10)
        assert self.proc.returncode == 0, err.decode()
        return err.decode()

    def _packets(self):
        """Replies received so far (telemetry is kept aside, none is skipped)."""
        data = self.port.read(max(1, self.port.in_waiting))
        for p in self.split.feed(data):
            if p.id == L.FW_MSG_TELEMETRY:
                self.telemetry.append(P.unpack("fw_telemetry", p.payload))
            else:
                self.replies.append(p)
        while self.replies:
            yield self.replies.pop(0)

    def raw(self, frame: bytes, timeout: float = 2.0) -> P.Packet:
        self.port.write(frame)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for p in self._packets():
                return p
        raise TimeoutError("no reply")

    def cmd(self, cid: int, payload: bytes = b"", timeout: float = 2.0) -> P.Packet:
        self.seq = (self.seq + 1) & 0xFF
        self.port.write(P.encode_frame(cid, self.seq, payload))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for p in self._packets():
                assert p.seq == self.seq, (p, self.seq)
                assert p.payload[0] == cid
                return p
        raise TimeoutError(f"no reply to command 0x{cid:02x}")

    def ok(self, cid: int, payload: bytes = b"") -> bytes:
        p = self.cmd(cid, payload)
        assert p.id == L.FW_MSG_ACK, P.nack_fields(p.payload)
        return p.payload[1:]

    def nack(self, cid: int, payload: bytes = b"") -> dict:
        p = self.cmd(cid, payload)
        assert p.id == L.FW_MSG_NACK, p
        return P.nack_fields(p.payload)

    def status(self) -> dict:
        return P.unpack("fw_status", self.ok(L.FW_CMD_STATUS))

    def set_param(self, pid: int, value: float) -> float:
        return P.unpack("fw_param_value", self.ok(L.FW_CMD_SET_PARAM,
                                                  P.pack("fw_param_value", id=pid, value=value)))["value"]

    def f32(self, cid: int, value: float) -> float:
        return struct.unpack("<f", self.ok(cid, struct.pack("<f", value)))[0]

    def keep_alive(self, seconds: float, every: float = 0.01) -> None:
        """Wall-clock wait with pings (the board runs faster than real time)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ok(L.FW_CMD_PING)
            time.sleep(every)

    def wait_sim(self, sim_ms: int) -> None:
        """Keep alive until the board's uptime advanced by sim_ms."""
        t0 = self.status()["uptime_ms"]
        while self.status()["uptime_ms"] - t0 < sim_ms:
            time.sleep(0.005)


@pytest.fixture
def board():
    b = Board()
    yield b
    b.close()


def test_boot_flags_defaults_and_save_clears_them(board: Board) -> None:
    s = board.status()
    assert s["flags"] & L.FW_F_EEPROM_DEFAULTS          # blank EEPROM in the simulator
    assert s["mode"] == L.FW_MODE_IDLE
    v = P.unpack("fw_version", board.ok(L.FW_CMD_VERSION))
    assert v["protocol"] == L.FW_PROTOCOL_VERSION and v["n_params"] == L.FW_PARAM_COUNT
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 8000))
    assert board.nack(L.FW_CMD_SAVE_PARAMS)["error"] == L.FW_E_STATE   # not while running
    board.ok(L.FW_CMD_STOP)
    board.ok(L.FW_CMD_SAVE_PARAMS)
    assert not board.status()["flags"] & L.FW_F_EEPROM_DEFAULTS


def test_host_silence_stops_the_motor(board: Board) -> None:
    board.set_param(L.FW_P_TIMEOUT_MS, 50.0)
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    board.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=100))
    board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 12000))
    time.sleep(0.5)                       # silent: >> 50 ms of simulated time
    board.telemetry.clear()
    s = board.status()                    # a status request does not clear the trip
    assert s["flags"] & L.FW_F_TIMEOUT
    board.keep_alive(0.1)
    t = board.telemetry[-1]
    assert t["duty"] == 0 and t["flags"] & L.FW_F_TIMEOUT
    assert t["servo_us"] == 1000          # brake released
    # a new set-point re-arms; first a long timeout, since flat out 50 ms of
    # simulated time can pass between two host commands
    board.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
    board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 12000))
    assert not board.status()["flags"] & L.FW_F_TIMEOUT


def test_overspeed_trips_and_latches(board: Board) -> None:
    board.set_param(L.FW_P_OVERSPEED_RPM, 60.0)
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 32767))
    end = time.monotonic() + 10
    while not board.status()["flags"] & L.FW_F_OVERSPEED:
        assert time.monotonic() < end
    assert board.nack(L.FW_CMD_SET_DUTY, struct.pack("<h", 1000))["error"] == L.FW_E_STATE
    assert board.nack(L.FW_CMD_SET_SPEED, struct.pack("<f", 10.0))["error"] == L.FW_E_STATE
    board.wait_sim(3000)                  # coast down below the limit
    board.ok(L.FW_CMD_STOP)
    assert not board.status()["flags"] & L.FW_F_OVERSPEED
    assert board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 1000)) == struct.pack("<h", 1028)


def test_bad_frames_are_answered_untrusted_and_counted(board: Board) -> None:
    bad = bytearray(P.build_packet(L.FW_CMD_PING, 7))
    bad[-1] ^= 0x55
    p = board.raw(P.cobs_encode(bytes(bad)) + b"\x00")
    assert p.id == L.FW_MSG_NACK and p.seq == 0
    n = P.nack_fields(p.payload)
    assert n["cmd"] == 0 and n["error"] == L.FW_E_BAD_CRC
    p = board.raw(b"\x05\x01\x00")        # COBS claims 4 bytes, has 1
    assert P.nack_fields(p.payload)["error"] == L.FW_E_BAD_FRAME
    assert board.status()["rx_errors"] == 2
    n = board.nack(L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=L.FW_P_SERVO_MIN_US, value=2100.0))
    assert n["error"] == L.FW_E_RANGE and (n["lo"], n["hi"]) == (500.0, 2000.0)   # <= SERVO_MAX_US
    assert board.nack(0x55)["error"] == L.FW_E_UNKNOWN_CMD
    assert board.nack(L.FW_CMD_PING, b"x")["error"] == L.FW_E_BAD_LENGTH


# Steady-state tolerances the README states (ideal virtual rig, 55 RPM, 5 N on the brake):
SPEED_MEAN_TOL_RPM = 0.1    # |mean error| over the last 2 s
SPEED_PEAK_TOL_RPM = 1.1    # largest deviation over the last 2 s: the 2 % band (0.65-1.02 in 28 runs)
SPEED_SETTLE_S = 3.5        # within 2 % from here on (ramp limit 200 RPM/s, brake engaging)
FORCE_MEAN_TOL_N = 0.05
FORCE_SETTLE_S = 1.0        # within 5 % from here on, through the servo's travel to contact


def _settled_after(t: list[float], y: list[float], sp: float, band: float) -> float:
    """Time after which y stays within sp +- band * sp."""
    out = [ti for ti, yi in zip(t, y) if abs(yi - sp) > band * sp]
    return out[-1] if out else 0.0


def test_speed_loop_and_force_loop_reach_and_hold_their_set_points(board: Board) -> None:
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    board.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=1000))
    assert board.f32(L.FW_CMD_SET_SPEED, 55.0) == 55.0
    assert board.f32(L.FW_CMD_SET_FORCE, 5.0) == 5.0
    board.wait_sim(6000)
    board.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=0, rate_hz=0))
    tl = board.telemetry
    steps = [t["step"] for t in tl]
    assert steps == list(range(steps[0], steps[0] + len(steps)))     # every frame kept
    t = [(x["t_us"] - tl[0]["t_us"]) * 1e-6 for x in tl]
    rpm = [x["w_motor"] * 60 / (2 * 3.141592653589793) for x in tl]
    force = [x["force"] for x in tl]
    tail = [i for i, ti in enumerate(t) if ti > t[-1] - 2.0]
    assert len(tail) > 1900
    e_rpm = [rpm[i] - 55.0 for i in tail]
    e_f = [force[i] - 5.0 for i in tail]
    print(f"speed: settled (2 %) after {_settled_after(t, rpm, 55.0, 0.02):.3f} s, mean error "
          f"{sum(e_rpm) / len(e_rpm):+.4f} RPM, peak {max(map(abs, e_rpm)):.3f} RPM; force: "
          f"settled (5 %) after {_settled_after(t, force, 5.0, 0.05):.3f} s, mean error "
          f"{sum(e_f) / len(e_f):+.4f} N")
    assert abs(sum(e_rpm) / len(e_rpm)) < SPEED_MEAN_TOL_RPM
    assert max(map(abs, e_rpm)) < SPEED_PEAK_TOL_RPM
    assert _settled_after(t, rpm, 55.0, 0.02) < SPEED_SETTLE_S
    assert abs(sum(e_f) / len(e_f)) < FORCE_MEAN_TOL_N
    assert _settled_after(t, force, 5.0, 0.05) < FORCE_SETTLE_S
    assert all(tl[i]["flags"] & L.FW_F_SPEED_LOOP and tl[i]["flags"] & L.FW_F_FORCE_LOOP for i in tail)


def test_calibration_against_the_virtual_load_cell(board: Board) -> None:
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    board.wait_sim(100)
    offset = struct.unpack("<f", board.ok(L.FW_CMD_CAL_TARE))[0]
    assert abs(offset) < 1.0              # sensor at 0 V with the brake released
    assert board.nack(L.FW_CMD_CAL_GAIN, struct.pack("<f", 10.0))["error"] == L.FW_E_STATE
    board.f32(L.FW_CMD_SET_FORCE, 10.0)
    board.wait_sim(4000)
    gain = board.f32(L.FW_CMD_CAL_GAIN, 10.0)
    # the plant's sensor: 0.09765625 V/N -> 20 counts/N, the default gain 0.05 N/count
    assert abs(gain - 0.05) < 0.0025, gain


def test_encoder_counts_follow_the_plant(tmp_path: Path) -> None:
    truth = tmp_path / "truth.csv"
    b = Board("--truth", str(truth), "--truth-rate", "1000")
    try:
        b.ok(L.FW_CMD_SET_MODE, b"\x01")
        b.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 20000))
        b.wait_sim(1500)
        b.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", -20000))
        b.wait_sim(1500)
        b.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 0))
        b.wait_sim(1500)                  # at rest
        b.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=10))
        b.keep_alive(0.3)
        t = b.telemetry[-1]
    finally:
        b.close()
    with open(truth) as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert int(last["count_motor"]) == t["count_motor"]
    assert int(last["count_rotor1"]) == t["count_rotor"]
    assert max(int(r["count_motor"]) for r in rows) > 2000    # it did turn both ways
    assert abs(t["w_motor"]) < 1e-3


def test_watchdog_resets_a_hung_firmware_and_says_so() -> None:
    assert WDT_ELF.exists(), "make board-test builds the watchdog test ELF"
    b = Board("--realtime", elf=WDT_ELF)
    try:
        time.sleep(0.5)                   # hangs at 200 ms, watchdog 120 ms
        v = P.unpack("fw_version", b.ok(L.FW_CMD_VERSION))
        assert v["reset_cause"] & L.FW_RESET_WATCHDOG
        s = b.status()
        assert s["reset_cause"] & L.FW_RESET_WATCHDOG and s["mode"] == L.FW_MODE_IDLE
        assert s["uptime_ms"] < 400       # it restarted
    finally:
        b.close()
