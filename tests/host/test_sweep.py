"""Sweep experiments (stickslip.sweep, `stickslip sweep`): the file format's errors,
the physics a host sweep finds (stick-slip on the right side of the boundary, the
up/down jump), resume after an interrupt, parallel == serial, and a short sweep on
the simulated board."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stickslip import cli, simboard
from stickslip import sweep as S

RIG_FORCE = """
model = "rig"
direction = "up"
start = "rest"
settle_s = 8.0
dwell_s = 4.0
[axes]
speed_rpm = 55.0
force_n = [2.0, 4.0, 12.0, 20.0]
"""

# 4 lines x 2 branches x 20 points, short windows: long enough (~2 s on 2 cores) to be
# interrupted midway, with state carried within each line
RESUMABLE = """
model = "rig"
direction = "up-down"
settle_s = 2.0
dwell_s = 1.0
swept = "force_n"
[axes]
speed_rpm = [50.0, 60.0, 70.0, 80.0]
force_n = {from = 2.0, to = 20.0, points = 20}
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _points(out: Path) -> dict[str, tuple[dict, dict[str, np.ndarray]]]:
    return {p.stem: S.load_point(p) for p in sorted((out / S.POINTS_DIR).glob("*.npz"))}


def _assert_same_results(a: Path, b: Path) -> None:
    pa, pb = _points(a), _points(b)
    assert sorted(pa) == sorted(pb)
    for key, (meta, arrays) in pa.items():
        meta_b, arrays_b = pb[key]
        assert meta == meta_b, key
        assert sorted(arrays) == sorted(arrays_b), key
        for name, v in arrays.items():
            assert np.array_equal(v, arrays_b[name]), (key, name)


def _by_value(out: Path, axis: str, direction: str = "up") -> dict[float, dict]:
    return {p[axis]: p for p in S.load_index(out)["points"] if p["direction"] == direction}


# ---- format --------------------------------------------------------------------


GOOD = {"model": "rig", "settle_s": 1.0, "dwell_s": 1.0,
        "axes": {"speed_rpm": 55.0, "force_n": [1.0, 2.0]}}


@pytest.mark.parametrize("change, expect", [
    ({"model": "lathe"}, "model = 'lathe': allowed one of rig, ds2, dsn"),
    ({"direction": "sideways"}, "direction = 'sideways': allowed one of up, down, up-down"),
    ({"settle_s": -1}, "settle_s = -1: allowed a number > 0"),
    ({"dwell_s": "long"}, "dwell_s = 'long': allowed a number > 0"),
    ({"repeats": 0}, "repeats = 0: allowed an integer 1..100"),
    ({"record_rate_hz": 300}, "record_rate_hz = 300: allowed an integer divisor of 1000"),
    ({"axes": {"speed_rpm": 55.0}}, "axes.force_n is missing"),
    ({"axes": {"speed_rpm": 55.0, "force_n": [1.0, -2.0]}},
     "axes.force_n = [1.0, -2.0]: allowed values >= 0 N"),
    ({"axes": {"speed_rpm": {"from": 50, "to": 60, "points": 1}, "force_n": 1.0}},
     "axes.speed_rpm.points = 1: allowed an integer 2.."),
    ({"axes": {"speed_rpm": 55.0, "wob_n": 1e5}}, "axes.wob_n = 100000.0: unknown axis for "
                                                  "model = 'rig'; allowed: speed_rpm, force_n"),
    ({"axes": {"speed_rpm": [50.0, 60.0], "force_n": [1.0, 2.0]}}, "swept is missing"),
    ({"axes": {"speed_rpm": 55.0, "force_n": [1.0, 99.0]}},
     "axes.force_n = 99: allowed 0..30 N"),
    ({"start": "rest", "direction": "up-down"}, "direction = \"up-down\" with start = \"rest\""),
    ({"host": {"h_s": 3e-4}}, "host.h_s = 0.0003: allowed a step that divides the 1 ms"),
    ({"host": {"n_dof": 15}}, "host.n_dof = 15: only for model = \"dsn\""),
    ({"params": {"SPEED_KP": 5.0}}, "params.SPEED_KP = 5.0: allowed 0..1"),
    ({"colour": "red"}, "colour = 'red': unknown field"),
])
def test_errors_name_the_field_the_value_and_what_is_allowed(change: dict, expect: str) -> None:
    with pytest.raises(S.SweepError) as e:
        S.parse({**GOOD, **change})
    assert expect in str(e.value)


def test_every_problem_is_reported_at_once() -> None:
    with pytest.raises(S.SweepError) as e:
        S.parse({**GOOD, "settle_s": 0, "repeats": 1.5, "direction": "x"})
    assert len(e.value.problems) == 3, e.value.problems


def test_good_file_plans_branches_with_the_state_carried(tmp_path: Path) -> None:
    sw = S.load(_write(tmp_path, RESUMABLE))
    chains = sw.chains()
    assert len(chains) == 4 and all(len(c) == 40 for c in chains)
    up, down = chains[0][:20], chains[0][20:]
    assert [sp.load for sp in up] == sorted(sp.load for sp in up)
    assert [sp.load for sp in down] == [sp.load for sp in up][::-1]
    assert {sp.speed_rpm for sp in chains[2]} == {70.0}


def test_a_bad_file_is_rejected_before_anything_runs(tmp_path: Path) -> None:
    bad = _write(tmp_path, RIG_FORCE.replace("force_n = [2.0", "force_n = [-2.0"))
    out = tmp_path / "out"
    t0 = time.monotonic()
    for target in (["--host"], ["--sim"]):   # --sim: no simulated board is started
        assert cli.main(["sweep", str(bad), *target, "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 5.0
    assert not out.exists()


# ---- physics ----------------------------------------------------------------------


def test_host_sweep_finds_stick_slip_above_the_force_boundary(tmp_path: Path) -> None:
    """Rig at 55 RPM from rest: smooth sliding at light pad forces, stick-slip (the
    rotor stops, severity ~1) at heavy ones; the PI holds the motor speed."""
    out = tmp_path / "out"
    S.run_host(S.load(_write(tmp_path, RIG_FORCE)), out, jobs=2)
    pts = _by_value(out, "force_n")
    for f in (2.0, 4.0):
        assert not pts[f]["stick_slip"] and pts[f]["severity"] < 0.1, pts[f]
    for f in (12.0, 20.0):
        assert pts[f]["stick_slip"] and pts[f]["severity"] > 0.95, pts[f]
        assert 0.05 < pts[f]["stick_fraction"] < 0.5
        assert 0.2 < pts[f]["period_s"] < 0.3
    assert pts[20.0]["stick_fraction"] > pts[12.0]["stick_fraction"]
    for p in pts.values():
        assert abs(p["drive_mean_rpm"] - 55.0) < 0.2
    meta, arrays = S.load_point(out / S.POINTS_DIR / "L000-B00-P0003.npz")
    assert meta["force_n"] == 20.0
    # bifurcation samples: one maximum and one (stuck) minimum per cycle
    assert abs(arrays["maxima"].size - meta["n_cycles"]) <= 1
    assert np.all(arrays["minima"] < 0.05)
    assert arrays["poincare"].size >= meta["n_cycles"]


def test_drill_string_map_sticks_at_low_speed_and_high_weight_on_bit(tmp_path: Path) -> None:
    doc = {"model": "ds2", "start": "rest", "settle_s": 60.0, "dwell_s": 30.0,
           "record_rate_hz": 100, "swept": "speed_rpm",
           "axes": {"speed_rpm": [40.0, 140.0], "wob_n": [50e3, 170e3]}}
    out = tmp_path / "out"
    S.run_host(S.parse(doc), out, jobs=2)
    stick = {(p["speed_rpm"], p["wob_n"]): p["stick_slip"] for p in S.load_index(out)["points"]}
    assert stick == {(40.0, 50e3): True, (140.0, 50e3): False,
                     (40.0, 170e3): True, (140.0, 170e3): False}


def test_up_down_sweep_shows_the_jump_and_carries_the_state(tmp_path: Path) -> None:
    """Rig at 7.5 N: stick-slip at 50 and, going up, still at 65 RPM; coming down from
    smooth rotation at 100 RPM the rotor keeps sliding at 65 RPM (hysteresis)."""
    doc = {"model": "rig", "direction": "up-down", "settle_s": 10.0, "dwell_s": 4.0,
           "axes": {"speed_rpm": [50.0, 65.0, 100.0], "force_n": 7.5}}
    out = tmp_path / "out"
    sw = S.parse(doc)
    S.run_host(sw, out)
    up, down = _by_value(out, "speed_rpm", "up"), _by_value(out, "speed_rpm", "down")
    assert up[65.0]["stick_slip"] and up[65.0]["severity"] > 0.95
    assert not down[65.0]["stick_slip"] and down[65.0]["severity"] < 0.1
    assert not up[100.0]["stick_slip"] and not down[100.0]["stick_slip"]
    assert up[50.0]["stick_slip"]
    # the down branch continues the up branch's run: one model clock, no restart
    chain = sw.chains()[0]
    last_up, first_down = (S.load_point(S.point_path(out, sp))[1] for sp in chain[2:4])
    period = 1.0 / sw.record_rate_hz
    assert first_down["t"][0] == pytest.approx(last_up["t"][-1] + sw.settle_s + period)
    assert first_down["t"][0] > 2 * (sw.settle_s + sw.dwell_s)


# ---- resume, parallel -------------------------------------------------------------


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """RESUMABLE run once, uninterrupted, on 2 processes: (sweep file, results)."""
    d = tmp_path_factory.mktemp("reference")
    f = _write(d, RESUMABLE)
    r = S.run_host(S.load(f), d / "out", jobs=2)
    assert r.complete and len(r.computed) == r.planned == 160
    return f, d / "out"


def test_parallel_equals_serial(reference_run: tuple[Path, Path], tmp_path: Path) -> None:
    f, ref = reference_run
    sw = S.load(f)
    sw.speed_rpm = sw.speed_rpm[:2]     # two lines are enough to interleave
    serial = tmp_path / "serial"
    S.run_host(sw, serial, jobs=1)
    pa = _points(ref)
    for key, (meta, arrays) in _points(serial).items():
        assert meta == pa[key][0]
        for name, v in arrays.items():
            assert np.array_equal(v, pa[key][1][name]), (key, name)


def test_resume_after_a_stop_computes_only_the_missing_set_points(
        reference_run: tuple[Path, Path], tmp_path: Path) -> None:
    f, ref = reference_run
    sw = S.load(f)
    out = tmp_path / "out"
    first = S.run_host(sw, out, jobs=2, max_points=25)
    assert not first.complete and not S.load_index(out)["complete"]
    kept = {p.name: p.stat().st_mtime_ns for p in (out / S.POINTS_DIR).glob("*.npz")}
    assert 25 <= len(kept) < 160
    with pytest.raises(S.SweepError, match="--resume"):
        S.run_host(sw, out)                   # not without --resume
    second = S.run_host(sw, out, jobs=2, resume=True)
    assert second.complete and second.skipped == len(kept)
    assert sorted(second.computed) == sorted(
        sp.key for c in sw.chains() for sp in c if f"{sp.key}.npz" not in kept)
    for name, mtime in kept.items():          # finished set-points are not redone
        assert (out / S.POINTS_DIR / name).stat().st_mtime_ns == mtime
    _assert_same_results(out, ref)


def test_ctrl_c_then_resume_gives_the_uninterrupted_results(
        reference_run: tuple[Path, Path], tmp_path: Path) -> None:
    f, ref = reference_run
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "stickslip.cli", "sweep", str(f), "--host", "--out", str(out),
           "--jobs", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    index = out / S.INDEX
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if index.exists():
            try:
                if json.loads(index.read_text())["done"] >= 3:
                    break
            except (json.JSONDecodeError, KeyError):
                pass
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    done = len(list((out / S.POINTS_DIR).glob("*.npz")))
    assert 3 <= done < 160
    assert not list((out / S.POINTS_DIR).glob("*.tmp"))
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"{160 - done} set-points computed, {done} kept" in res.stdout
    _assert_same_results(out, ref)


def test_a_changed_sweep_file_does_not_mix_results(reference_run: tuple[Path, Path],
                                                   tmp_path: Path) -> None:
    f, ref = reference_run
    changed = _write(tmp_path, f.read_text().replace("dwell_s = 1.0", "dwell_s = 1.5"))
    out = tmp_path / "out"
    S.run_host(S.load(f), out, max_points=2, jobs=1)
    assert cli.main(["sweep", str(changed), "--host", "--out", str(out), "--resume"]) == 2
    with pytest.raises(S.SweepError, match="sha256"):
        S.run_host(S.load(changed), out, resume=True)
    assert len(list((out / S.POINTS_DIR).glob("*.npz"))) == 2


# ---- board ------------------------------------------------------------------------


def test_short_sweep_on_the_simulated_board(tmp_path: Path) -> None:
    """Two set-points on the firmware + virtual rig (real time, ~10 s): smooth at 3 N,
    stick-slip at 20 N, the speed PI holding 55 RPM; results stored like the host's."""
    assert simboard.available(), "simulated board not built: run `make firmware simboard`"
    f = _write(tmp_path, """
model = "rig"
direction = "up"
settle_s = 2.0
dwell_s = 1.5
record_rate_hz = 500
[axes]
speed_rpm = 55.0
force_n = [3.0, 20.0]
""")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(f), "--sim", "--out", str(out)]) == 0
    idx = S.load_index(out)
    assert idx["complete"] and (out / "recording" / "footer.json").exists()
    pts = _by_value(out, "force_n")
    assert not pts[3.0]["stick_slip"] and pts[3.0]["severity"] < 0.1
    assert pts[20.0]["stick_slip"] and pts[20.0]["severity"] > 0.9
    assert 0.1 < pts[20.0]["stick_fraction"] < 0.35
    for p in pts.values():
        assert abs(p["drive_mean_rpm"] - 55.0) < 1.5
    meta, arrays = S.load_point(out / S.POINTS_DIR / "L000-B00-P0001.npz")
    assert arrays["t"].size == 750 and arrays["stuck"].any()


def test_every_sweep_file_in_experiments_loads_and_the_limit_cycles_sweep_says_what_readme_quotes(
        tmp_path: Path) -> None:
    """The repository's sweep files are valid; the README's rig limit-cycle row is the
    diagonal of experiments/sweep_rig_limit_cycles.toml."""
    exp = Path(__file__).resolve().parents[2] / "experiments"
    files = sorted(exp.glob("sweep_*.toml"))
    assert len(files) >= 7
    for f in files:
        S.load(f)
    assert cli.main(["sweep", str(exp / "sweep_rig_limit_cycles.toml"), "--host",
                     "--out", str(tmp_path)]) == 0
    sev = {(p["speed_rpm"], p["force_n"]): p["severity"] for p in S.load_index(tmp_path)["points"]}
    assert sev[(54.5, 4.5)] < 0.1                         # steady rotation
    assert sev[(84.0, 15.0)] > 1.0 and sev[(122.0, 25.0)] > 1.0   # stick-slip cycles
