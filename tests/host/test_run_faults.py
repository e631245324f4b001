"""`stickslip run` when things go wrong around it, against the simulated board with
the virtual rig and the real CLI in its own process: the host killed (SIGKILL) at
random moments, the board resetting mid-run, a board that lost its saved
parameters, a parameter set the board refuses.

Truth comes from outside the host: the plant's state (simboard --truth), the
board's own clock (SimBoard.board_seconds) and the recording on disk.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stickslip import protocol as P
from stickslip import recorder, simboard
from stickslip.rig import FirmwareError, Rig

L = P.lib
ROOT = simboard.REPO
WDT_ELF = ROOT / "out" / "firmware" / "rig_wdt_test.elf"   # hangs once at 3 s
RUN = [sys.executable, "-m", "stickslip.cli", "run"]


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    assert simboard.available() and WDT_ELF.exists(), "run `make firmware simboard` first"


def _experiment(tmp_path: Path, seconds: float, flush_s: float = 0.1, extra: str = "") -> Path:
    exp = tmp_path / "exp.toml"
    exp.write_text(f"rate_hz = 1000\nflush_interval_s = {flush_s}\n{extra}[[steps]]\n"
                   f"duration_s = {seconds}\nspeed_rpm = 40\nforce_n = 2\n")
    return exp


class _Cli:
    """`stickslip run` in its own process, its stderr followed line by line."""

    def __init__(self, args: list[str]) -> None:
        self.p = subprocess.Popen(RUN + args, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=lambda: self.lines.extend(
            iter(self.p.stderr.readline, "")), daemon=True)   # type: ignore[union-attr]
        self._t.start()

    def wait_for(self, text: str, count: int = 1, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while sum(text in line for line in self.lines) < count:
            assert self.p.poll() is None, self.err
            assert time.monotonic() < end, self.err
            time.sleep(0.01)

    def finish(self, timeout: float = 60.0) -> int:
        self.p.wait(timeout)
        self._t.join(10)
        return self.p.returncode

    @property
    def err(self) -> str:
        return "".join(self.lines)


def _truth(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


#: How far the recording may end before a kill beyond the flush interval: the
#: link's latency and the host reading behind the board (an idle machine: up to
#: 10 ms; the 2-core CI machine running the suite: 180 ms seen). A recorder
#: flushing once a second would lose up to a second.
LAG_S = 0.4


def test_sigkill_of_the_host_loses_at_most_a_flush_interval_and_the_board_stops(
        tmp_path: Path) -> None:
    """Three runs, each killed at a random moment: every recording loads (no
    footer), its rows are complete and end at most one flush interval (plus the
    link's latency and how far the host lags the board on a loaded machine:
    LAG_S) before the kill; the board, silent host, turns the motor off
    TIMEOUT_MS after the last command."""
    flush = 0.1
    exp = _experiment(tmp_path, 60, flush)
    truth = tmp_path / "truth.csv"
    rng = random.Random(20261217)
    kills = []
    with simboard.SimBoard(options=["--rig", "--quiet", "--realtime", "--truth", str(truth)],
                           calibrated=True) as sb:
        for k in range(3):
            out = tmp_path / f"rec{k}"
            cli = _Cli([str(exp), "--port", sb.port, "--out", str(out)])
            try:
                cli.wait_for("step 1/1")
                time.sleep(rng.uniform(0.8, 2.5))
                t_kill = sb.board_seconds()
                os.kill(cli.p.pid, signal.SIGKILL)
            finally:
                if cli.p.poll() is None:
                    cli.p.kill()
            assert cli.finish() == -signal.SIGKILL
            r = recorder.load(out)
            assert r.footer is None and len(r.data) > 100
            steps = r["step"].astype(np.int64)
            assert np.all(np.diff(steps) == 1)                  # complete rows, none lost inside
            lost_s = t_kill - int(r["t_us"][-1]) * 1e-6
            kills.append((t_kill, lost_s))
            time.sleep(0.8)                                     # > TIMEOUT_MS: the board stops
        with Rig(sb.port, board_clock=sb.board_seconds) as rig:
            assert rig.status()["flags"] & L.FW_F_TIMEOUT
            t_end = sb.board_seconds()
    tr = _truth(truth)
    timeout_s = P.param("TIMEOUT_MS").default / 1000
    for t_kill, lost_s in kills:
        print(f"killed at board time {t_kill:.3f} s: the recording ends {1e3 * lost_s:.0f} ms "
              f"before (flush interval {1e3 * flush:.0f} ms)")
        assert -0.01 <= lost_s <= flush + LAG_S, lost_s
        # the last command (a keep-alive) came at most 0.1 s before the kill
        running = (tr["t_s"] > t_kill - 0.1) & (tr["t_s"] < t_kill)
        stopped = (tr["t_s"] > t_kill + timeout_s + 0.01) & (tr["t_s"] < t_kill + 0.7)
        assert np.all(tr["duty_fwd"][running] > 0) and np.all(tr["duty_fwd"][stopped] == 0)
        off = tr["t_s"][(tr["t_s"] > t_kill) & (tr["duty_fwd"] == 0)][0]
        print(f"  motor off {1e3 * (off - t_kill):.0f} ms after the kill (TIMEOUT_MS "
              f"{1e3 * timeout_s:.0f})")
        assert timeout_s - 0.25 <= off - t_kill <= timeout_s + 0.01   # keep-alives: every 0.1 s
    assert t_end > kills[-1][0]


def test_a_board_reset_mid_run_is_named_with_its_cause(tmp_path: Path) -> None:
    """The board's watchdog resets it 3 s after boot, in the middle of the run:
    the run ends at once with exit 1 and says the board restarted and why; the
    recording keeps what came before and its footer says so."""
    exp = _experiment(tmp_path, 20)
    out = tmp_path / "rec"
    with simboard.SimBoard(WDT_ELF, options=["--rig", "--quiet", "--realtime"],
                           calibrated=True) as sb:
        cli = _Cli([str(exp), "--port", sb.port, "--out", str(out)])
        rc = cli.finish(timeout=60)
    assert rc == 1, cli.err
    assert "BoardResetError" in cli.err and "FW_RESET_WATCHDOG" in cli.err, cli.err
    r = recorder.load(out)
    assert r.footer is not None and "restarted" in r.footer["reason"]
    assert 0 < len(r.data) < 2000


def test_a_board_on_its_eeprom_defaults_needs_an_explicit_flag(tmp_path: Path) -> None:
    exp = _experiment(tmp_path, 0.5)
    with simboard.SimBoard(options=["--rig", "--quiet", "--realtime"]) as sb:  # blank EEPROM
        cli = _Cli([str(exp), "--port", sb.port, "--out", str(tmp_path / "refused")])
        assert cli.finish() == 2
        assert "EEPROM defaults" in cli.err and "--allow-defaults" in cli.err
        assert not (tmp_path / "refused").exists()
        with Rig(sb.port) as rig:                        # nothing moved
            assert rig.status()["mode"] == L.FW_MODE_IDLE
        cli = _Cli([str(exp), "--port", sb.port, "--out", str(tmp_path / "ran"),
                    "--allow-defaults"])
        assert cli.finish() == 0, cli.err
        assert "warning" in cli.err and "EEPROM defaults" in cli.err
    r = recorder.load(tmp_path / "ran")
    assert r.complete and r.header["meta"]["board_status_at_start"]["flags"] & \
        L.FW_F_EEPROM_DEFAULTS


def test_a_parameter_set_is_applied_whole_or_not_at_all(tmp_path: Path) -> None:
    """SERVO_MIN_US = 2100 with SERVO_MAX_US = 2400 is consistent only together
    (the board's maximum is 2000 until then): applied. A set in the wrong order
    (each value in its own range) is refused before anything runs, and the board
    itself applies none of it."""
    good = _experiment(tmp_path, 0.3, extra="[params]\nSERVO_MIN_US = 2100\n"
                                             "SERVO_MAX_US = 2400\nSPEED_KP = 0.005\n")
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("SERVO_MIN_US = 2100", "SERVO_MIN_US = 1000")
                   .replace("SERVO_MAX_US = 2400", "SERVO_MAX_US = 900")
                   .replace("SPEED_KP = 0.005", "SPEED_KP = 0.009"))
    with simboard.SimBoard(options=["--rig", "--quiet", "--realtime"], calibrated=True) as sb:
        cli = _Cli([str(good), "--port", sb.port, "--out", str(tmp_path / "ok")])
        assert cli.finish() == 0, cli.err
        r = recorder.load(tmp_path / "ok")
        assert (r.header["params"]["SERVO_MIN_US"], r.header["params"]["SERVO_MAX_US"],
                r.header["params"]["SPEED_KP"]) == (2100.0, 2400.0, 0.005)
        with Rig(sb.port) as rig:
            before = rig.params()
        cli = _Cli([str(bad), "--port", sb.port, "--out", str(tmp_path / "refused")])
        assert cli.finish() == 2        # caught before anything runs
        assert "SERVO_MIN_US = 1000 > SERVO_MAX_US = 900" in cli.err, cli.err
        assert not (tmp_path / "refused").exists()
        with Rig(sb.port) as rig:
            assert rig.params() == before
            # the board's own check of the same set: all or nothing
            with pytest.raises(FirmwareError, match="SERVO_MIN_US.*allowed 500 .. 900"):
                rig.set_params({"SPEED_KP": 0.009, "SERVO_MIN_US": 1000, "SERVO_MAX_US": 900})
            assert rig.params() == before


def test_a_run_through_a_lossy_link_completes_and_counts_every_lost_frame(
        tmp_path: Path) -> None:
    """60 s of board time through the fault relay with a bit-error rate of 1e-3
    both ways (a third of the telemetry frames and a tenth of the commands
    damaged): the run completes; no damaged command passed its CRC (so none
    could be acted on); every frame the board found damaged is one the relay
    damaged; the host's count of lost telemetry is the relay's, frame for frame.
    The board runs flat out (about 3x real time): its host-silence timeout is
    raised so that the test is about the link, not about the host's pace."""
    from stickslip.faultlink import FaultRelay, Faults

    exp = _experiment(tmp_path, 60, extra="[params]\nTIMEOUT_MS = 5000\n")
    out = tmp_path / "rec"
    with simboard.SimBoard(options=["--rig", "--quiet"], calibrated=True) as sb:
        with FaultRelay(sb.port, down=Faults(ber=1e-3), up=Faults(ber=1e-3), seed=13,
                        keep_lost=100_000) as relay:
            cli = _Cli([str(exp), "--port", relay.port, "--out", str(out), "--timeout", "0.5"])
            rc = cli.finish(timeout=300)
            fl = relay.stats()
            lost_up = relay.lost_packets("up")
        with Rig(sb.port, board_clock=sb.board_seconds) as rig:   # not through the relay
            board = rig.status()
    assert rc == 0, cli.err[-3000:]
    r = recorder.load(out)
    assert r.complete
    summ = r.footer["summary"]
    steps = r["step"].astype(np.int64)
    lost_inside = sorted(p.step for p in lost_up
                         if p.kind == "telemetry" and steps[0] < p.step < steps[-1])
    down, up = fl["down"], fl["up"]
    print(f"BER 1e-3 both ways, 60 s: commands {down['sent']['total']} sent, "
          f"{down['lost']['total']} damaged, {down['corrupted_valid']} damaged but valid; "
          f"telemetry {up['sent']['telemetry']} sent, {len(lost_inside)} lost inside the "
          f"recording, host counted {summ['losses']['lost']}; retries "
          f"{summ['link']['retries']}, keep-alives lost {summ['keepalives_lost']}")
    assert down["corrupted_valid"] == 0 and up["corrupted_valid"] == 0
    assert down["lost"]["total"] > 5 and summ["link"]["retries"] > 0
    assert board["rx_errors"] == down["bad_frames"] + down["crc_errors"]
    assert summ["losses"]["seq_lost"] == summ["losses"]["step_lost"] == len(lost_inside)
    assert sorted(set(range(steps[0], steps[-1] + 1)) - set(steps.tolist())) == lost_inside
    assert summ["losses"]["lost"] == len(lost_inside) > 5000
    # the rest were lost at the ends, where a loss shows no gap: the frames just before
    # the first one recorded and just after the last
    tele = [p.step for p in lost_up if p.kind == "telemetry"]
    assert len(tele) == up["lost"]["telemetry"]
    before = sorted(x for x in tele if x < steps[0])
    after = sorted(x for x in tele if x > steps[-1])
    assert before == list(range(steps[0] - len(before), steps[0]))
    assert after == list(range(steps[-1] + 1, steps[-1] + 1 + len(after)))
    assert len(before) + len(after) + len(lost_inside) == len(tele)


def test_a_run_on_a_loaded_machine_completes(tmp_path: Path) -> None:
    """Six busy processes on the machine's cores (a load average of about 7 on
    two), a 5 s run on the simulated board paced to the wall clock: it falls
    behind, the link's timeouts follow its clock, the run completes with no frame
    lost and no safety trip."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(6)]
    try:
        exp = _experiment(tmp_path, 5)
        cli = _Cli([str(exp), "--sim", "--out", str(tmp_path / "rec")])
        rc = cli.finish(timeout=120)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert rc == 0, cli.err
    r = recorder.load(tmp_path / "rec")
    s = r.footer["summary"]
    assert r.complete and s["losses"]["lost"] == 0
    assert s["flagged_frames"]["FW_F_TIMEOUT"] == 0 and s["link"]["timeouts"] == 0
    print(f"loaded machine: {len(r.data)} frames, retries {s['link']['retries']}, "
          f"keep-alives lost {s['keepalives_lost']}")
