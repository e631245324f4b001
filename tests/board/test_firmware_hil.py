"""The HIL image on the simulated board: configuration and its NACKs, stepping
(pause, run n, overruns), inputs and when they apply, state chunks, telemetry
rate rules, and that the rig image refuses HIL. Firmware side only: whether
the board computes what the host computes is the host's comparison.

Run by `make board-test` (part of `make test`), after `make firmware simboard`.
"""

from __future__ import annotations

import re
import struct
import subprocess
import time
from pathlib import Path

import pytest
import serial

from stickslip import protocol as P
from test_firmware_rig import ELF, SIMBOARD, Board

L = P.lib
ROOT = Path(__file__).resolve().parents[2]
HIL_ELF = ROOT / "out" / "firmware" / "hil.elf"
PERTURBED_ELF = ROOT / "out" / "firmware" / "hil_perturbed.elf"
RATES = [r for r in range(50, 4001) if 2000000 % r == 0]
F32 = struct.Struct("<f")


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    assert SIMBOARD.exists() and HIL_ELF.exists() and PERTURBED_ELF.exists(), \
        "run `make firmware simboard` first"


class HilBoard(Board):
    """simboard without the virtual rig (the HIL image has no rig I/O)."""

    def __init__(self, elf: Path = HIL_ELF, quiet: bool = True) -> None:  # noqa: D107
        self.proc = subprocess.Popen([str(SIMBOARD), *(["--quiet"] if quiet else []), str(elf)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        line = self.proc.stdout.readline().decode()
        assert line.startswith("PTY "), line
        self.port = serial.Serial(line.split()[1], 1000000, timeout=0.05)
        self.split = P.FrameSplitter()
        self.seq = 0
        self.telemetry: list[dict] = []
        self.replies: list[P.Packet] = []

    def _packets(self):
        data = self.port.read(max(1, self.port.in_waiting))
        for p in self.split.feed(data):
            if p.id == L.FW_MSG_HIL_TELEMETRY:
                self.telemetry.append(P.unpack("fw_hil_telemetry", p.payload))
            else:
                self.replies.append(p)
        while self.replies:
            yield self.replies.pop(0)

    def config(self, model: int, n_dof: int, rate_hz: int) -> dict:
        return P.unpack("fw_hil_config", self.ok(L.FW_CMD_HIL_CONFIG, P.pack(
            "fw_hil_config", model=model, n_dof=n_dof, rate_hz=rate_hz)))

    def config_nack(self, model: int, n_dof: int, rate_hz: int) -> dict:
        return self.nack(L.FW_CMD_HIL_CONFIG, P.pack("fw_hil_config", model=model, n_dof=n_dof,
                                                      rate_hz=rate_hz))

    def run(self, n: int) -> dict:
        return P.unpack("fw_hil_run", self.ok(L.FW_CMD_HIL_RUN, struct.pack("<I", n)))

    def state(self, offset: int = 0) -> dict:
        return P.unpack("fw_hil_state", self.ok(L.FW_CMD_HIL_STATE, bytes([offset])))

    def full_state(self) -> tuple[dict, list[float]]:
        s = self.state()
        x = s["x"][:s["x_count"]]
        while len(x) < s["nx"]:
            x += self.state(len(x))["x"][:min(L.FW_HIL_STATE_CHUNK, s["nx"] - len(x))]
        return s, x

    def wait_paused(self, timeout: float = 30.0) -> dict:
        end = time.monotonic() + timeout
        while True:
            s = self.state()
            if not s["running"]:
                return s
            assert time.monotonic() < end, s
            time.sleep(0.01)

    def stream(self, rate_hz: int) -> None:
        self.ok(L.FW_CMD_STREAM, P.pack("fw_stream", on=1 if rate_hz else 0, rate_hz=rate_hz))

    def close_stack_free(self) -> int:
        """Close; bytes between the deepest stack and .bss (simboard's summary)."""
        err = self.close()
        return int(re.search(r"stack peak \d+ bytes, (-?\d+) bytes free", err).group(1))


@pytest.fixture
def hil():
    b = HilBoard()
    b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)   # flat out, 500 ms of board time pass quickly
    yield b
    b.close()


def f32(v: float) -> float:
    return F32.unpack(F32.pack(v))[0]


def test_rig_image_refuses_hil() -> None:
    b = Board(elf=ELF)
    try:
        assert P.unpack("fw_version", b.ok(L.FW_CMD_VERSION))["image"] == L.FW_IMAGE_RIG
        assert b.nack(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))["error"] == L.FW_E_STATE
        for cid, payload in ((L.FW_CMD_HIL_CONFIG, P.pack("fw_hil_config", model=0, n_dof=3,
                                                            rate_hz=1000)),
                             (L.FW_CMD_HIL_RUN, struct.pack("<I", 10)),
                             (L.FW_CMD_HIL_STATE, b"\x00")):
            assert b.nack(cid, payload)["error"] == L.FW_E_STATE
    finally:
        b.close()


def test_boot_defaults_modes_and_refusals(hil: HilBoard) -> None:
    v = P.unpack("fw_version", hil.ok(L.FW_CMD_VERSION))
    assert v["image"] == L.FW_IMAGE_HIL and v["protocol"] == L.FW_PROTOCOL_VERSION
    s = hil.state()
    assert (s["model"], s["n"], s["nx"], s["step"], s["running"]) == (L.FW_HIL_RIG, 3, 10, 0, 0)
    assert s["x"] == [0.0] * L.FW_HIL_STATE_CHUNK
    assert hil.nack(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_RIG]))["error"] == L.FW_E_STATE
    n = hil.nack(L.FW_CMD_SET_MODE, b"\x03")
    assert n["error"] == L.FW_E_RANGE and (n["lo"], n["hi"]) == (0, L.FW_MODE_HIL)
    # not in mode HIL yet: no stepping, no inputs
    assert hil.nack(L.FW_CMD_HIL_RUN, struct.pack("<I", 5))["error"] == L.FW_E_STATE
    assert hil.nack(L.FW_CMD_SET_DUTY, struct.pack("<h", 100))["error"] == L.FW_E_STATE
    assert hil.nack(L.FW_CMD_CAL_TARE)["error"] == L.FW_E_STATE          # no load cell
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    assert hil.nack(L.FW_CMD_SET_SPEED, F32.pack(10.0))["error"] == L.FW_E_STATE  # rig: duty
    assert hil.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 16000)) == struct.pack("<h", 16000)
    assert hil.state()["u"] == f32(16000 / 32767)
    hil.ok(L.FW_CMD_STOP)
    assert hil.state()["u"] == 0.0


def test_bad_config_and_inputs_are_nacked_and_change_nothing(hil: HilBoard) -> None:
    assert hil.config(L.FW_HIL_DS2, 0, 500) == {"model": L.FW_HIL_DS2, "n_dof": 2, "rate_hz": 500}
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    assert F32.unpack(hil.ok(L.FW_CMD_SET_SPEED, F32.pack(60.0)))[0] == 60.0
    assert F32.unpack(hil.ok(L.FW_CMD_SET_FORCE, F32.pack(1.0e5)))[0] == 1.0e5
    hil.run(321)
    before = hil.wait_paused()
    assert before["step"] == 321
    before_x = hil.full_state()
    max_dof = hil.config_nack(L.FW_HIL_DSN, 255, 250)["hi"]
    w_max_rpm = f32(30.0 * f32(60.0 / 6.283185307179586))
    cases = [
        ((3, 0, 1000), 0, 0, L.FW_HIL_DSN),
        ((L.FW_HIL_DSN, 1, 250), 1, 2, max_dof),
        ((L.FW_HIL_DSN, int(max_dof) + 1, 250), 1, 2, max_dof),
        ((L.FW_HIL_RIG, 3, 49), 2, 50, 4000),
        ((L.FW_HIL_RIG, 3, 4001), 2, 50, 4000),
        ((L.FW_HIL_RIG, 3, 3000), 2, 50, 4000),            # 2e6 / 3000 is not whole
        ((L.FW_HIL_RIG, 3, 0), 2, 50, 4000),
    ]
    for (model, n_dof, rate), field, lo, hi in cases:
        n = hil.config_nack(model, n_dof, rate)
        assert (n["error"], n["field"], n["lo"], n["hi"]) == (L.FW_E_RANGE, field, lo, hi), \
            (model, n_dof, rate, n)
    inputs = [
        (L.FW_CMD_SET_SPEED, F32.pack(w_max_rpm * 1.001), L.FW_E_RANGE, -w_max_rpm, w_max_rpm),
        (L.FW_CMD_SET_SPEED, F32.pack(float("nan")), L.FW_E_RANGE, -w_max_rpm, w_max_rpm),
        (L.FW_CMD_SET_FORCE, F32.pack(-1.0), L.FW_E_RANGE, 0.0, 3.0e5),
        (L.FW_CMD_SET_FORCE, F32.pack(3.1e5), L.FW_E_RANGE, 0.0, 3.0e5),
        (L.FW_CMD_SET_DUTY, struct.pack("<h", 100), L.FW_E_STATE, 0.0, 0.0),   # a string: speed
        (L.FW_CMD_HIL_STATE, bytes([9]), L.FW_E_RANGE, 0.0, 8.0),              # nx = 8
        (L.FW_CMD_HIL_RUN, struct.pack("<I", 0xFFFFFFFE), L.FW_E_RANGE, 0.0, 0xFFFFFFFE - 321.0),
    ]
    for cid, payload, err, lo, hi in inputs:
        n = hil.nack(cid, payload)
        assert (n["error"], n["field"], n["lo"], n["hi"]) == (err, 0, f32(lo), f32(hi)), (cid, n)
    # the one speed that is exactly the limit is accepted
    assert F32.unpack(hil.ok(L.FW_CMD_SET_SPEED, F32.pack(w_max_rpm)))[0] == w_max_rpm
    hil.ok(L.FW_CMD_SET_SPEED, F32.pack(60.0))
    assert hil.full_state() == before_x


def test_pause_and_run_n_land_exactly_on_the_target(hil: HilBoard) -> None:
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    assert hil.run(1234) == {"step": 0, "target": 1234}
    assert hil.wait_paused()["step"] == 1234
    assert hil.run(1) == {"step": 1234, "target": 1235}
    assert hil.wait_paused()["step"] == 1235
    assert hil.run(L.FW_HIL_RUN_FREE) == {"step": 1235, "target": L.FW_HIL_RUN_FREE}
    hil.wait_sim(20)
    p = hil.run(0)
    assert p["step"] > 1235 and p["target"] == p["step"]
    hil.wait_sim(20)
    s = hil.state()
    assert s["step"] == p["step"] and not s["running"]
    # a run can be shortened while it runs; SET_MODE idle pauses
    hil.run(100000)
    r = hil.run(5)
    assert r["target"] == r["step"] + 5 and hil.wait_paused()["step"] == r["target"]
    hil.run(L.FW_HIL_RUN_FREE)
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_IDLE]))
    a = hil.state()
    hil.wait_sim(20)
    assert not a["running"] and hil.state()["step"] == a["step"]
    st = hil.status()
    assert st["overruns"] == 0 and st["steps"] == a["step"]


def test_state_chunks_cover_x_of_the_largest_string_and_the_stack_holds() -> None:
    b = HilBoard(quiet=False)
    try:
        b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
        n_max = int(b.config_nack(L.FW_HIL_DSN, 255, 250)["hi"])
        assert b.config(L.FW_HIL_DSN, n_max, 250)["n_dof"] == n_max
        b.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
        b.f32(L.FW_CMD_SET_SPEED, 60.0)
        b.f32(L.FW_CMD_SET_FORCE, 1.0e5)
        # the longest command (every parameter at once) is part of the stack measured
        every = b"".join(P.pack("fw_param_value", id=p.id, value=p.default) for p in P.PARAMS)
        assert b.ok(L.FW_CMD_SET_PARAMS, every) == bytes([len(P.PARAMS)])
        b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
        b.stream(250)
        b.run(500)
        s = b.wait_paused()
        nx = 2 * n_max + 4
        assert (s["n"], s["nx"], s["step"]) == (n_max, nx, 500)
        whole = []
        for off in range(0, nx + 1, 5):
            c = b.state(off)
            assert c["x_off"] == off and c["x_count"] == min(L.FW_HIL_STATE_CHUNK, nx - off)
            assert c["x"][c["x_count"]:] == [0.0] * (L.FW_HIL_STATE_CHUNK - c["x_count"])
            assert whole[off:off + c["x_count"]] == c["x"][:len(whole[off:off + c["x_count"]])]
            whole[off:] = c["x"][:c["x_count"]]
        assert len(whole) == nx and any(whole)
        assert b.nack(L.FW_CMD_HIL_STATE, bytes([nx + 1]))["hi"] == nx
        # telemetry: the x chunk rotates through all of x, FW_HIL_TLM_X at a time
        tl = b.telemetry
        assert [t["step"] for t in tl] == list(range(1, 501))
        offs = [t["x_off"] for t in tl[:6]]
        expect = [0]
        while len(expect) < 6:
            nxt = expect[-1] + L.FW_HIL_TLM_X
            expect.append(nxt if nxt < nx else 0)
        assert offs == expect
        assert all(t["x_count"] == min(L.FW_HIL_TLM_X, nx - t["x_off"]) for t in tl)
        last = {}
        for t in tl:            # the last frames carry the state after step 500
            for i in range(t["x_count"]):
                last[t["x_off"] + i] = (t["step"], t["x"][i])
        assert all(last[i][1] == whole[i] for i in range(nx) if last[i][0] == 500)
        cyc = [t["step_cycles"] for t in tl]
        print(f"dsn N={n_max} at 250 Hz: step cycles mean {sum(cyc) / len(cyc):.0f}, "
              f"worst {max(cyc)} of {16e6 / 250:.0f}")
        assert b.status()["overruns"] == 0
    finally:
        free = b.close_stack_free()
    print(f"stack: {free} bytes never used")
    assert free >= 96, free       # a margin for what the tests do not reach


def test_inputs_apply_from_input_step(hil: HilBoard) -> None:
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    hil.stream(1000)
    hil.run(100)
    hil.wait_paused()
    hil.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 20000))
    assert hil.f32(L.FW_CMD_SET_FORCE, 5.03) == f32(5.03)
    s = hil.state()
    assert s["u"] == f32(20000 / 32767) and s["normal"] == f32(5.03) and s["step"] == 100
    hil.run(50)
    hil.wait_paused()
    hil.telemetry.clear()
    hil.run(L.FW_HIL_RUN_FREE)
    hil.wait_sim(5)
    hil.f32(L.FW_CMD_SET_FORCE, 2.0)
    hil.wait_sim(5)
    hil.run(0)
    hil.wait_sim(5)
    tl = hil.telemetry
    steps = [t["step"] for t in tl]
    assert steps == list(range(151, 151 + len(tl)))
    k = tl[-1]["input_step"]
    assert 151 <= k < steps[-1]
    for t in tl:
        if t["step"] <= k:
            assert (t["input_step"], t["normal"]) == (100, f32(5.03))
            assert t["force"] == f32(101 * f32(0.05))      # 5.03 N -> 101 counts of 0.05 N
        else:
            assert (t["input_step"], t["normal"]) == (k, 2.0)
            assert t["force"] == f32(40 * f32(0.05))
        assert t["u"] == f32(20000 / 32767)
    # the motor turns: the encoder on inertia 0 counts forward
    assert tl[-1]["count_top"] > tl[0]["count_top"] >= 0


def test_stream_rate_must_divide_the_step_rate(hil: HilBoard) -> None:
    hil.config(L.FW_HIL_RIG, 0, 625)
    for bad in (1000, 250, 0 + 626, 7):
        n = hil.nack(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=bad))
        assert (n["error"], n["field"], n["lo"], n["hi"]) == (L.FW_E_RANGE, 1, 1, 625), bad
    hil.stream(125)
    hil.config(L.FW_HIL_RIG, 0, 1000)                      # 125 still divides it
    for rate in (800, 100):                                 # 125 does not divide, or exceeds
        assert hil.config_nack(L.FW_HIL_RIG, 0, rate)["error"] == L.FW_E_STATE
    assert hil.state()["step"] == 0
    hil.config(L.FW_HIL_RIG, 0, 4000)
    n = hil.nack(L.FW_CMD_STREAM, P.pack("fw_stream", on=1, rate_hz=2000))
    assert (n["field"], n["hi"]) == (1, 1000)
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    hil.run(40)
    hil.wait_paused()
    assert [t["step"] for t in hil.telemetry] == list(range(32, 41, 32))


def test_a_repeated_run_command_does_not_run_twice(hil: HilBoard) -> None:
    """HIL_RUN n twice as the same frame (a retry after its reply was lost): the
    model runs n steps, not 2 n, and the repeat gets the first reply."""
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    frame = P.encode_frame(L.FW_CMD_HIL_RUN, 91, struct.pack("<I", 300))
    first, again = hil.raw(frame), hil.raw(frame)
    assert first == again and first.id == L.FW_MSG_ACK
    assert P.unpack("fw_hil_run", first.payload[1:]) == {"step": 0, "target": 300}
    assert hil.wait_paused()["step"] == 300
    assert hil.status()["repeats"] == 1
    # while the model steps, what the sensors mean stays fixed; gains may change
    hil.run(L.FW_HIL_RUN_FREE)
    n = hil.nack(L.FW_CMD_SET_PARAM, P.pack("fw_param_value", id=L.FW_P_CPR_MOTOR, value=4096.0))
    assert (n["error"], n["field"]) == (L.FW_E_STATE, L.FW_P_CPR_MOTOR)
    assert hil.set_param(L.FW_P_SPEED_KP, 0.005) == f32(0.005)
    hil.run(0)


def test_host_silence_zeroes_the_inputs(hil: HilBoard) -> None:
    hil.set_param(L.FW_P_TIMEOUT_MS, 50.0)
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    hil.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 12000))
    hil.f32(L.FW_CMD_SET_FORCE, 3.0)
    time.sleep(0.5)                       # silent: >> 50 ms of simulated time
    s = hil.state()
    assert (s["u"], s["normal"]) == (0.0, 0.0)
    assert hil.status()["flags"] & L.FW_F_TIMEOUT
    hil.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
    hil.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 12000))   # a new input re-arms
    assert not hil.status()["flags"] & L.FW_F_TIMEOUT


def test_perturbed_build_computes_something_else() -> None:
    xs = []
    for elf in (HIL_ELF, PERTURBED_ELF):
        b = HilBoard(elf)
        try:
            b.set_param(L.FW_P_TIMEOUT_MS, 60000.0)
            b.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
            b.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 20000))
            b.f32(L.FW_CMD_SET_FORCE, 5.0)
            b.run(2000)
            b.wait_paused()
            xs.append(b.full_state()[1])
        finally:
            b.close()
    # the same image is deterministic (the host tests run it twice), so any
    # difference is the 1 % stiffer shaft; stick-slip then amplifies it
    assert max(abs(a - b) / max(abs(a), 1e-6) for a, b in zip(*xs)) > 1e-3


def test_rig_model_60_s_at_1000_hz_streaming_250_hz_without_overruns(hil: HilBoard) -> None:
    hil.ok(L.FW_CMD_SET_MODE, bytes([L.FW_MODE_HIL]))
    hil.stream(250)
    hil.ok(L.FW_CMD_SET_DUTY, struct.pack("<h", 16000))
    hil.f32(L.FW_CMD_SET_FORCE, 8.0)
    hil.run(60000)
    hil.wait_paused(timeout=120)
    hil.wait_sim(5)
    st = hil.status()
    tl = hil.telemetry
    assert [t["step"] for t in tl] == list(range(4, 60001, 4))   # 0 lost frames
    assert st["overruns"] == 0 and st["tx_dropped"] == 0
    assert not any(t["flags"] & (L.FW_F_OVERRUN | L.FW_F_TX_DROP) for t in tl)
    cyc = [t["step_cycles"] for t in tl]
    print(f"rig at 1000 Hz: step cycles mean {sum(cyc) / len(cyc):.0f}, sampled worst "
          f"{max(cyc)}, worst {st['worst_step_cycles']} of 16000")
    assert any(t["stuck"] for t in tl) and not all(t["stuck"] for t in tl)   # stick-slip
