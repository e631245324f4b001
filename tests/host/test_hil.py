"""HIL end to end: the HIL image on the simulated board steps a sim_c model, the
host replays the inputs the board reports (sim_c float, double reference) and
judges every comparison (stickslip.hil).

The runs are flat out (the simulated board is faster than real time); the
schedule is counted in model steps, so nothing depends on host timing except
the link-latency numbers. `make test` builds out/firmware/hil.elf,
hil_perturbed.elf (main stiffness x 1.01) and out/bin/simboard first.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip import experiment as X
from stickslip import hil as H
from stickslip import protocol as P
from stickslip import simboard
from stickslip.rig import Rig

L = P.lib
FW = simboard.REPO / "out" / "firmware"
HIL_ELF = FW / "hil.elf"
PERTURBED_ELF = FW / "hil_perturbed.elf"


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    for f in (HIL_ELF, PERTURBED_ELF):
        assert f.exists(), f"{f} missing: run `make firmware simboard`"


def scenario(model: str, steps: list[dict], *, step_rate: int = 1000, rate: int = 250,
             checks: int = 12, n_dof: int | None = None) -> X.Experiment:
    hil = {"model": model, "step_rate_hz": step_rate, "one_step_checks": checks}
    if n_dof is not None:
        hil["n_dof"] = n_dof
    return X.parse({"rate_hz": rate, "mode": "hil", "hil": hil, "steps": steps}, "test")


# the rig model sticks from about 0.8 s after the brake closes, period 0.26 s
RIG_STICKSLIP = [{"duration_s": 0.3, "duty": 0.3, "force_n": 0.5},
                 {"duration_s": 3.7, "duty": 0.3, "force_n": 10.0}]


def run_on(elf: Path, exp: X.Experiment, *options: str) -> tuple[H.HilRun, list[str]]:
    with simboard.SimBoard(elf, options=["--quiet", *options]) as sb:
        with Rig(sb.port, timeout=2.0) as rig:
            run = H.run_scenario(rig, exp)
    return run, sb.log


def verdict(c: H.Comparison, start: str) -> H.Verdict:
    found = [v for v in c.verdicts if v.name.startswith(start)]
    assert len(found) == 1, [v.name for v in c.verdicts]
    return found[0]


def show(c: H.Comparison) -> None:
    for v in c.verdicts:
        print(f"{v.mark:4} {v.name}: {v.value} [{v.tolerance}]")


def test_rig_model_on_the_board_passes_every_comparison() -> None:
    run, _ = run_on(HIL_ELF, scenario("rig", RIG_STICKSLIP))
    c = H.compare(run)
    show(c)
    assert c.passed
    assert verdict(c, "one step").passed and len(c.one_step_err) == 12
    assert verdict(c, "statistics of the last set-point (double").passed
    assert run.losses["lost"] == 0 and len(run.frames) >= 4 * 250 - 2
    # the run did stick and slip, so the comparisons saw both regimes
    assert c.summary["board"].stick_fraction > 0.02 and c.summary["board"].severity > 0.5


def test_nds_string_streams_its_state_in_chunks_and_agrees() -> None:
    steps = [{"duration_s": 1.0, "speed_rpm": 60.0, "force_n": 60e3},
             {"duration_s": 2.0, "speed_rpm": 40.0, "force_n": 120e3}]
    with simboard.SimBoard(HIL_ELF, options=["--quiet"]) as sb, Rig(sb.port, timeout=2.0) as rig:
        # the board says how many inertias it can take
        hb = H.HilBoard(rig)
        rig.set_mode("hil")
        with pytest.raises(Exception, match="FW_E_RANGE") as e:
            hb.configure("dsn", 250, 64)
        n_max = int(e.value.hi)
        assert n_max >= 6
        run = H.run_scenario(rig, scenario("dsn", steps, step_rate=250, rate=250, checks=6,
                                           n_dof=n_max))
    c = H.compare(run)
    show(c)
    assert c.passed
    nx = 2 * n_max + 4
    _, have = H.board_x(np.sort(run.frames, order="step"), nx)
    assert nx > L.FW_HIL_TLM_X and have.any(axis=0).all()       # chunks cover all of x
    assert run.one_step[0][0].x.size == nx                       # the state read whole


def test_a_board_with_one_perturbed_parameter_is_caught() -> None:
    run, _ = run_on(PERTURBED_ELF, scenario("rig", RIG_STICKSLIP))
    c = H.compare(run)
    show(c)
    assert not c.passed
    assert verdict(c, "one step").passed is False
    assert verdict(c, "trajectory, first 2 s (host sim_c float").passed is False
    assert verdict(c, "telemetry frames lost").passed        # the link itself was clean


def test_lost_bytes_are_counted_as_lost_frames_never_filled_in() -> None:
    exp = scenario("rig", RIG_STICKSLIP, checks=3)
    run, log = run_on(HIL_ELF, exp, "--drop-tx-byte-every", "37",
                      "--fault-msg", f"0x{L.FW_MSG_HIL_TELEMETRY:02x}")
    hit = [ln for ln in log if re.match(r"simboard: link fault: lost a byte of frame", ln)]
    assert len(hit) > 10
    c = H.compare(run)
    show(c)
    lost = verdict(c, "telemetry frames lost")
    assert lost.passed is False and run.losses["lost"] == len(hit)
    steps = np.sort(run.frames["step"])
    stride = 1000 // 250
    assert np.sum(np.diff(steps) // stride - 1) == len(hit)     # gaps, not filled-in frames
    # what did arrive still agrees with the host
    assert verdict(c, "trajectory, first 2 s (host sim_c float").passed and verdict(c, "one step").passed


def test_the_rig_image_is_not_taken_for_an_hil_board() -> None:
    with simboard.SimBoard(options=["--rig", "--quiet"]) as sb, Rig(sb.port, timeout=2.0) as rig:
        with pytest.raises(H.HilError, match="hil.hex"):
            H.HilBoard(rig)
        with pytest.raises(Exception, match="FW_E_STATE"):
            rig.command(L.FW_CMD_HIL_RUN, bytes(4))


def test_cli_runs_a_scenario_and_writes_the_report(tmp_path: Path) -> None:
    # the statistics compare the last set-point's second half: 4 s leaves 8 stick-slip
    # cycles of the settled limit cycle (board vs reference amplitude 4.25 vs 4.25 rad/s in
    # three runs); with 1.7 s the half still held the growing onset (once 3.45 vs 3.65)
    f = tmp_path / "s.toml"
    f.write_text('rate_hz = 250\nmode = "hil"\n[hil]\nmodel = "rig"\nstep_rate_hz = 1000\n'
                 'one_step_checks = 4\n[[steps]]\nduration_s = 0.3\nduty = 0.3\nforce_n = 0.5\n'
                 '[[steps]]\nduration_s = 4.0\nduty = 0.3\nforce_n = 10.0\n')
    out = tmp_path / "rep"
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "hil", str(f), "--sim", "--fast",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "PASS: report" in p.stdout
    rep = (out / "report.md").read_text()
    assert "| PASS | one step from the board's state" in rep
    for png in ("overlay.png", "error.png", "timing.png"):
        assert (out / png).stat().st_size > 10_000


def test_bad_scenarios_are_rejected_before_anything_runs(tmp_path: Path) -> None:
    with pytest.raises(X.ExperimentError, match=r"steps\[0\]: hil.model = 'ds2' needs speed_rpm"):
        scenario("ds2", [{"duration_s": 1.0, "duty": 0.3, "force_n": 1e3}])
    exp = scenario("rig", [{"duration_s": 1.0, "duty": 0.3, "force_n": 2.0},
                           {"duration_s": 1.0, "duty": 0.3, "force_n": 500.0}])
    with pytest.raises(X.ExperimentError, match=r"steps\[1\].*normal.*500"):
        H.check_scenario(exp)
    f = tmp_path / "bad.toml"
    f.write_text('rate_hz = 300\nmode = "hil"\n[hil]\nmodel = "rig"\nstep_rate_hz = 1000\n'
                 '[[steps]]\nduration_s = 1\nduty = 0.3\nforce_n = 1\n')
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "hil", str(f), "--sim"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "rate_hz = 300: allowed a divisor of hil.step_rate_hz" in p.stderr
