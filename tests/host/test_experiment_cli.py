"""Experiment-file validation (errors name field, value, what is allowed; nothing
runs) and the board CLI: --help, exit codes, flash command, status and run
against the fake board on a pty."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stickslip import cli
from stickslip import experiment as X

GOOD = """
rate_hz = 500
flush_interval_s = 0.05
[params]
SPEED_KP = 0.005
[[steps]]
duration_s = 0.4
speed_rpm = 55.0
force_n = 7.5
[[steps]]
duration_s = 0.3
duty = -0.25
force_n = 0
"""


def _write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file(tmp_path: Path) -> None:
    e = X.load(_write(tmp_path, GOOD))
    assert e.rate_hz == 500 and e.mode == "rig" and len(e.steps) == 2
    assert e.steps[1].duty == -0.25 and e.steps[1].speed_rpm is None
    assert e.params == {"SPEED_KP": 0.005} and e.duration_s == pytest.approx(0.7)
    j = X.load(_write(tmp_path, json.dumps(
        {"rate_hz": 10, "steps": [{"duration_s": 1, "speed_rpm": 10, "force_n": 1}]}), "e.json"))
    assert j.steps[0].speed_rpm == 10.0


@pytest.mark.parametrize("doc, expect", [
    ({"steps": [{"duration_s": 1, "speed_rpm": 1, "force_n": 0}]}, "rate_hz is missing"),
    ({"rate_hz": 0, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]},
     "rate_hz = 0: allowed an integer 1..1000"),
    ({"rate_hz": 2.5, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]}, "rate_hz = 2.5"),
    ({"rate_hz": 10, "steps": []}, "steps = []: allowed a non-empty list"),
    ({"rate_hz": 10, "steps": [{"duration_s": 1, "duty": 1.5, "force_n": 0}]},
     "steps[0].duty = 1.5: allowed a number -1..1"),
    ({"rate_hz": 10, "steps": [{"duration_s": -1, "duty": 0, "force_n": 0}]},
     "steps[0].duration_s = -1: allowed a number > 0"),
    ({"rate_hz": 10, "steps": [{"duration_s": 1, "duty": 0, "speed_rpm": 3, "force_n": 0}]},
     "allowed exactly one of speed_rpm (RPM) or duty (-1..1)"),
    ({"rate_hz": 10, "steps": [{"duration_s": 1, "duty": 0}]},
     "steps[0].force_n = None: allowed a number >= 0"),
    ({"rate_hz": 10, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0, "rpm": 4}]},
     "steps[0].rpm = 4: unknown field"),
    ({"rate_hz": 10, "mode": "turbo", "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]},
     "mode = 'turbo': allowed one of idle, rig, hil"),
    ({"rate_hz": 10, "params": {"SPEED_KP": 5}, "steps": [{"duration_s": 1, "duty": 0,
                                                          "force_n": 0}]},
     "params.SPEED_KP = 5: allowed 0..1 duty/RPM"),
    ({"rate_hz": 10, "params": {"KP": 5}, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]},
     "params.KP = 5: unknown parameter"),
    # what the board would refuse once running: a rate that does not divide the
    # control rate, set-points in idle mode; and steps the host cannot time
    ({"rate_hz": 7, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]},
     "rate_hz = 7: allowed a divisor of 1000: 1, 2, 4, 5, 8, 10, 20, 25, 40, 50, 100, 125, 200, "
     "250, 500, 1000"),
    ({"rate_hz": 10, "mode": "idle", "steps": [{"duration_s": 1, "duty": 0, "force_n": 0}]},
     "mode = 'idle': allowed 'rig' for set-point steps (idle turns everything off)"),
    ({"rate_hz": 10, "steps": [{"duration_s": 1, "duty": 0, "force_n": 0},
                               {"duration_s": 0.05, "duty": 0, "force_n": 0}]},
     "steps[1].duration_s = 0.05: allowed >= 0.1 s: the host applies each set-point over the "
     "serial link, 1-16 ms per command on a real USB port; shorter steps would be stretched"),
    ({"rate_hz": 250, "mode": "hil", "hil": {"model": "rig", "step_rate_hz": 1000},
      "steps": [{"duration_s": 0.099, "duty": 0.3, "force_n": 1}]},
     "steps[0].duration_s = 0.099: allowed >= 0.1 s"),
])
def test_bad_documents_name_field_value_and_allowed(doc: dict, expect: str) -> None:
    with pytest.raises(X.ExperimentError) as ei:
        X.parse(doc, "f.toml")
    assert expect in str(ei.value)


def test_the_limits_themselves_are_allowed() -> None:
    for rate in (1, 8, 125, 1000):
        assert X.parse({"rate_hz": rate, "steps": [{"duration_s": 0.1, "duty": 0,
                                                    "force_n": 0}]}).rate_hz == rate
    hil = X.parse({"rate_hz": 250, "mode": "hil", "hil": {"model": "rig", "step_rate_hz": 1000},
                   "steps": [{"duration_s": 0.1, "duty": 0.3, "force_n": 1}]})
    assert hil.mode == "hil" and hil.steps[0].duration_s == 0.1


def test_all_problems_reported_at_once() -> None:
    with pytest.raises(X.ExperimentError) as ei:
        X.parse({"rate_hz": 0, "steps": [{"duration_s": 0, "duty": 2, "force_n": -1}]}, "f")
    assert len(ei.value.problems) == 4


def test_board_limits_checked_before_running() -> None:
    e = X.parse({"rate_hz": 10, "steps": [{"duration_s": 1, "speed_rpm": 400, "force_n": 50}]})
    with pytest.raises(X.ExperimentError, match="(?s)OVERSPEED_RPM = 300.*MAX_FORCE = 30"):
        e.check_against_board({"OVERSPEED_RPM": 300.0, "MAX_FORCE": 30.0})


def test_unparsable_file(tmp_path: Path) -> None:
    with pytest.raises(X.ExperimentError, match="not valid TOML"):
        X.load(_write(tmp_path, "rate_hz = = 3"))
    with pytest.raises(X.ExperimentError, match="cannot read"):
        X.load(tmp_path / "missing.toml")


# ---- CLI ------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "stickslip.cli", *args], capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize("sub", [[], ["simulate"], ["flash"], ["status"], ["run"], ["plot"]])
def test_help(sub: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ei:
        cli.main([*sub, "--help"])
    assert ei.value.code == 0 and "usage: stickslip" in capsys.readouterr().out


def test_help_as_a_program() -> None:
    r = _cli("run", "--help")
    assert r.returncode == 0 and "experiment" in r.stdout
    r = _cli("frobnicate")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_usage_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ei:
        cli.main(["flash"])                        # --port missing (argparse)
    assert ei.value.code == 2 and "--port" in capsys.readouterr().err
    assert cli.main(["status"]) == 2
    assert "give --port PORT" in capsys.readouterr().err
    bad = _write(tmp_path, "rate_hz = 5000\n[[steps]]\nduration_s = 1\nduty = 3\nforce_n = 0\n")
    assert cli.main(["run", str(bad), "--port", "/dev/null-nothing"]) == 2
    err = capsys.readouterr().err
    assert "rate_hz = 5000: allowed an integer 1..1000" in err
    assert "steps[0].duty = 3: allowed a number -1..1" in err
    assert cli.main(["run", str(_write(tmp_path, GOOD, "g.toml")), "--check"]) == 0


def test_flash_prints_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["flash", "--port", "/dev/ttyACM0", "--hex", "fw.hex", "--dry-run"]) == 0
    assert capsys.readouterr().out.strip() == (
        "avrdude -p m328p -c arduino -b 115200 -P /dev/ttyACM0 -D -U flash:w:fw.hex:i")
    assert cli.main(["flash", "--port", "/dev/ttyACM0", "--hex", str(tmp_path / "no.hex")]) == 2
    assert "hex file not found" in capsys.readouterr().err


def test_status_no_board_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["status", "--port", "/dev/does-not-exist"]) == 1
    assert "cannot open /dev/does-not-exist" in capsys.readouterr().err


