"""Recordings from another rig (stickslip.gap_io): a virtual-rig recording
written as CSV in other units reads back as the GapRun of the direct path;
the diagnose CLI on CSV files; bad maps and files are refused by name.

The unit factors here are written from their definitions, independently of
gap_io.UNITS, so that a wrong factor there fails the comparison.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from host_helpers import write_recording

from stickslip import cli
from stickslip import gap_blind as B
from stickslip import gap_io as I
from stickslip import gap_rig as GR
from stickslip import recorder
from stickslip.virtual_rig import VirtualRig

ROOT = Path(__file__).resolve().parents[2]
RATE = 1000.0
LBF = 0.45359237 * 9.80665         # N: the pound (kg) times standard gravity
RPM = 2.0 * math.pi / 60.0         # rad/s
DEG = math.pi / 180.0              # rad
# (duration s, duty, force N) per segment: short runs keep the diagnosis fast
PLANS = [[(1.0, 0.5, 4.0), (1.1, 0.3, 10.0)], [(1.0, 0.7, 2.0), (1.1, 0.35, 12.0)],
         [(1.0, 0.4, 6.0), (1.1, 0.3, 9.0)]]


def _record(path: Path, plan: list[tuple[float, float, float]], seed: int) -> None:
    """A virtual-rig run (force sensor 20 ms late) as `stickslip run` records it."""
    vr = VirtualRig(effects=B.NOISE.format(seed=seed)
                    + "[sensor_delay]\nenabled = true\ndelay = 0.02\n")
    n = [int(d * RATE) for d, _, _ in plan]
    duty = np.concatenate([np.full(k, u) for k, (_, u, _) in zip(n, plan)])
    servo = np.concatenate([np.full(k, vr.servo_us_for(f)) for k, (_, _, f) in zip(n, plan)])
    write_recording(path, vr.run(np.round(duty * 32767) / 32767, servo, RATE), plan,
                    firmware_order=True)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("recordings")
    paths = [root / f"rec{i}" for i in range(len(PLANS))]
    for i, (p, plan) in enumerate(zip(paths, PLANS)):
        _record(p, plan, i + 1)
    return paths


def _write_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    np.savetxt(path, np.column_stack(list(cols.values())), fmt="%.17g", delimiter=",",
               header=",".join(cols), comments="")


def _assert_same(run: I.GapRun, direct: I.GapRun, rows: slice = slice(None),
                 not_logged: tuple[str, ...] = ()) -> None:
    """Equal within a conversion's rounding (the speeds: differences of angles
    of up to some 100 rad); ``not_logged``: signals the CSV does not have."""
    assert run.rate_hz == pytest.approx(direct.rate_hz, rel=1e-12)
    for part in ("inputs", "outputs", "signals"):
        got, want = getattr(run, part), getattr(direct, part)
        want = {k: v for k, v in want.items() if k not in not_logged}
        assert set(got) == set(want), part
        for k in want:
            np.testing.assert_allclose(got[k], want[k][rows], rtol=1e-10, atol=1e-9,
                                       err_msg=f"{part} {k}")
    assert set(run.noise) == set(direct.noise)
    for k, sd in direct.noise.items():
        assert run.noise[k] == pytest.approx(sd, rel=1e-12), f"noise {k}"


def test_export_reads_back_as_the_recording(recordings: list[Path], tmp_path: Path) -> None:
    rec = recorder.load(recordings[0])
    direct = GR.run_from_recording("rec0", rec)
    m = I.export_csv(recordings[0], tmp_path / "rec0.csv")
    run = I.read_csv(tmp_path / "rec0.csv", I.load_map(m))
    assert run.name == "rec0"
    _assert_same(run, direct)
    # time, counts, inputs and the reading go through exactly
    assert run.rate_hz == direct.rate_hz and run.noise == direct.noise
    np.testing.assert_array_equal(run.outputs["force"], direct.outputs["force"])


def test_other_units_angles(recordings: list[Path], tmp_path: Path) -> None:
    """ms, %, kN, angles in deg and rev (both speeds derived), force in lbf."""
    rec = recorder.load(recordings[1])
    direct = GR.run_from_recording("r", rec)
    cpr = 2048
    # the run takes each row's counts from the next row (gap_rig.run_from_recording)
    th_m = (rec.data["count_motor"][1:] + 0.5) * (360.0 / cpr)
    _write_csv(tmp_path / "r.csv", {
        "t_ms": rec.data["t_us"][:direct.n] / 1000.0, "duty_pct": direct.inputs["duty"] * 100.0,
        "fcmd_kN": direct.inputs["force_cmd"] / 1000.0, "mot_deg": th_m,
        "rot_rev": direct.signals["theta_rotor1"] / (2 * math.pi),
        "load_lbf": direct.outputs["force"] / LBF})
    sd_f = direct.noise["force"] / LBF
    (tmp_path / "m.toml").write_text(f"""
[time]
column = "t_ms"
unit = "ms"
[channels.duty]
column = "duty_pct"
unit = "%"
[channels.force_cmd]
column = "fcmd_kN"
unit = "kN"
[channels.theta_motor]
column = "mot_deg"
unit = "deg"
resolution = {360.0 / cpr!r}
[channels.theta_rotor1]
column = "rot_rev"
unit = "rev"
resolution = {1.0 / cpr!r}
[channels.force]
column = "load_lbf"
unit = "lbf"
noise_sd = {sd_f!r}
""")
    _assert_same(I.read_csv(tmp_path / "r.csv", I.load_map(tmp_path / "m.toml")), direct)


def test_other_units_speeds(recordings: list[Path], tmp_path: Path) -> None:
    """A declared rate, speeds in rpm and deg/s (no angle derivation), the angle
    in counts with a scale, force in kgf: from the first full speed window on."""
    rec = recorder.load(recordings[2])
    direct = GR.run_from_recording("r", rec)
    k = slice(GR.WINDOW, None)
    _write_csv(tmp_path / "r.csv", {
        "duty": direct.inputs["duty"][k], "fcmd": direct.inputs["force_cmd"][k],
        "wm_rpm": direct.outputs["w_motor"][k] / RPM,
        "wr_degs": direct.outputs["w_rotor1"][k] / DEG,
        "half_counts": 2.0 * rec.data["count_rotor"][1:][k],       # a x8 count logged as x4
        "load_kgf": direct.outputs["force"][k] / 9.80665})
    (tmp_path / "m.toml").write_text(f"""
[time]
rate_hz = {direct.rate_hz!r}
[channels.duty]
column = "duty"
unit = "1"
[channels.force_cmd]
column = "fcmd"
unit = "N"
[channels.w_motor]
column = "wm_rpm"
unit = "rpm"
noise_sd = {direct.noise["w_motor"] / RPM!r}
[channels.w_rotor1]
column = "wr_degs"
unit = "deg/s"
noise_sd = {direct.noise["w_rotor1"] / DEG!r}
[channels.theta_rotor1]
column = "half_counts"
unit = "count"
cpr = 2048
scale = 0.5
offset = 0.5
[channels.force]
column = "load_kgf"
unit = "kgf"
noise_sd = {direct.noise["force"] / 9.80665!r}
""")
    _assert_same(I.read_csv(tmp_path / "r.csv", I.load_map(tmp_path / "m.toml")), direct, k,
                 not_logged=("theta_motor",))


def test_the_example_map_reads_its_log(tmp_path: Path) -> None:
    """docs/examples/foreign_map.toml on a log with its columns (time jittered 1.5 %)."""
    n = 30
    t = np.arange(n) + np.where(np.arange(n) % 3 == 1, 0.015, 0.0)
    _write_csv(tmp_path / "log.csv", {
        "time_ms": t, "pwm_pct": np.full(n, 35.0), "brake_set_lbf": np.full(n, 2.0),
        "motor_rpm": np.full(n, 120.0), "rotor_counts": np.arange(n) * 8.0,
        "load_g": np.full(n, 900.0), "unused": np.zeros(n)})
    run = I.read_csv(tmp_path / "log.csv",
                     I.load_map(ROOT / "docs" / "examples" / "foreign_map.toml"))
    assert run.inputs["duty"] == pytest.approx(0.35)
    assert run.inputs["force_cmd"] == pytest.approx(2.0 * LBF)
    assert run.outputs["w_motor"] == pytest.approx(120.0 * RPM)
    assert run.outputs["w_rotor1"][GR.WINDOW:] == pytest.approx(8 / 4096 * 2 * math.pi * 1000,
                                                                rel=0.02)
    assert run.signals["theta_rotor1"][1] == pytest.approx(8.5 / 4096 * 2 * math.pi)
    assert run.outputs["force"] == pytest.approx(0.9 * 9.80665)
    assert run.noise["force"] == pytest.approx(math.hypot(0.002, 0.001 / math.sqrt(12)) * 9.80665)
    assert run.noise["w_motor"] == pytest.approx(math.hypot(0.8, 1 / math.sqrt(12)) * RPM)


def test_diagnose_cli_on_csv(recordings: list[Path], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    csv_dir = tmp_path / "csv"
    assert cli.main(["diagnose", "--export-csv", *map(str, recordings),
                     "--out", str(csv_dir)]) == 0
    csvs = [csv_dir / f"{p.name}.csv" for p in recordings]
    maps = [p.with_suffix(".toml") for p in csvs]
    keep = {"sensor_delay"}
    out = tmp_path / "diag"
    rc = cli.main(["diagnose", "--csv", *map(str, csvs), "--map", *map(str, maps),
                   "--holdout", "rec1", "--exclude",
                   *[e.name for e in GR.library() if e.name not in keep], "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    text = (out / "report.md").read_text()
    assert "## Which" in text and "sensor_delay" in text
    # the holdout goes by file stem, as with recording directories by name
    capsys.readouterr()
    assert cli.main(["diagnose", "--csv", *map(str, csvs), "--map", str(maps[0]),
                     "--holdout", "nope", "--out", str(out)]) == 2
    assert "holdout" in capsys.readouterr().err


GOOD_MAP = """[time]
column = "t_ms"
unit = "ms"
[channels.duty]
column = "duty"
unit = "1"
[channels.force_cmd]
column = "fcmd"
unit = "N"
[channels.w_motor]
column = "wm"
unit = "rpm"
[channels.theta_rotor1]
column = "th"
unit = "deg"
resolution = 0.2
[channels.force]
column = "f"
unit = "N"
"""


DEG_ANGLE = 'unit = "deg"\nresolution = 0.2'


def _good_csv(n: int = 40) -> list[str]:
    lines = ["t_ms,duty,fcmd,wm,th,f"]
    lines += [f"{i:.1f},0.3,5,{100 + i},{3.0 * i},{4.9 + 0.01 * (i % 3)}" for i in range(n)]
    return lines


# (what is changed, map text, csv lines, the words the message must have)
BAD = {
    "unknown unit": (GOOD_MAP.replace('"rpm"', '"rpn"'), _good_csv(),
                     ["channels.w_motor.unit", "'rpn'", "unknown unit", "rpm", "rad/s"]),
    "unit of another quantity": (GOOD_MAP.replace('unit = "rpm"', 'unit = "deg"'), _good_csv(),
                                 ["channels.w_motor.unit", "a unit of angle", "rpm"]),
    "unknown channel": (GOOD_MAP + '[channels.torque]\ncolumn = "f"\nunit = "N"\n', _good_csv(),
                        ["channels.torque", "not a channel", "w_rotor1"]),
    "missing output": (GOOD_MAP.replace('[channels.w_motor]\ncolumn = "wm"\nunit = "rpm"\n', ""),
                       _good_csv(), ["channels.w_motor", "missing", "theta_motor"]),
    "count without cpr": (GOOD_MAP.replace('unit = "deg"\nresolution = 0.2', 'unit = "count"'),
                          _good_csv(), ["channels.theta_rotor1.cpr", "missing"]),
    "derived speed without resolution": (
        GOOD_MAP.replace('[channels.w_motor]\ncolumn = "wm"\nunit = "rpm"',
                         '[channels.theta_motor]\ncolumn = "th"\nunit = "deg"'),
        _good_csv(), ["channels.theta_motor.resolution", "missing"]),
    "missing column": (GOOD_MAP.replace('"wm"', '"w_mot"'), _good_csv(),
                       ["column 'w_mot'", "channels.w_motor.column", "not in the header"]),
    "NaN row": (GOOD_MAP, [*_good_csv()[:8], "7.0,0.3,5,107,21.0,nan", *_good_csv()[9:]],
                ["line 9", "column 'f'", "'nan'"]),
    "empty cell": (GOOD_MAP, [*_good_csv()[:5], "4.0,0.3,,104,12.0,4.9", *_good_csv()[6:]],
                   ["line 6", "column 'fcmd'", "not a number"]),
    "short row": (GOOD_MAP, [*_good_csv()[:5], "4.0,0.3,5", *_good_csv()[6:]],
                  ["line 6", "3 fields"]),
    "non-monotonic time": (GOOD_MAP, [*_good_csv()[:11], "3.0,0.3,5,110,30.0,4.9",
                                      *_good_csv()[12:]],
                           ["line 12", "time column 't_ms'", "not increasing"]),
    "non-uniform time": (GOOD_MAP, [*_good_csv()[:11], "9.5,0.3,5,110,30.0,4.9",
                                    *_good_csv()[12:]],
                         ["line 12", "time column 't_ms'", "uniform", "tolerance"]),
    "duty out of range": (GOOD_MAP, [*_good_csv()[:3], "2.0,30,5,102,6.0,4.9",
                                     *_good_csv()[4:]],
                          ["line 4", "column 'duty' = 30", "outside -1..1", "channels.duty.unit"]),
    "bad TOML": ("[time\n", _good_csv(), ["not valid TOML"]),
    # numbers outside a plausible range: a wrong unit or a typo, not a sensor
    "absurd cpr": (GOOD_MAP.replace(DEG_ANGLE, 'unit = "count"\ncpr = 1e300'), _good_csv(),
                   ["channels.theta_rotor1.cpr = 1e+300",
                    "allowed 1..1e+07 counts per revolution"]),
    "zero cpr": (GOOD_MAP.replace(DEG_ANGLE, 'unit = "count"\ncpr = 0.5'), _good_csv(),
                 ["channels.theta_rotor1.cpr = 0.5", "allowed 1..1e+07"]),
    "absurd scale": (GOOD_MAP.replace('unit = "rpm"', 'unit = "rpm"\nscale = -1e300'), _good_csv(),
                     ["channels.w_motor.scale = -1e+300", "1e-09 <= |scale| <= 1e+09"]),
    "zero scale": (GOOD_MAP.replace('unit = "rpm"', 'unit = "rpm"\nscale = 0'), _good_csv(),
                   ["channels.w_motor.scale = 0", "1e-09 <= |scale| <= 1e+09"]),
    "absurd offset": (GOOD_MAP.replace('unit = "rpm"', 'unit = "rpm"\noffset = 1e300'), _good_csv(),
                      ["channels.w_motor.offset = 1e+300", "allowed -1e+09..1e+09"]),
    "absurd noise": (GOOD_MAP.replace('unit = "rpm"', 'unit = "rpm"\nnoise_sd = 1e9'), _good_csv(),
                     ["channels.w_motor.noise_sd = 1000000000", "rpm (up to 1000 in SI for a "
                                                                "speed)"]),
    "absurd resolution": (GOOD_MAP.replace("resolution = 0.2", "resolution = 1e-300"), _good_csv(),
                          ["channels.theta_rotor1.resolution = 1e-300", "deg"]),
    "absurd rate": (GOOD_MAP.replace('column = "t_ms"\nunit = "ms"', "rate_hz = 1e9"), _good_csv(),
                    ["time.rate_hz = 1000000000.0", "allowed 0.1..1e+06 Hz"]),
    "absurd tolerance": (GOOD_MAP.replace('unit = "ms"', 'unit = "ms"\ntolerance = 3'), _good_csv(),
                         ["time.tolerance = 3", "allowed 1e-06..0.5"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_refused_by_name(case: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    text, lines, words = BAD[case]
    (tmp_path / "m.toml").write_text(text)
    for name in ("a", "b"):
        (tmp_path / f"{name}.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(I.CsvRunError) as e:
        I.read_csv(tmp_path / "a.csv", I.load_map(tmp_path / "m.toml"))
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    capsys.readouterr()
    rc = cli.main(["diagnose", "--csv", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                   "--map", str(tmp_path / "m.toml"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


def test_runs_too_short_for_the_diagnosis_are_refused(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """A 10-row CSV run and 1 s recordings: the diagnosis needs 2 s (four restart
    windows) and 200 samples."""
    (tmp_path / "m.toml").write_text(GOOD_MAP)
    for name in ("a", "b"):
        (tmp_path / f"{name}.csv").write_text("\n".join(_good_csv(10)) + "\n")
    out = tmp_path / "out"
    assert cli.main(["diagnose", "--csv", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                     "--map", str(tmp_path / "m.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'a.csv'}: too short for the diagnosis: 10 samples = 0.01 s" in err
    assert "allowed at least 2 s (4 restart windows of 0.5 s) and at least 200 samples" in err
    recs = [tmp_path / f"rec{i}" for i in range(2)]
    for i, p in enumerate(recs):
        _record(p, [(0.5, 0.5, 4.0), (0.5, 0.3, 10.0)], i + 1)
    assert cli.main(["diagnose", *map(str, recs), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{recs[0]}: too short for the diagnosis: 999 samples = 0.999 s at 1000 Hz" in err
    assert not out.exists()


def test_the_good_input_of_those_cases_reads(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text(GOOD_MAP)
    (tmp_path / "a.csv").write_text("\n".join(_good_csv()) + "\n\n")   # blank lines hold nothing
    run = I.read_csv(tmp_path / "a.csv", I.load_map(tmp_path / "m.toml"))
    assert run.n == 40 and run.rate_hz == pytest.approx(1000.0)
    assert run.outputs["w_motor"][3] == pytest.approx(103 * RPM)
    assert run.signals["theta_rotor1"][2] == pytest.approx(6.0 * DEG)
    # w_rotor1 from the angle: 3 deg per ms; its noise from the 0.2 deg step
    assert run.outputs["w_rotor1"][GR.WINDOW:] == pytest.approx(3000.0 * DEG)
    assert run.noise == {"w_rotor1": pytest.approx(0.2 * DEG / math.sqrt(6) * 1000 / GR.WINDOW)}


def test_arguments_that_do_not_go_together(recordings: list[Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["--csv", "a.csv", "b.csv"], "--map"),
                        ([str(recordings[0]), str(recordings[1]), "--map", "m.toml"],
                         "--map goes with --csv"),
                        ([str(recordings[0]), "--csv", "a.csv", "--map", "m.toml"],
                         "no RECORDING"),
                        (["--blind", "--export-csv", str(recordings[0])], "no --blind"),
                        (["--csv", "x/a.csv", "y/a.csv", "--map", "m.toml"], "two files named"),
                        (["--csv", "a.csv", "b.csv", "--map", "1.toml", "2.toml", "3.toml"],
                         "3 maps for 2 CSV files"),
                        ([str(recordings[0]), str(recordings[1]), "--sequence", "-1"],
                         "--sequence: rest between runs = -1.0 s: allowed 0..1e6 s")):
        capsys.readouterr()
        assert cli.main(["diagnose", *argv, "--out", str(tmp_path / "o")]) == 2, argv
        assert words in capsys.readouterr().err, argv
