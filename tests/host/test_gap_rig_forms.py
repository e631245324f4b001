"""The rig candidates' forms (stickslip.gap_rig) against their closed-form
solutions: the second-order response, the pad state, the duty ceiling, and the
reading of a released pad."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stickslip import gap_rig as GR
from stickslip.gap import GapRun
from stickslip.sim import Model, RigParams, SimSettings

RATE = 1000.0


@pytest.mark.parametrize("tau, zeta", [(0.02, 0.3), (0.05, 0.7), (0.01, 0.95)])
def test_second_order_step_is_the_analytic_one(tau: float, zeta: float) -> None:
    """A step held from t = 0 (zero-order hold: exact at the samples) through
    wn = 1 / tau, damping zeta < 1: 1 - e^(-zeta wn t) (cos wd t + zeta /
    sqrt(1 - zeta^2) sin wd t), from rest at the start value."""
    n = 400
    y = GR._second_order(np.full(n, 3.0), tau, zeta, RATE, start=1.0)
    t = np.arange(1, n + 1) / RATE              # row k: the end of sample k
    wn = 1.0 / tau
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    step = 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                           + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * t))
    np.testing.assert_allclose(y, 1.0 + 2.0 * step, atol=1e-9)
    # a damping 1 % off is seen (the test can fail)
    off = GR._second_order(np.full(n, 3.0), tau, zeta * 1.01, RATE, start=1.0)
    assert np.max(np.abs(off - y)) > 1e-3


def _run(w: np.ndarray, force: np.ndarray) -> GapRun:
    n = len(w)
    return GapRun("r", RATE, {"duty": np.full(n, 0.3), "force_cmd": force.copy()},
                  {"w_motor": w, "w_rotor1": w, "force": force})


def test_pad_state_follows_its_drive() -> None:
    """y' = (D - y) / tau from y0, D = |w| / 5 (N / 10)^load: at a steady
    slip the factor is 1 + g (D + (y0 - D) e^(-t / tau)); the power drive
    doubles with the force, the distance drive does not."""
    n = 3000
    t = np.arange(1, n + 1) / RATE
    run = _run(np.full(n, -5.0), np.full(n, 20.0))        # either direction slides
    fx = {"pad_gain": -0.3, "pad_tau": 1.5, "pad_start": 0.4}
    for load, drive in ((1.0, 2.0), (0.0, 1.0)):
        f = GR.pad_factor(run, {**fx, "pad_load": load})
        y = drive + (0.4 - drive) * np.exp(-t / 1.5)
        np.testing.assert_allclose(f, 1.0 - 0.3 * y, atol=2e-3)
    # stuck: the state only relaxes
    f = GR.pad_factor(_run(np.zeros(n), np.full(n, 20.0)), {**fx, "pad_load": 1.0})
    np.testing.assert_allclose(f, 1.0 - 0.3 * 0.4 * np.exp(-t / 1.5), atol=2e-3)


def test_duty_ceiling_is_a_rounded_minimum() -> None:
    x = np.linspace(0.0, 1.0, 201)
    y = GR._soft_ceiling(x, 0.6)
    far = np.abs(x - 0.6) > 10 * GR.CEILING_KNEE
    np.testing.assert_allclose(y[far], np.minimum(x, 0.6)[far], atol=1e-4)
    assert np.all(np.diff(y) > 0) and np.all(y <= np.minimum(x, 0.6) + 1e-12)
    # a fit starting with no ceiling in reach still has a gradient
    assert 0.0 < GR._soft_ceiling(np.array([0.8]), 1.0 + 1e-6)[0] \
        - GR._soft_ceiling(np.array([0.8]), 1.0)[0]


def test_a_released_pad_reads_zero_in_the_model_as_logged() -> None:
    """The loaders log a released pad's reading as 0: so does the model, even
    through a slow sensor that still holds the force it read."""
    n = 1000
    force = np.where(np.arange(n) < 600, 8.0, 0.0)
    run = GapRun("r", RATE, {"duty": np.full(n, 0.4), "force_cmd": force},
                 {"w_motor": np.zeros(n), "w_rotor1": np.zeros(n), "force": force.copy()})
    model = GR.RigGapModel(extra=[p for p in next(e for e in GR.library()
                                                  if e.name == "sensor_delay").extra])
    values = {p.name: p.value for p in model.params()}
    values.update({"fx.sens_delay": 0.02, "fx.sens_tau": 0.01})
    out = model.simulate(values, run)["force"]
    assert np.all(out[600:] == 0.0)
    assert out[610 - 20] > 1.0            # it still read the pad when the command was on


def test_a_hub_on_a_stiff_contact_is_part_of_the_motor() -> None:
    """The backlash hub form moves a share of J_motor onto its own inertia:
    the total inertia is kept, and on a contact far stiffer than shaft 1 the
    chain's modes are the rig's (the hub's own mode above them); a soft
    contact lowers the first mode (the comparison can fail)."""
    p = RigParams()
    rig = Model(p).natural_freqs()
    stiff = GR.hub_chain(p, 0.02, 1e6)
    assert float(np.sum(stiff.J)) == pytest.approx(float(np.sum(Model(p).chain.J)), rel=1e-12)
    w = Model(stiff, SimSettings(h=1e-6)).natural_freqs()
    assert len(w) == len(rig) + 1
    assert w[0] < 1e-3 and rig[0] < 1e-3           # the free chain's rigid-body mode
    np.testing.assert_allclose(w[1:len(rig)], rig[1:], rtol=2e-3)
    hub = math.sqrt(1e6 * (1.0 / (0.02 * p.J_motor) + 1.0 / (0.98 * p.J_motor)))
    assert w[-1] == pytest.approx(hub, rel=0.01)
    soft = Model(GR.hub_chain(p, 0.02, 30.0)).natural_freqs()
    assert soft[1] < 0.97 * rig[1]
