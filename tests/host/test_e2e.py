"""End to end against the simulated board (out/bin/simboard running
out/firmware/rig.elf, UART on a pty): the host code is the same as for a real
port; only the fixture knows it is a simulator (stickslip.simboard).

`make test` builds the simulator and the firmware first; without them these
tests fail (they are never skipped).
"""

from __future__ import annotations

import random
import time

import numpy as np
import pytest

from stickslip import protocol as P
from stickslip import simboard
from stickslip.rig import FirmwareError, Rig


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
