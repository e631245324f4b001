"""The rig firmware on the simulated board with the virtual rig: safety, control
loops, calibration, and that the encoder wiring of simboard counts what the
plant does. Codec and constants come from firmware/protocol.h through
stickslip.protocol; the link here is a deliberately small synchronous one, so
that these tests do not depend on the host's client.

Run by `make board-test` (part of `make test`), after `make firmware simboard`.
"""

from __future__ import annotations

import csv
import io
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
WDT_ELF = ROOT / "out" / "firmware" / "rig_wdt_test.elf"   # hangs once at 3 s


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


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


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


def _truth(path: Path) -> dict[str, list[float]]:
    """The plant's true state (simboard --truth), as columns. The board is still
    writing the file: a last line without its newline is cut short, left out."""
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    rows = list(csv.DictReader(io.StringIO(text)))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def _within(tr: dict[str, list[float]], key: str, t0: float, t1: float) -> list[float]:
    """Truth column `key` between board times t0 and t1, s."""
    return [v for t, v in zip(tr["t_s"], tr[key]) if t0 <= t <= t1]


def test_calibration_against_the_virtual_load_cell(tmp_path: Path) -> None:
    """Tare unloaded, then a static load with the loops off (the released
    servo position moved onto the pad), its true value from the plant."""
    truth = tmp_path / "truth.csv"
    b = Board("--truth", str(truth), "--truth-rate", "1000")
    try:
        b.ok(L.FW_CMD_SET_MODE, b"\x01")
        b.wait_sim(100)
        offset = struct.unpack("<f", b.ok(L.FW_CMD_CAL_TARE))[0]
        assert abs(offset) < 1.0              # sensor at 0 V with the brake released
        assert b.nack(L.FW_CMD_CAL_GAIN, struct.pack("<f", 10.0))["error"] == L.FW_E_STATE
        b.set_param(L.FW_P_SERVO_MIN_US, 1500.0)   # "released" now presses the pad
        b.wait_sim(2000)
        t0 = b.status()["uptime_ms"] / 1000
        b.wait_sim(500)                        # the truth file is flushed every 100 rows
        load = _within(_truth(truth), "normal_n", t0, t0 + 0.3)
        assert max(load) - min(load) < 0.01 and 3.0 < load[0] < 25.0, (min(load), max(load))
        gain = b.f32(L.FW_CMD_CAL_GAIN, load[-1])
    finally:
        b.close()
    # the plant's sensor: 0.09765625 V/N -> 20 counts/N, the default gain 0.05 N/count
    assert abs(gain - 0.05) < 0.0025, gain


def test_a_lower_limit_is_refused_while_a_loop_runs_above_it(tmp_path: Path) -> None:
    """MAX_FORCE under the force loop's set-point, OVERSPEED_RPM under the speed
    loop's: FW_E_LIMIT with the range allowed now, nothing changes (the true pad
    force and motor speed in the plant included); below the set-point after the
    set-point came down: accepted."""
    truth = tmp_path / "truth.csv"
    b = Board("--truth", str(truth), "--truth-rate", "1000")
    try:
        b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
        b.ok(L.FW_CMD_SET_MODE, b"\x01")
        assert b.f32(L.FW_CMD_SET_FORCE, 20.0) == 20.0
        assert b.f32(L.FW_CMD_SET_SPEED, 100.0) == 100.0
        b.wait_sim(3000)
        n = b.nack(L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=L.FW_P_MAX_FORCE, value=5.0))
        assert (n["error"], n["field"], n["lo"], n["hi"]) == (L.FW_E_LIMIT, L.FW_P_MAX_FORCE,
                                                              20.0, 200.0)
        n = b.nack(L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=L.FW_P_OVERSPEED_RPM,
                                              value=60.0))
        assert (n["error"], n["field"], n["lo"]) == (L.FW_E_LIMIT, L.FW_P_OVERSPEED_RPM, 100.0)
        # a parameter set with one refused value: none applies
        both = P.pack("fw_param_value", id=L.FW_P_SPEED_KP, value=0.0075) + \
            P.pack("fw_param_value", id=L.FW_P_MAX_FORCE, value=5.0)
        assert b.nack(L.FW_CMD_SET_PARAMS, both)["error"] == L.FW_E_LIMIT
        get = lambda pid: P.unpack("fw_param_value", b.ok(L.FW_CMD_GET_PARAM, bytes([pid])))["value"]
        assert (get(L.FW_P_MAX_FORCE), get(L.FW_P_OVERSPEED_RPM), f32(get(L.FW_P_SPEED_KP))) == \
            (30.0, 300.0, f32(0.004))
        s = b.status()
        assert (s["force_setpoint_n"], s["speed_setpoint_rpm"]) == (20.0, 100.0)
        t0 = s["uptime_ms"] / 1000
        b.wait_sim(1000)
        t1 = b.status()["uptime_ms"] / 1000
        # the set-point first, then the limit
        assert b.f32(L.FW_CMD_SET_FORCE, 4.0) == 4.0
        assert b.set_param(L.FW_P_MAX_FORCE, 5.0) == 5.0
        assert b.nack(L.FW_CMD_SET_FORCE, struct.pack("<f", 20.0))["hi"] == 5.0
        b.wait_sim(2000)
        t2 = b.status()["uptime_ms"] / 1000
        b.ok(L.FW_CMD_STOP)
    finally:
        b.close()
    tr = _truth(truth)
    held = _within(tr, "normal_n", t0, t1)
    rpm = [w * 60 / (2 * 3.141592653589793) for w in _within(tr, "w_motor_rad_s", t0, t1)]
    assert min(held) > 19.0 and max(held) < 21.0, (min(held), max(held))   # still 20 N
    assert 95.0 < sum(rpm) / len(rpm) < 105.0
    low = _within(tr, "normal_n", t2 - 0.5, t2)
    assert max(low) < 4.5 and min(low) > 3.5, (min(low), max(low))


def test_calibration_and_what_it_means_are_refused_while_a_loop_runs(tmp_path: Path) -> None:
    """Under the force loop at 15 N, TARE, CAL_GAIN and the idle-only parameters
    (sensor offset and gain, encoder CPRs, servo range) are FW_E_STATE; the true
    pad force stays 15 N (a tare at the loaded reading would double it)."""
    truth = tmp_path / "truth.csv"
    b = Board("--truth", str(truth), "--truth-rate", "1000")
    try:
        b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
        b.ok(L.FW_CMD_SET_MODE, b"\x01")
        b.f32(L.FW_CMD_SET_FORCE, 15.0)
        b.wait_sim(2000)
        t0 = b.status()["uptime_ms"] / 1000
        assert b.nack(L.FW_CMD_CAL_TARE)["error"] == L.FW_E_STATE
        assert b.nack(L.FW_CMD_CAL_GAIN, struct.pack("<f", 7.0))["error"] == L.FW_E_STATE
        for pid, v in ((L.FW_P_FORCE_OFFSET, 100.0), (L.FW_P_FORCE_GAIN, 0.1),
                       (L.FW_P_CPR_MOTOR, 4096.0), (L.FW_P_CPR_ROTOR, 1024.0),
                       (L.FW_P_SERVO_MIN_US, 1100.0), (L.FW_P_SERVO_MAX_US, 1900.0)):
            n = b.nack(L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=pid, value=v))
            assert (n["error"], n["field"]) == (L.FW_E_STATE, pid)
        assert b.set_param(L.FW_P_FORCE_KP, 12.0) == 12.0        # a gain may change live
        b.wait_sim(1500)
        t1 = b.status()["uptime_ms"] / 1000
        b.ok(L.FW_CMD_STOP)
        assert b.set_param(L.FW_P_CPR_MOTOR, 4096.0) == 4096.0   # stopped: allowed
        s = b.status()
    finally:
        b.close()
    assert s["force_setpoint_n"] == 0.0
    held = _within(_truth(truth), "normal_n", t0, t1)
    assert min(held) > 14.0 and max(held) < 16.0, (min(held), max(held))


def test_a_repeated_command_is_answered_again_and_not_acted_on_twice(board: Board) -> None:
    """The same frame twice (a retry after a lost reply): the same reply, counted
    in fw_status.repeats; a read-only command is answered again, uncounted; the
    same command with a new seq acts."""
    board.ok(L.FW_CMD_SET_MODE, b"\x01")
    frame = P.encode_frame(L.FW_CMD_SET_DUTY, 77, struct.pack("<h", 9000))
    a, b2 = board.raw(frame), board.raw(frame)
    assert a == b2 and a.id == L.FW_MSG_ACK and a.seq == 77
    assert board.status()["repeats"] == 1
    ping = P.encode_frame(L.FW_CMD_PING, 78)
    assert board.raw(ping) == board.raw(ping)
    assert board.status()["repeats"] == 1
    # after another command the same frame is a new command: it acts again
    board.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 0))
    assert board.raw(frame) == a and board.status()["repeats"] == 1
    board.ok(L.FW_CMD_STOP)


def test_a_flood_of_commands_loses_no_frame_without_a_trace(board: Board) -> None:
    """3000 PINGs back to back overflow the RX buffer: every one is answered,
    NACKed as damaged, or lost with its bytes counted (fw_status.rx_overflows,
    FW_F_RX_OVERFLOW in the next telemetry frame)."""
    board.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=100))
    frames = [P.encode_frame(L.FW_CMD_PING, 1 + i % 255) for i in range(3000)]
    board.port.write(b"".join(frames))
    acks = untrusted = 0
    for _ in range(2):   # then a lone 0x00 ends what a lost delimiter left unfinished
        end = time.monotonic() + 30
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < 1.0 and time.monotonic() < end:
            for p in board._packets():
                quiet_since = time.monotonic()
                if p.id == L.FW_MSG_ACK:
                    acks += 1
                elif p.id == L.FW_MSG_NACK and p.seq == 0:
                    untrusted += 1
        board.port.write(b"\x00")
    during = list(board.telemetry)
    board.telemetry.clear()
    s = board.status()
    board.keep_alive(0.1)
    vanished = 3000 - acks - untrusted
    print(f"flood of 3000 PINGs: {acks} answered, {untrusted} NACKed as damaged, {vanished} "
          f"lost; {s['rx_overflows']} bytes counted lost, rx_errors {s['rx_errors']}")
    assert vanished > 0 and s["rx_overflows"] >= vanished   # each lost frame lost >= 1 byte
    assert s["rx_errors"] == untrusted
    assert any(t["flags"] & L.FW_F_RX_OVERFLOW for t in during)
    assert board.telemetry and not any(t["flags"] & L.FW_F_RX_OVERFLOW for t in board.telemetry)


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
        time.sleep(3.5)                   # hangs at 3 s, watchdog 120 ms
        v = P.unpack("fw_version", b.ok(L.FW_CMD_VERSION))
        assert v["reset_cause"] & L.FW_RESET_WATCHDOG
        s = b.status()
        assert s["reset_cause"] & L.FW_RESET_WATCHDOG and s["mode"] == L.FW_MODE_IDLE
        assert s["uptime_ms"] < 2900      # it restarted
    finally:
        b.close()
