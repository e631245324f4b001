"""The gap diagnosis and its report for a user's own model (not the rig's):
the worked example (docs/examples/thermal_gap.py) run as a user runs it, a
stick-slip model whose speed is named otherwise, and the restart helper
(stickslip.gap_shooting) its predict is made of."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from stickslip import gap as G
from stickslip import gap_report, gap_where
from stickslip.gap_shooting import StepFrom, restart_samples, restarted

ROOT = Path(__file__).resolve().parents[2]
RIG_NAMES = ("w_rotor1", "w_motor", "force_cmd", "duty")


# ---- the worked example: a model without stick and slip ------------------------------


def test_the_worked_example_writes_the_report_of_its_own_model(tmp_path: Path) -> None:
    out = tmp_path / "thermal"
    res = subprocess.run([sys.executable, "docs/examples/thermal_gap.py", str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("explained by sensor_delay"), res.stdout
    doc = json.loads((out / "diagnosis.json").read_text())
    assert doc["verdict"] == "explained" and doc["explanation"] == ["sensor_delay"]
    assert doc["ranking"][0]["values"]["delay_s"] == pytest.approx(20.0, abs=0.5)
    # no regimes and no stick-slip metrics for a model that has no regime signal
    assert doc["regime_signal"] is None and doc["where"]["regimes"]["regimes"] == []
    assert doc["base_stick_slip_errors"] == {}
    text = (out / "report.md").read_text()
    for part in ("## Where", "## Which", "## How much", "sensor_delay",
                 "restarted from the measured state every 180 s"):
        assert part in text
    assert "Stick-slip" not in text and "severity" not in text
    for name in RIG_NAMES:
        assert name not in text and name not in json.dumps(doc)
    for png in ("gap_map.png", "gap_map_after.png", "overlay.png"):
        assert (out / png).stat().st_size > 20_000


# ---- a stick-slip model of its own names --------------------------------------------

RATE = 100.0


def _speed(u: np.ndarray, gain: float, stiction: float, phase: float) -> np.ndarray:
    """A bit speed that sticks (0) while the drive's ripple is below the stiction."""
    t = np.arange(len(u)) / RATE
    return np.maximum(0.0, gain * u * (1.0 + np.sin(2 * np.pi * t + phase)) - stiction)


@dataclass
class Spinner:
    """A toy drill string: its speed "omega" sticks and slips; ``phase`` is
    held at 0 unless a candidate frees it."""

    extra: list[G.Param] = field(default_factory=list)
    name: str = "spinner"
    outputs: tuple[str, ...] = ("omega",)
    regime_signal: str | None = "omega"

    def params(self) -> list[G.Param]:
        return [G.Param("gain", 1.0, 0.5, 2.0), G.Param("stiction", 0.5, 0.1, 1.0)] + self.extra

    def simulate(self, values: dict[str, float], run: G.GapRun) -> dict[str, np.ndarray]:
        return {"omega": _speed(run.inputs["drive"], values["gain"], values["stiction"],
                                values.get("phase", 0.0))}


@dataclass
class Freed:
    name: str
    description: str
    extra: list[G.Param]

    def params(self) -> list[G.Param]:
        return self.extra

    def extend(self, model: Spinner) -> Spinner:
        return replace(model, extra=model.extra + self.extra, name=f"{model.name} + {self.name}")


def _spinner_runs(n: int = 4) -> list[G.GapRun]:
    g = np.random.default_rng(3)
    runs = []
    for i in range(n):
        u = np.repeat(g.uniform(0.5, 1.5, 4), int(5 * RATE))
        w = _speed(u, 1.2, 0.6, 0.8) + g.normal(0.0, 0.01, len(u))
        runs.append(G.GapRun(f"spin{i}", RATE, {"drive": u}, {"omega": w},
                             noise={"omega": 0.01}))
    return runs


def test_the_report_follows_the_models_regime_signal(tmp_path: Path) -> None:
    """Regimes and stick-slip metrics are of the model's regime signal,
    whatever its name; without one there are none."""
    runs = _spinner_runs()
    cands = [Freed("phase_lag", "the ripple comes late", [G.Param("phase", 0.0, 0.0, 2.0)])]
    d = G.diagnose(Spinner(), runs, cands, jobs=1)
    assert d.explanation == ["phase_lag"], d.summary()
    gap_report.write(d, Spinner(), runs, cands, tmp_path)
    doc = json.loads((tmp_path / "diagnosis.json").read_text())
    assert doc["regime_signal"] == "omega"
    assert doc["where"]["regimes"]["regimes"] == list(gap_where.REGIMES)
    assert set(doc["base_stick_slip_errors"]) == {"severity", "stick_fraction"}
    assert all(set(c["stick_slip_errors"]) == {"severity", "stick_fraction"}
               for c in doc["ranking"])
    text = (tmp_path / "report.md").read_text()
    assert "Stick-slip of omega" in text and "severity error" in text
    assert not any(name in text for name in RIG_NAMES)
    # the same model declaring no regime signal: no regimes, no metrics
    plain = Spinner(regime_signal=None)
    gap_report.write(d, plain, runs, cands, tmp_path / "plain")
    doc = json.loads((tmp_path / "plain" / "diagnosis.json").read_text())
    assert doc["where"]["regimes"]["regimes"] == [] and doc["base_stick_slip_errors"] == {}


def test_the_regime_signal_defaults_to_the_rigs_bit_speed_only_where_there_is_one() -> None:
    @dataclass
    class Named:
        outputs: tuple[str, ...]

    assert gap_report.regime_signal(Named(("w_motor", "w_rotor1", "force"))) == "w_rotor1"
    assert gap_report.regime_signal(Named(("T",))) is None
    assert gap_report.regime_signal(Spinner()) == "omega"


def test_localize_without_a_regime_signal_leaves_the_regimes_out() -> None:
    g = np.random.default_rng(1)
    u = np.repeat(g.uniform(0.0, 1.0, 10), 200)
    meas = {"y": np.cumsum(u) / RATE + g.normal(0.0, 0.01, len(u))}
    rep = gap_where.localize([gap_where.Comparison("a", RATE, meas, {"y": np.cumsum(u) / RATE},
                                                   {"u": u}, regime_signal=None)])
    assert rep.regimes.regimes == () and rep.regimes.cell_share.shape == (1, 0)
    assert rep.regimes.concentrated == (None,) and rep.regimes.overall is None
    assert not any("regime" in line for line in rep.summary())


# ---- the restart helper ---------------------------------------------------------------

#: A lightly damped oscillator driven by u, two states, sampled exactly enough.
A = np.array([[0.99, 0.1], [-0.1, 0.98]])
B = np.array([0.0, 0.1])


def _oscillator(u: np.ndarray) -> tuple[G.GapRun, StepFrom]:
    run = G.GapRun("osc", 10.0, {"u": u}, {"y": np.zeros(len(u))})

    def step_from(start: int, stop: int, state: np.ndarray | None
                  ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        x = np.zeros(2) if state is None else np.array(state, dtype=float)
        xs = np.empty((stop - start, 2))
        for j, uj in enumerate(u[start:stop]):
            x = A @ x + B * uj
            xs[j] = x
        return {"y": xs[:, 0], "v": xs[:, 1]}, x

    return run, step_from


def _free(step_from: StepFrom, run: G.GapRun) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The free run's outputs and its states (after each sample)."""
    out = restarted(step_from, run, 0.0, lambda k: None)
    return out, np.column_stack([out["y"], out["v"]])


def test_restart_samples_every_shoot_s_after_the_first() -> None:
    run = G.GapRun("r", 10.0, {}, {"y": np.zeros(25)})
    assert restart_samples(run, 1.0).tolist() == [10, 20]      # the last segment is 5 long
    assert restart_samples(run, 0.0).tolist() == []            # a free run
    assert restart_samples(run, 0.01).tolist() == list(range(1, 25))


def test_restarted_from_its_own_states_is_the_free_run() -> None:
    u = np.sin(np.arange(237) / 7.0)
    run, step_from = _oscillator(u)
    free, states = _free(step_from, run)
    # before sample k: the state after sample k - 1; 2.3 s leaves a partial last segment
    again = restarted(step_from, run, 2.3, lambda k: states[k - 1])
    for o in ("y", "v"):
        assert len(again[o]) == run.n
        np.testing.assert_allclose(again[o], free[o], rtol=0, atol=1e-12)


def test_restarts_reset_the_state_to_the_measured_one() -> None:
    u = np.sin(np.arange(237) / 7.0)
    run, step_from = _oscillator(u)
    free, states = _free(step_from, run)
    offset = np.array([0.5, -0.3])
    out = restarted(step_from, run, 2.0, lambda k: states[k - 1] + offset)
    got = np.column_stack([out["y"], out["v"]])
    for k in restart_samples(run, 2.0):
        # the sample after a restart steps from the perturbed measurement
        np.testing.assert_allclose(got[k], A @ (states[k - 1] + offset) + B * u[k], atol=1e-12)
    # before the first restart the free run
    np.testing.assert_array_equal(got[:20], states[:20])


def test_unmeasured_states_carry_on_from_the_models_own() -> None:
    u = np.sin(np.arange(237) / 7.0)
    run, step_from = _oscillator(u)
    free, states = _free(step_from, run)
    for none in (lambda k: None, lambda k: np.full(2, np.nan)):
        np.testing.assert_allclose(restarted(step_from, run, 2.0, none)["y"], free["y"],
                                   atol=1e-12)
    # the speed not measured: the position restarts, the speed carries on
    out = restarted(step_from, run, 2.0, lambda k: np.array([states[k - 1, 0] + 1.0, np.nan]))
    k = 20
    own = states[k - 1]
    np.testing.assert_allclose([out["y"][k], out["v"][k]],
                               A @ np.array([own[0] + 1.0, own[1]]) + B * u[k], atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        restarted(step_from, run, 2.0, lambda k: np.zeros(3))
