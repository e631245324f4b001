"""The rig candidates' forms (stickslip.gap_rig) against their closed-form
solutions: the second-order response, the pad state, the duty ceiling, and the
reading of a released pad."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stickslip import gap as G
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


def test_slow_states_carry_over_a_sequence_of_runs() -> None:
    """In a sequence (gap.in_sequence) the pad's state starts where the
    previous run left it, relaxed over the rest, e^(-rest / tau); the distance
    slid adds up and does not recover; the winding cools like the pad. Run
    afresh, each starts from its own start value (the comparison can fail)."""
    n = 2000
    t = np.arange(1, n + 1) / RATE
    first, second = G.in_sequence([_run(np.full(n, 5.0), np.full(n, 10.0)),
                                   _run(np.zeros(n), np.full(n, 10.0))], rest_s=2.0)
    assert second.previous is first and first.previous is None and second.rest_s == 2.0
    fx = {"pad_gain": 0.5, "pad_tau": 1.5, "pad_start": 0.0, "pad_load": 1.0}
    y_end = 1.0 - math.exp(-2.0 / 1.5)                 # D = 1 from 0 over 2 s
    y0 = y_end * math.exp(-2.0 / 1.5)                  # then 2 s of rest
    np.testing.assert_allclose(GR.pad_factor(second, fx),
                               1.0 + 0.5 * y0 * np.exp(-t / 1.5), atol=2e-3)
    afresh = dataclasses.replace(second, previous=None)
    np.testing.assert_allclose(GR.pad_factor(afresh, fx), 1.0, atol=1e-12)
    wear = {"wear_gain": 0.4, "wear_half": 20.0, "wear_start": 5.0}
    s = 5.0 + 5.0 * 2.0                               # slid before the second run, rad
    np.testing.assert_allclose(GR.wear_factor(second, wear), 1.0 + 0.4 * s / (s + 20.0),
                               rtol=1e-3)
    # a winding without current (duty 0.3 at the back-EMF's speed) only cools
    p = RigParams()
    w_idle = 0.3 * p.v_supply / p.motor_Ke
    cool = G.in_sequence([_run(np.full(n, w_idle), np.zeros(n)),
                          _run(np.full(n, w_idle), np.zeros(n))], rest_s=3.0)
    wind = {"wind_t0": 60.0, "wind_tau": 4.0, "wind_rise": 10.0}
    temp = 60.0 * math.exp(-(2.0 + 3.0) / 4.0) * np.exp(-t / 4.0)
    np.testing.assert_allclose(GR.winding_factor(cool[1], wind, p),
                               1.0 + GR.ALPHA_CU * temp, rtol=1e-6)


def test_a_winding_heats_to_its_rise_times_the_power() -> None:
    """At a constant current the winding settles at wind_rise x i^2 R (R at
    the temperature the run starts at), the current the one the duty and the
    motor speed imply."""
    p = RigParams()
    n = 20000
    run = _run(np.full(n, 2.0), np.zeros(n))
    heat = (0.3 * p.v_supply - p.motor_Ke * 2.0) ** 2 / p.motor_R
    f = GR.winding_factor(run, {"wind_t0": 0.0, "wind_tau": 2.0, "wind_rise": 3.0}, p)
    assert f[-1] == pytest.approx(1.0 + GR.ALPHA_CU * 3.0 * heat, rel=1e-4)


def test_a_resistance_factor_is_the_armature_resistance() -> None:
    """run_modified's r_scale: a factor 1.2 on every sample is the model with
    1.2 motor_R, exactly; the model's own resistance is back afterwards; a
    factor that is not a positive number is refused."""
    p = RigParams()
    n = 2000
    u = np.full(n, 0.6)
    normal = np.where(np.arange(n) > 500, 12.0, 0.0)
    settings = SimSettings(h=1e-4)
    warm = Model(dataclasses.replace(p, motor_R=1.2 * p.motor_R), settings, precision="double")
    m = Model(p, settings, precision="double")
    scaled = m.run_modified(u, normal, 10, 1e-3, r_scale=np.full(n, 1.2))
    np.testing.assert_array_equal(scaled["w"], warm.run_modified(u, normal, 10, 1e-3)["w"])
    m.reset()
    cold = Model(p, settings, precision="double").run_modified(u, normal, 10, 1e-3)
    np.testing.assert_array_equal(m.run_modified(u, normal, 10, 1e-3)["w"], cold["w"])
    assert np.max(np.abs(scaled["w"] - cold["w"])) > 0.1
    with pytest.raises(ValueError, match="r_scale must be 2000 finite factors > 0"):
        m.run_modified(u, normal, 10, 1e-3, r_scale=np.zeros(n))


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


def test_a_disc_on_a_stiff_hub_is_part_of_rotor_1() -> None:
    """The disc form splits rotor 1 into the encoder's hub and the pad's disc:
    the total inertia is kept, on a spring far stiffer than the shafts the
    modes are the rig's with the disc's own mode above them, and a soft hub
    lowers the last of the rig's modes (the comparison can fail)."""
    p = RigParams()
    rig = Model(p).natural_freqs()
    stiff = GR.disc_chain(p, 0.6, 1e5, 0.0)
    assert float(np.sum(stiff.J)) == pytest.approx(float(np.sum(Model(p).chain.J)), rel=1e-12)
    w = Model(stiff, SimSettings(h=1e-6)).natural_freqs()
    assert len(w) == len(rig) + 1
    np.testing.assert_allclose(w[1:len(rig)], rig[1:], rtol=2e-3)
    assert w[-1] == pytest.approx(GR._disc_omega(p, 0.6, 1e5), rel=0.01)
    soft = Model(GR.disc_chain(p, 0.6, 5.0, 0.0)).natural_freqs()
    assert soft[len(rig) - 1] < 0.95 * rig[-1]


def test_a_restart_from_the_true_state_of_the_encoders_inertia_continues_the_run() -> None:
    """Multiple shooting with the encoder on the hub (sensed = 2): restarted
    from the free run's own hub and motor states, the run continues exactly,
    the disc beyond the hub keeping its state; restarted as if the encoder
    were on the disc (the last inertia), it does not."""
    p = RigParams()
    chain = GR.disc_chain(p, 0.6, 40.0, 0.05)
    n = 3000
    duty = np.full(n, 0.5)
    normal = np.where(np.arange(n) > 500, 12.0, 0.0)

    def model() -> Model:
        return Model(chain, SimSettings(h=2e-4), precision="double")

    free = model().run_modified(duty, normal, 5, 1e-3)
    k = np.array([1000, 2000])
    hub_theta = free["theta"] + free["twist"][:, 3]
    states = np.column_stack([free["w"][k - 1, 0], free["w"][k - 1, 2],
                              free["twist"][k - 1, 1:3].sum(axis=1), hub_theta[k - 1]])
    again = model().run_modified(duty, normal, 5, 1e-3, reset_at=k, reset_state=states,
                                 sensed=2)
    np.testing.assert_allclose(again["w"], free["w"], rtol=0, atol=1e-9)
    wrong = model().run_modified(duty, normal, 5, 1e-3, reset_at=k, reset_state=states)
    assert np.max(np.abs(wrong["w"][:, 3] - free["w"][:, 3])) > 0.1
    with pytest.raises(ValueError, match="sensed = 0: allowed 1..3"):
        model().run_modified(duty, normal, 5, 1e-3, sensed=0)
