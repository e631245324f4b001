"""`stickslip sweep-plot`: the figures and the jump summary of sweep results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stickslip import cli
from stickslip import sweep as S
from stickslip import sweep_plot as SP


def test_up_down_line_gives_bifurcation_severity_and_the_jump(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the rig at 7.5 N: going up it sticks and slips at 50 and 65 RPM; coming down from
    # 100 RPM it keeps sliding (within these 14 s per set-point, also at 50 RPM)
    doc = {"model": "rig", "direction": "up-down", "settle_s": 10.0, "dwell_s": 4.0,
           "axes": {"speed_rpm": [50.0, 65.0, 100.0], "force_n": 7.5}}
    out = tmp_path / "out"
    S.run_host(S.parse(doc), out, jobs=2)
    assert cli.main(["sweep-plot", str(out)]) == 0
    figs = out / "figures"
    s = json.loads((figs / "summary.json").read_text())
    line = s["lines"][0]
    assert line["fixed"] == {"force_n": 7.5}
    assert line["stick_slip_up"] == [50.0, 65.0] and line["stick_slip_down"] is None
    assert line["hysteresis"]["range"] == [50.0, 65.0]
    for name in ("bifurcation_L000.png", "severity_L000.png"):
        assert (figs / name).stat().st_size > 20_000
    assert not (figs / "severity_map.png").exists()       # one line: no map
    capsys.readouterr()


def test_a_grid_gives_the_map_and_its_surface(tmp_path: Path) -> None:
    doc = {"model": "ds2", "start": "rest", "settle_s": 60.0, "dwell_s": 30.0,
           "record_rate_hz": 100, "swept": "speed_rpm",
           "axes": {"speed_rpm": [40.0, 90.0, 140.0], "wob_n": [50e3, 170e3]}}
    out = tmp_path / "out"
    S.run_host(S.parse(doc), out, jobs=2)
    s = SP.plot(out, tmp_path / "figs")
    assert sorted(Path(f).name for f in s["figures"])[-2:] == ["severity_map.png",
                                                               "severity_surface.png"]
    sticks = {tuple(e["fixed"].values())[0]: e["stick_slip_up"] for e in s["lines"]}
    assert sticks == {50e3: [40.0, 40.0], 170e3: [40.0, 90.0]}


def test_hysteresis_separates_jumps_from_two_oscillations() -> None:
    import numpy as np

    up = SP.Branch("up", np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 0.0]),
                   np.array([0.1, 0.1, 0.0]))
    down = SP.Branch("down", np.array([3.0, 2.0, 1.0]), np.array([0.0, 0.0, 0.5]),
                     np.array([0.0, 0.0, 0.1]))
    h = SP.hysteresis(up, down)
    assert h["range"] == [2.0, 2.0] and h["severity_differs"] == [1.0]


def test_not_a_results_directory_exits_2(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sweep-plot", str(tmp_path)]) == 2
    assert "no index.json" in capsys.readouterr().err
