"""The link between board and host misbehaving, against the real simulated board:
simboard's fault injection (--drop-tx-frame-every, --corrupt-tx-every, --fault-msg;
hil/board/README.md) drops or corrupts frames the firmware sent, at the pty bridge,
as a bad USB cable would. The host code is the normal Link/Rig/CLI.

Exact checks: simboard logs every frame it dropped or corrupted (as the firmware
sent it) and a summary at exit; the host must count each one as lost (and each
corrupted one as a CRC error), deliver none of them and fill nothing in. Also: a
dropped reply is retried as the same frame and acted on once; command seqs run 1..255; a pty with
no board behind it gives the clear timeout error; Ctrl-C during `stickslip run`
exits 130 with the recording closed and the board stopped.

Robust under load: boards paced to the wall clock (--realtime), waits are on
conditions with generous deadlines.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stickslip import cli, recorder
from stickslip import protocol as P
from stickslip import simboard
from stickslip.hil import HilBoard
from stickslip.link import Link, LinkTimeout
from stickslip.rig import Rig

L = P.lib
HIL_ELF = simboard.REPO / "out" / "firmware" / "hil.elf"
TELEMETRY = f"0x{L.FW_MSG_TELEMETRY:02x}"


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    assert simboard.available(), "simulated board not built: run `make firmware simboard`"


def _faults(log: list[str]) -> tuple[dict[str, list[P.Packet]], dict[str, int]]:
    """The frames simboard dropped / corrupted (decoded as the firmware sent
    them) and its exit summary."""
    frames: dict[str, list[P.Packet]] = {"dropped": [], "corrupted": []}
    summary: dict[str, int] = {}
    for line in log:
        m = re.match(r"simboard: link fault: (dropped|corrupted) frame \d+: ([0-9a-f]+)$", line)
        if m:
            pk = P.FrameSplitter().feed(bytes.fromhex(m.group(2)))
            assert len(pk) == 1, line
            frames[m.group(1)].append(pk[0])
        m = re.match(r"simboard: link faults: (\d+) frames sent by the firmware, (\d+) counted, "
                     r"(\d+) dropped, (\d+) corrupted, (\d+) lost a byte$", line)
        if m:
            summary = dict(zip(("sent", "counted", "dropped", "corrupted", "lost_byte"),
                               map(int, m.groups())))
    assert summary, f"no link-fault summary from simboard: {log[-5:]}"
    assert summary["dropped"] == len(frames["dropped"]), summary
    assert summary["corrupted"] == len(frames["corrupted"]), summary
    return frames, summary


def _steps(pkts: list[P.Packet]) -> list[int]:
    assert all(p.id == L.FW_MSG_TELEMETRY for p in pkts)
    return [int(s) for s in P.telemetry_array([p.payload for p in pkts])["step"]]


def _stream_with_faults(options: list[str], n_frames: int = 1500):
    sb = simboard.SimBoard(options=["--quiet", "--realtime", "--fault-msg", TELEMETRY, *options])
    with sb:
        with Rig(sb.port, timeout=2.0) as rig:
            tel = rig.stream(1000, n_frames=n_frames, timeout_s=60)
            st = rig.status()
            stats = rig.link.stats
    frames, summary = _faults(sb.log)   # the board has exited: its summary is complete
    assert st["tx_dropped"] == 0 and st["rx_errors"] == 0   # the firmware lost nothing itself
    return tel, stats, frames, summary


def test_every_dropped_telemetry_frame_is_counted_as_lost() -> None:
    tel, stats, frames, summary = _stream_with_faults(["--drop-tx-frame-every", "37"])
    got = [int(s) for s in tel.data["step"]]
    dropped = _steps(frames["dropped"])
    # every telemetry frame the firmware sent was either delivered or dropped
    assert summary["counted"] == len(got) + len(dropped) and summary["corrupted"] == 0
    inside = [s for s in dropped if got[0] < s < got[-1]]  # a drop at an end is no gap
    assert len(inside) >= 30
    assert tel.lost["seq_lost"] == tel.lost["step_lost"] == tel.lost["lost"] == len(inside)
    assert stats.telemetry_lost == len(inside) and stats.telemetry == len(got)
    # nothing interpolated: the delivered steps are exactly the sent ones minus the drops
    assert tel.lost["stride"] == 1 and tel.lost["irregular"] == 0
    assert sorted(got + inside) == list(range(got[0], got[-1] + 1))
    assert not set(got) & set(dropped)
    assert stats.crc_errors == 0 and stats.bad_frames == 0 and stats.timeouts == 0


def test_corrupted_frames_are_crc_errors_and_never_delivered() -> None:
    tel, stats, frames, summary = _stream_with_faults(["--corrupt-tx-every", "29"])
    got = [int(s) for s in tel.data["step"]]
    bad = _steps(frames["corrupted"])
    assert summary["counted"] == len(got) + len(bad) and summary["dropped"] == 0
    assert len(bad) >= 40
    assert stats.crc_errors == len(bad) and stats.bad_frames == 0   # each one caught, once
    assert not set(got) & set(bad)                                 # none delivered
    inside = [s for s in bad if got[0] < s < got[-1]]
    assert tel.lost["seq_lost"] == tel.lost["step_lost"] == tel.lost["lost"] == len(inside)
    assert sorted(got + inside) == list(range(got[0], got[-1] + 1))
    assert len(tel) == stats.telemetry == len(got) and stats.bad_replies == 0


def test_drop_and_corrupt_together() -> None:
    tel, stats, frames, summary = _stream_with_faults(
        ["--drop-tx-frame-every", "50", "--corrupt-tx-every", "23"], n_frames=1200)
    got = [int(s) for s in tel.data["step"]]
    dropped, bad = _steps(frames["dropped"]), _steps(frames["corrupted"])
    assert summary["counted"] == len(got) + len(dropped) + len(bad)
    assert stats.crc_errors == len(bad)
    inside = [s for s in dropped + bad if got[0] < s < got[-1]]
    assert tel.lost["lost"] == len(inside) and sorted(got + inside) == list(
        range(got[0], got[-1] + 1))


def test_lost_replies_are_retried_and_a_command_acts_once() -> None:
    """Every 2nd frame the board sends is lost (no --fault-msg: replies too). The
    HIL image's HIL_RUN n is not idempotent (n more steps each time): a request
    whose reply was lost is sent again as the same frame, the board answers the
    repeat without running again, so the model ends exactly at the sum of the
    runs asked for. Every lost reply is one counted retry; without retries the
    request times out (counted)."""
    sb = simboard.SimBoard(HIL_ELF, options=["--quiet", "--realtime",
                                             "--drop-tx-frame-every", "2"])
    with sb, Rig(sb.port, timeout=0.3, board_clock=sb.board_seconds, boot_timeout=10) as rig:
        hil = HilBoard(rig)
        rig.set_param("TIMEOUT_MS", 60000)
        hil.configure("rig", 1000)
        rig.set_mode("hil")
        for _ in range(10):
            hil.run(25)
            hil.wait_paused()
        assert hil.state().step == 250
        st = rig.status()
        stats = rig.link.stats
        timed_out = 0
        for _ in range(8):
            try:
                rig.ping(retries=0)
            except LinkTimeout:
                timed_out += 1
    frames, summary = _faults(sb.log)
    lost_replies = [p for p in frames["dropped"] if p.id in (L.FW_MSG_ACK, L.FW_MSG_NACK)]
    lost_runs = [p for p in lost_replies if p.payload[0] == L.FW_CMD_HIL_RUN]
    assert lost_runs, "no HIL_RUN reply was lost: the test shows nothing"
    assert stats.retries == stats.retried_requests == len(lost_replies) - timed_out
    assert st["repeats"] >= len(lost_runs)
    assert timed_out >= 1 and stats.timeouts == timed_out
    assert stats.retries > 0 and summary["dropped"] == len(frames["dropped"])


def test_timeouts_follow_the_board_clock_when_it_falls_behind() -> None:
    """The simulated board stopped for 1.5 s of wall time (as a loaded machine
    starves it): its clock stands still, so a 0.3 s reply timeout on the board's
    clock has not passed and the request is answered once it runs again; on the
    wall clock alone it would have failed."""
    with simboard.SimBoard(options=["--quiet", "--realtime"]) as sb:
        assert sb.proc is not None
        with Rig(sb.port, timeout=0.3, board_clock=sb.board_seconds) as rig:
            for clocked in (True, False):
                os.kill(sb.proc.pid, signal.SIGSTOP)
                resume = threading.Timer(1.5, os.kill, (sb.proc.pid, signal.SIGCONT))
                resume.start()
                t0 = time.monotonic()
                try:
                    if clocked:
                        rig.ping(retries=0)
                        assert time.monotonic() - t0 > 1.4
                    else:
                        rig.link.board_clock = None
                        with pytest.raises(LinkTimeout):
                            rig.ping(retries=0)
                finally:
                    resume.join()
            rig.link.board_clock = sb.board_seconds
            rig.ping()
            assert rig.link.stats.timeouts == 1


def test_a_repeat_is_a_repeat_only_right_after_its_frame() -> None:
    """The same state-changing frame twice in a row is a repeat (fw_status.repeats);
    after another frame, or after more than TIMEOUT_MS of silence, it is a new
    command again, also 65.5 s later, when the board's 16-bit record of the time
    has wrapped (a fuzzer found that one)."""
    with simboard.SimBoard(options=["--quiet"]) as sb, \
            Rig(sb.port, timeout=2.0, board_clock=sb.board_seconds) as rig:
        rig.set_param("TIMEOUT_MS", 60000)
        frame = P.encode_frame(L.FW_CMD_SET_MODE, 200, bytes([L.FW_MODE_IDLE]))

        def send_and_wait() -> None:
            n = rig.link.stats.unmatched_replies
            rig.link.write_raw(frame)
            end = time.monotonic() + 10
            while rig.link.stats.unmatched_replies == n:
                assert time.monotonic() < end
                time.sleep(0.001)

        send_and_wait()
        send_and_wait()
        assert rig.status()["repeats"] == 1
        send_and_wait()                       # after STATUS: a new command
        t0 = sb.board_seconds()
        while sb.board_seconds() - t0 < 65.6:  # silent, 65.6 s of board time (flat out)
            time.sleep(0.05)
        send_and_wait()
        assert rig.status()["repeats"] == 1


def test_seqs_skip_zero_and_late_replies_are_unmatched() -> None:
    with simboard.SimBoard(options=["--quiet", "--realtime"]) as sb, \
            Link(sb.port, timeout=2.0) as link:
        seqs = [link.request(L.FW_CMD_PING).seq for _ in range(300)]
        assert 0 not in seqs and len(set(seqs)) == 255
        link.send(L.FW_CMD_PING, 77)   # nobody waits for its reply
        deadline = time.monotonic() + 10
        while link.stats.unmatched_replies == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.stats.unmatched_replies == 1 and link.stats.timeouts == 0


def test_a_port_with_no_board_times_out_clearly(capsys: pytest.CaptureFixture[str]) -> None:
    master, slave = os.openpty()
    try:
        name = os.ttyname(slave)
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match=rf"no answer from a board on {name} within 1 s"):
            Rig(name, boot_timeout=1.0)
        assert time.monotonic() - t0 < 10
        assert cli.main(["status", "--port", name]) == 1
        err = capsys.readouterr().err
        assert f"LinkTimeout: no answer from a board on {name} within" in err
    finally:
        os.close(master)
        os.close(slave)


def test_ctrl_c_during_run_closes_the_recording_and_stops_the_board(tmp_path: Path) -> None:
    exp = tmp_path / "long.toml"
    exp.write_text("rate_hz = 1000\nflush_interval_s = 0.05\n[[steps]]\n"
                   "duration_s = 60\nspeed_rpm = 30\nforce_n = 1\n")
    out = tmp_path / "rec"
    with simboard.SimBoard(options=["--rig", "--quiet", "--realtime"], calibrated=True) as sb:
        p = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "run", str(exp), "--port",
                              sb.port, "--out", str(out)], stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(iter(p.stderr.readline, "")),
                                  daemon=True)
        reader.start()
        try:
            # two progress lines of step 1: running, with >= 1 s of board time recorded
            deadline = time.monotonic() + 60
            while sum("step 1/1" in l for l in lines) < 2:
                assert p.poll() is None, "".join(lines)
                assert time.monotonic() < deadline, "".join(lines)
                time.sleep(0.05)
            p.send_signal(signal.SIGINT)
            p.wait(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
        reader.join(10)
        err = "".join(lines)
        assert p.returncode == 130, err
        assert "interrupted" in err
        # the board was stopped by the CLI on its way out, not by the host-silence timeout
        with Rig(sb.port, timeout=2.0) as rig:
            s = rig.status()
        assert s["speed_setpoint_rpm"] == 0.0 and s["force_setpoint_n"] == 0.0
        assert not s["flags"] & (L.FW_F_STREAMING | L.FW_F_TIMEOUT | L.FW_F_SPEED_LOOP), s
    r = recorder.load(out)
    assert r.footer is not None and r.footer["reason"] == "interrupted"
    assert len(r.data) >= 900
    summ = r.footer["summary"]
    assert summ["losses"]["lost"] == 0 and "stop_error" not in summ, (summ["losses"], summ["link"])
    assert summ["board_status"]["speed_setpoint_rpm"] == 0.0
    assert [e["kind"] for e in r.events][-1] == "stop"
    assert np.any(r.data["flags"] & L.FW_F_SPEED_LOOP)   # it was running when interrupted
