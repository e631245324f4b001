"""`stickslip plot` on a short real recording: the firmware on the simulated board
with the virtual rig (`stickslip run --sim`, paced to the wall clock, ~3 s), then
the figure and the metrics; a directory that is not a recording exits 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stickslip import cli, simboard

EXPERIMENT = """\
rate_hz = 1000
[[steps]]
duration_s = 0.5
speed_rpm = 55
force_n = 3
[[steps]]
duration_s = 2.5
speed_rpm = 55
force_n = 20
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    assert simboard.available(), "simulated board not built: run `make firmware simboard`"
    d = tmp_path_factory.mktemp("plot")
    exp = d / "e.toml"
    exp.write_text(EXPERIMENT)
    assert cli.main(["run", str(exp), "--sim", "--out", str(d / "rec")]) == 0
    return d / "rec"


def test_plot_writes_png_and_metrics(recording: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "fig" / "r.png"
    capsys.readouterr()
    assert cli.main(["plot", str(recording), "--out", str(png), "--json"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    out = capsys.readouterr().out
    m = json.loads(next(line for line in out.splitlines() if line.startswith("{")))
    assert m["setpoint"]["speed_rpm"] == 55 and m["setpoint"]["force_n"] == 20
    assert m["motor_mean_speed_rad_s"] == pytest.approx(55 * 3.14159265 / 30, rel=0.1)
    assert 0.0 <= m["stick_fraction"] <= 1.0
    # default output next to the recording
    assert cli.main(["plot", str(recording)]) == 0
    assert (recording / "plot.png").is_file()


def test_plot_bad_directory_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["plot", str(tmp_path / "missing")]) == 2
    assert "no such recording directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["plot", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "not a recording" in err and "header.json" in err


def test_plot_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        cli.main(["plot", "--help"])
    assert e.value.code == 0
    assert "RECORDING" in capsys.readouterr().out.upper()
