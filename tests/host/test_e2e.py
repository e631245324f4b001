"""End to end against the simulated board (out/bin/simboard running
out/firmware/rig.elf, UART on a pty): the host code is the same as for a real
port; only the fixture knows it is a simulator (stickslip.simboard).

`make test` builds the simulator and the firmware first; without them these
tests fail (they are never skipped).

The last four measure the firmware's requirements: encoder counts against the
plant's truth over >= 1e6 edges, 60 simulated seconds of 1 kHz telemetry
without a lost frame, the host-silence stop time from the board's own
timestamps, parameters kept in EEPROM across a restart (simboard --eeprom) and a
corrupt image detected.
"""

from __future__ import annotations

import random
import re
import time

import numpy as np
import pytest

from stickslip import protocol as P
from stickslip import simboard
from stickslip.rig import FirmwareError, ProtocolVersionError, Rig


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    assert simboard.available(), "simulated board not built: run `make firmware simboard`"

L = P.lib


@pytest.fixture
def rig():
    with simboard.SimBoard(options=["--rig", "--quiet"]) as sb:
        assert sb.port
        with Rig(sb.port, timeout=2.0) as r:
            yield r


def _stream_frames(rig: Rig, rate: int, n: int) -> np.ndarray:
    """Stream until n frames (board time n / rate s), keeping the link alive."""
    return rig.stream(rate, n_frames=n, timeout_s=60).data


def test_ping_and_version(rig: Rig) -> None:
    v = rig.version()
    assert v["protocol"] == P.PROTOCOL_VERSION
    assert v["n_params"] == len(P.PARAMS)
    assert v["mode"] == L.FW_MODE_IDLE
    assert rig.ping() < 1.0
    s = rig.status()
    assert s["steps"] > 0 and s["rx_errors"] == 0
    assert rig.params() == {p.name: p.default for p in P.PARAMS}


def test_a_board_with_another_protocol_version_is_refused() -> None:
    elf = simboard.REPO / "out" / "firmware" / "rig_proto_test.elf"   # reports version 99
    assert elf.exists(), "make pytest-host builds the protocol-test ELF"
    with simboard.SimBoard(elf, options=["--quiet"]) as sb:
        r = Rig(sb.port, timeout=2.0, connect=False)
        try:
            with pytest.raises(ProtocolVersionError, match=f"version 99.*speaks version "
                                                           f"{P.PROTOCOL_VERSION}"):
                r.connect()
            assert r.info == {}
        finally:
            r.close()


def test_stream_1khz_without_loss(rig: Rig) -> None:
    d = _stream_frames(rig, 1000, 3000)   # >= 3 simulated seconds
    assert len(d) >= 3000
    lost = rig.stream_losses(d)
    assert lost["lost"] == 0 and lost["seq_lost"] == 0 and lost["step_lost"] == 0, lost
    assert lost["stride"] == 1 and lost["irregular"] == 0
    assert np.all(np.diff(d["step"].astype(np.int64)) == 1)
    dt = np.diff(d["t_us"].astype(np.int64))
    assert np.median(dt) == 1000 and np.all(np.abs(dt - 1000) < 200)  # step-start jitter
    assert lost["tx_drop_flagged"] == 0
    st = rig.status()
    assert st["tx_dropped"] == 0 and st["rx_errors"] == 0
    assert rig.link.stats.bad_frames == 0 and rig.link.stats.crc_errors == 0


def test_lower_rate_has_its_stride(rig: Rig) -> None:
    d = _stream_frames(rig, 250, 250)
    lost = rig.stream_losses(d)
    assert lost["stride"] == 4 and lost["lost"] == 0


def test_out_of_range_nack_changes_nothing(rig: Rig) -> None:
    rig.set_mode("rig")
    assert rig.set_speed_rpm(40.0) == 40.0
    osp = rig.get_param("OVERSPEED_RPM")
    with pytest.raises(FirmwareError) as ei:
        rig.set_speed_rpm(1e6)
    e = ei.value
    assert e.code == "FW_E_RANGE" and e.cmd_name == "FW_CMD_SET_SPEED"
    assert e.hi == osp and e.lo == -osp
    assert rig.status()["speed_setpoint_rpm"] == 40.0

    mf = rig.get_param("MAX_FORCE")
    with pytest.raises(FirmwareError) as ei:
        rig.set_force(mf + 100)
    assert ei.value.code == "FW_E_RANGE" and ei.value.hi == mf

    info = P.param("MAX_FORCE")
    with pytest.raises(FirmwareError) as ei:
        rig.set_param("MAX_FORCE", info.hi * 10, check=False)
    assert ei.value.code == "FW_E_RANGE" and ei.value.field_name == "MAX_FORCE"
    assert (ei.value.lo, ei.value.hi) == (info.lo, info.hi)
    assert rig.get_param("MAX_FORCE") == mf

    with pytest.raises(FirmwareError) as ei:
        rig.start_stream(7)  # not a divisor of the control rate
    assert ei.value.code == "FW_E_RANGE"
    assert not rig.status()["flags"] & L.FW_F_STREAMING
    rig.stop()


def _garbage(seed: int, n: int) -> bytes:
    """Random bytes, including plausible frames with wrong CRCs, that contain no
    valid packet (checked with the host's own splitter)."""
    rng = random.Random(seed)
    parts = []
    while sum(map(len, parts)) < n:
        k = rng.random()
        if k < 0.4:
            parts.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))))
        elif k < 0.8:  # a well-formed frame of a motion command with one byte changed
            pl = rng.choice([P.pack("fw_param_value", id=13, value=100.0),
                             (30000).to_bytes(2, "little"), b"\x00\x00\x5c\x42"])
            cmd = rng.choice([L.FW_CMD_SET_DUTY, L.FW_CMD_SET_SPEED, L.FW_CMD_SET_MODE,
                              L.FW_CMD_SET_FORCE, L.FW_CMD_SET_PARAM])
            pkt = bytearray(P.build_packet(cmd, rng.randrange(256), pl))
            pkt[rng.randrange(len(pkt))] ^= 1 << rng.randrange(8)
            parts.append(P.cobs_encode(bytes(pkt)) + b"\x00")
        else:
            parts.append(bytes([0xFF]) * rng.randrange(90, 200))  # over-long
    data = b"".join(parts)
    assert P.FrameSplitter().feed(data + b"\x00") == []
    return data


def test_garbage_never_moves_the_motor(rig: Rig) -> None:
    rig.set_mode("rig")  # armed, but no set-point
    junk = _garbage(1234, 6000)
    for i in range(0, len(junk), 64):       # about UART speed, in bursts
        rig.link.write_raw(junk[i:i + 64])
        time.sleep(0.001)
    rig.link.write_raw(b"\x00")
    time.sleep(0.3)
    assert rig.ping() < 1.0
    d = _stream_frames(rig, 1000, 1000)
    assert np.all(d["duty"] == 0)
    assert np.all(np.abs(d["w_motor"]) < 1e-3) and np.all(np.abs(d["w_rotor"]) < 1e-3)
    assert not np.any(d["flags"] & (L.FW_F_SPEED_LOOP | L.FW_F_FORCE_LOOP))
    s = rig.status()
    assert s["speed_setpoint_rpm"] == 0.0 and s["force_setpoint_n"] == 0.0
    assert s["rx_errors"] > 0
    assert rig.link.stats.untrusted_nacks > 0
    assert rig.params() == {p.name: p.default for p in P.PARAMS}


def test_cli_status_and_run_on_the_simulated_board(tmp_path, capsys) -> None:
    from stickslip import cli, recorder

    assert cli.main(["status", "--sim"]) == 0
    assert f"protocol {P.PROTOCOL_VERSION}" in capsys.readouterr().out
    exp = tmp_path / "e.toml"
    exp.write_text("rate_hz = 500\n[params]\nSPEED_KP = 0.005\n"
                   "[[steps]]\nduration_s = 0.6\nspeed_rpm = 55\nforce_n = 7.5\n"
                   "[[steps]]\nduration_s = 0.4\nduty = 0.25\nforce_n = 0\n")
    out = tmp_path / "rec"
    assert cli.main(["run", str(exp), "--sim", "--out", str(out)]) == 0
    r = recorder.load(out)
    assert r.complete and r.header["params"]["SPEED_KP"] == 0.005
    assert r.header["firmware"]["protocol"] == P.PROTOCOL_VERSION
    lo = r.footer["summary"]["losses"]
    assert lo["lost"] == 0 and lo["stride"] == 2 and 450 <= len(r.data) <= 700
    assert r.footer["summary"]["board_status"]["speed_setpoint_rpm"] == 0.0
    ev = [e for e in r.events if e["kind"] == "setpoint"]
    assert [e["applied"].get("speed_rpm") for e in ev] == [55.0, None]
    # the motor moved under the speed loop during the first step
    first = r.data[: ev[1]["row"]]
    assert np.any(first["flags"] & L.FW_F_SPEED_LOOP) and np.max(first["w_motor"]) > 1.0


# ---- firmware requirements, measured end to end on the simulated board ---------------

def _collect(rig: Rig, chunks: list, until, timeout_s: float, ping_s: float | None = 0.05) -> None:
    """Read the running stream into ``chunks`` until ``until(last_chunk)`` is true,
    pinging every ``ping_s`` (None: stay silent); fail after ``timeout_s`` wall s."""
    deadline = time.monotonic() + timeout_s
    next_ping = time.monotonic()
    while True:
        c = rig.read_stream()
        if len(c):
            chunks.append(c)
            if until(c):
                return
        assert time.monotonic() < deadline, "condition not reached in time"
        if ping_s is not None and time.monotonic() >= next_ping:
            rig.ping()
            next_ping = time.monotonic() + ping_s
        time.sleep(0.005)


def _edges_from_log(log: list[str]) -> dict[str, tuple[int, int]]:
    """simboard's exit summary: encoder -> (edges emitted, edges delayed by the gap limit)."""
    out = {}
    for line in log:
        m = re.match(r"simboard: (motor|rotor) encoder: (\d+) edges, (\d+) delayed", line)
        if m:
            out[m.group(1)] = (int(m.group(2)), int(m.group(3)))
    return out


def test_encoder_counts_match_the_plant_over_a_million_edges(tmp_path) -> None:
    """Both encoders at 11 kHz each (4096 counts/rev, full duty), forward then
    reverse, 1 kHz telemetry: every frame's counts within one count of the
    plant's truth at the matching time, exactly equal at rest, >= 1e6 edges."""
    truth = tmp_path / "truth.csv"
    cpr = 4096
    sb = simboard.SimBoard(options=["--rig", "--cpr-motor", str(cpr), "--cpr-rotor", str(cpr),
                                    "--truth", str(truth), "--truth-rate", "2000"])
    sb.start()
    try:
        with Rig(sb.port, timeout=2.0) as rig:
            rig.set_param("CPR_MOTOR", cpr)
            rig.set_param("CPR_ROTOR", cpr)
            rig.set_param("TIMEOUT_MS", 60000)
            rig.set_mode("rig")
            rig.start_stream(1000)
            chunks: list[np.ndarray] = []

            seen = {"n": 0, "edges": 0}

            def travelled() -> int:   # edges seen by the telemetry (a lower bound), so far
                for c in chunks[seen["n"]:]:
                    for k in ("count_motor", "count_rotor"):
                        x = c[k].astype(np.int64)
                        if seen.get(k) is not None:
                            x = np.concatenate([[seen[k]], x])
                        seen["edges"] += int(np.abs(np.diff(x)).sum())
                        seen[k] = int(x[-1])
                seen["n"] = len(chunks)
                return seen["edges"]

            rig.set_duty(1.0)
            _collect(rig, chunks, lambda c: c["count_motor"][-1] + c["count_rotor"][-1] >= 530_000,
                     timeout_s=120)
            rig.set_duty(-1.0)
            _collect(rig, chunks, lambda c: travelled() >= 1_030_000, timeout_s=120)
            rig.set_duty(0.0)
            # at rest: both speed estimates exactly zero (500 ms without an edge)
            _collect(rig, chunks, lambda c: len(c) > 0 and np.all(c["w_motor"][-1:] == 0)
                     and np.all(c["w_rotor"][-1:] == 0), timeout_s=60)
            _collect(rig, chunks, lambda c: True, timeout_s=10)
            rig.stop_stream()
            chunks.append(rig.read_stream())
            st = rig.status()
    finally:
        assert sb.stop() == 0
    d = np.concatenate(chunks)
    assert rig.stream_losses(d)["lost"] == 0
    T = np.loadtxt(truth, delimiter=",", skiprows=1, usecols=(0, 10, 11))
    t_s, truth_count = T[:, 0], {"count_motor": T[:, 1], "count_rotor": T[:, 2]}
    t = d["t_us"] * 1e-6
    for k in ("count_motor", "count_rotor"):
        c = d[k].astype(np.float64)
        # the matching time: t_us + the firmware's boot time + the edges' one-plant-step
        # lag + when in the step the encoder is read; one constant per encoder, fitted
        offsets = np.arange(0.0, 1.0e-3, 10e-6)
        err = [np.median(np.abs(c - np.interp(t + o, t_s, truth_count[k]))) for o in offsets]
        o = offsets[int(np.argmin(err))]
        assert min(err) <= 0.5, (k, min(err))
        # within one count of the truth at that time, +-250 us for the step's jitter: at
        # 11 kHz per encoder a control step takes ~750 us, and a command handled just
        # before the next tick (a PING ~80 us, a STATUS ~160 us, ISRs on top) makes that
        # step, and its encoder read, start up to ~200 us late
        w = [np.interp(t + o + dt, t_s, truth_count[k]) for dt in (-250e-6, 0.0, 250e-6)]
        lo, hi = np.minimum.reduce(w), np.maximum.reduce(w)
        bad = np.flatnonzero((c < lo - 1) | (c > hi + 1))
        assert bad.size == 0, (k, o, bad[:5], c[bad[:5]], lo[bad[:5]], hi[bad[:5]])
        print(f"{k}: offset {o * 1e6:.0f} us, max |error| there "
              f"{np.max(np.abs(c - w[1])):.2f} counts")
        # at rest: exactly the plant's count at the last frame's time (the truth file
        # runs on until the board stops, and a resting shaft may still creep an edge)
        at = np.flatnonzero(t_s <= t[-1] + o)[-1]
        assert d[k][-1] == int(truth_count[k][at]), (k, d[k][-1], truth_count[k][at])
    for k in ("count_motor", "count_rotor"):                       # both ways, far
        assert d[k].max() > 200_000 and d[k].max() - d[k][-1] > 200_000, k
    edges = _edges_from_log(sb.log)
    total = edges["motor"][0] + edges["rotor"][0]
    assert total >= 1_000_000, edges
    assert edges["motor"][1] == 0 and edges["rotor"][1] == 0      # none held back by the gap
    print(f"edges {edges}, total {total}, frames {len(d)}, overruns {st['overruns']}, "
          f"worst step {st['worst_step_cycles']} cycles")


def test_1khz_telemetry_for_60_simulated_seconds_loses_nothing(rig: Rig) -> None:
    tel = rig.stream(1000, n_frames=60_000, timeout_s=180)
    d = tel.data
    lost = tel.lost
    assert lost["frames"] >= 60_000 and lost["stride"] == 1, lost
    assert lost["lost"] == 0 and lost["seq_lost"] == 0 and lost["step_lost"] == 0, lost
    assert lost["irregular"] == 0 and lost["host_overflow"] == 0 and lost["tx_drop_flagged"] == 0
    steps = d["step"].astype(np.int64)
    assert np.array_equal(steps, np.arange(steps[0], steps[0] + len(steps)))
    span_us = int(d["t_us"][-1]) - int(d["t_us"][0])
    assert span_us >= 59_999_000
    st = rig.link.stats
    assert st.crc_errors == 0 and st.bad_frames == 0 and st.bad_replies == 0, st
    s = rig.status()
    assert s["tx_dropped"] == 0 and s["rx_errors"] == 0
    print(f"frames {len(d)}, board time {span_us / 1e6:.3f} s")


def test_host_silence_stops_the_motor_within_the_timeout(rig: Rig) -> None:
    timeout_ms = 200
    rig.set_param("TIMEOUT_MS", timeout_ms)
    rig.set_mode("rig")
    rig.start_stream(1000)
    chunks: list[np.ndarray] = []
    _collect(rig, chunks, lambda c: True, timeout_s=10, ping_s=None)
    rig.set_duty(0.5)                   # the last command: silent from here
    _collect(rig, chunks, lambda c: bool(np.any(c["flags"] & L.FW_F_TIMEOUT)), timeout_s=30,
             ping_s=None)
    rig.stop_stream()
    d = np.concatenate(chunks)
    on = int(np.flatnonzero(d["duty"] != 0)[0])       # first step with the new duty
    off = on + int(np.flatnonzero(d["duty"][on:] == 0)[0])
    assert np.all(np.diff(d["step"].astype(np.int64)) == 1)   # no frame missing in between
    assert d["flags"][off] & L.FW_F_TIMEOUT and not np.any(d["flags"][on:off] & L.FW_F_TIMEOUT)
    assert d["servo_us"][off] == 1000                 # brake released too
    # the command arrived during the control period before step `on`: silence before
    # the stop = (off - on) periods + at most one
    periods = int(d["step"][off] - d["step"][on])
    assert timeout_ms - 1 <= periods <= timeout_ms, periods
    dt_us = int(d["t_us"][off]) - int(d["t_us"][on])
    assert (timeout_ms - 1) * 1000 - 200 <= dt_us <= timeout_ms * 1000 + 200, dt_us
    print(f"duty on at step {d['step'][on]}, off at {d['step'][off]}: {dt_us} us "
          f"(+ <= 1 ms before the first step)")


def test_parameters_survive_a_reset_and_a_corrupt_eeprom_is_detected(tmp_path) -> None:
    ee = tmp_path / "eeprom.bin"
    opts = ["--rig", "--quiet", "--eeprom", str(ee)]
    defaults = {p.name: p.default for p in P.PARAMS}

    def boot() -> tuple[simboard.SimBoard, Rig]:
        sb = simboard.SimBoard(options=opts)
        sb.start()
        return sb, Rig(sb.port, timeout=2.0)

    sb, rig = boot()                    # blank EEPROM (no file yet)
    with rig:
        assert rig.status()["flags"] & L.FW_F_EEPROM_DEFAULTS
        tmo = rig.set_param("TIMEOUT_MS", 1234.0)
        kp = rig.set_param("SPEED_KP", 0.0075)
        rig.tare()
        rig.save_params()
        assert not rig.status()["flags"] & L.FW_F_EEPROM_DEFAULTS
    assert sb.stop() == 0
    image = bytearray(ee.read_bytes())
    assert len(image) == 1024 and image[:2] == b"SS"

    sb, rig = boot()                    # a new power-on with the saved EEPROM
    with rig:
        s = rig.status()
        assert not s["flags"] & L.FW_F_EEPROM_DEFAULTS and s["reset_cause"] & L.FW_RESET_POWER_ON
        got = rig.params()
        assert got["TIMEOUT_MS"] == tmo == 1234.0 and got["SPEED_KP"] == kp
        assert {k: v for k, v in got.items() if k not in ("TIMEOUT_MS", "SPEED_KP")} == \
            {k: v for k, v in defaults.items() if k not in ("TIMEOUT_MS", "SPEED_KP")}
    assert sb.stop() == 0
    assert ee.read_bytes() == bytes(image)

    image[8] ^= 0x01                    # one bit in the stored values
    ee.write_bytes(bytes(image))
    sb, rig = boot()
    with rig:
        assert rig.status()["flags"] & L.FW_F_EEPROM_DEFAULTS
        assert rig.params() == defaults
    assert sb.stop() == 0
