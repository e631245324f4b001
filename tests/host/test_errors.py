"""C validation errors become ParameterError with the ss_err code, the field
derived from the ss_field enum, its index and allowed range."""

from __future__ import annotations

import numpy as np
import pytest

import stickslip
from stickslip import ParameterError


def f32(x: float) -> float:
    return float(np.float32(x))


def rng(precision: str, x: float) -> float:
    return f32(x) if precision == "float" else x


def test_negative_inertia(precision: str) -> None:
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(stickslip.RigParams(J_motor=-1.0), precision=precision)
    e = ei.value
    assert isinstance(e, ValueError)
    assert (e.code, e.field, e.index) == ("SS_E_INERTIA", "rig.J_motor", 0)
    assert (e.lo, e.hi) == (rng(precision, 1e-7), 10.0)
    assert e.value == -1.0
    assert str(e) == "rig.J_motor = -1 is out of range [1e-07, 10] (SS_E_INERTIA)"


def test_negative_inertia_in_a_chain_names_the_element(precision: str) -> None:
    ch = stickslip.ChainParams(J=[0.05, -2e-3, 3.9e-3])
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(ch, precision=precision)
    e = ei.value
    assert (e.code, e.field, e.index, e.value) == ("SS_E_INERTIA", "chain.J", 1, -2e-3)
    assert str(e).startswith("chain.J[1] = -0.002 is out of range [1e-09, 1e+09]")


@pytest.mark.parametrize(
    "params, field, lo",
    [
        (stickslip.RigParams(k_shaft2=0.0), "rig.k_shaft2", 1e-3),
        (stickslip.DS2Params(k=0.0), "ds2.k", 1e-3),
    ],
)
def test_zero_stiffness(params: object, field: str, lo: float, precision: str) -> None:
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(params, precision=precision)  # type: ignore[arg-type]
    e = ei.value
    assert (e.code, e.field, e.index, e.value) == ("SS_E_STIFFNESS", field, 0, 0.0)
    assert e.lo == rng(precision, lo) and e.lo <= e.hi
    assert "SS_E_STIFFNESS" in str(e) and str(e).startswith(f"{field} = 0 is out of range")


def test_step_above_stable_limit(precision: str) -> None:
    p = stickslip.RigParams()
    h_max = stickslip.Model(p, precision=precision).max_stable_step()
    assert 1e-4 < h_max < 1.0
    stickslip.Model(p, stickslip.SimSettings(h=0.99 * h_max), precision=precision)
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(p, stickslip.SimSettings(h=1.01 * h_max), precision=precision)
    e = ei.value
    assert (e.code, e.field, e.index) == ("SS_E_STEP", "sim.h", 0)
    assert e.hi == pytest.approx(h_max, rel=1e-6)
    assert e.lo == rng(precision, 1e-9)
    assert e.value == pytest.approx(1.01 * h_max)
    # the RK4 limit differs and is what the check uses with RK4
    rk4 = stickslip.SimSettings(integrator="rk4")
    assert stickslip.Model(p, rk4).max_stable_step() != pytest.approx(h_max)


@pytest.mark.parametrize(
    "u, normal, field, lo, hi",
    [
        (1.5, 5.0, "input.u", -1.0, 1.0),
        (0.3, 31.0, "input.normal", 0.0, 30.0),
        (0.3, -1.0, "input.normal", 0.0, 30.0),
        (float("nan"), 5.0, "input.u", -1.0, 1.0),
    ],
)
def test_rejected_set_input_changes_nothing(
    u: float, normal: float, field: str, lo: float, hi: float, precision: str
) -> None:
    m = stickslip.Model(stickslip.RigParams(), precision=precision)
    m.set_input(0.38, 7.5)
    m.advance(1234)
    before = (m.state, m.u, m.normal, m.steps, m.stuck, m.turns, m.friction_torque())
    with pytest.raises(ParameterError) as ei:
        m.set_input(u, normal)
    e = ei.value
    assert (e.code, e.field, e.lo, e.hi) == ("SS_E_INPUT", field, lo, hi)
    after = (m.state, m.u, m.normal, m.steps, m.stuck, m.turns, m.friction_torque())
    np.testing.assert_array_equal(after[0], before[0])
    assert after[1:] == before[1:]
    assert m.u == f32(0.38) if precision == "float" else m.u == 0.38


def test_friction_and_enum_errors() -> None:
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(stickslip.RigParams(fric=stickslip.FrictionParams(mu_s=3.0)))
    assert (ei.value.code, ei.value.field) == ("SS_E_FRICTION", "fric.mu_s")
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(stickslip.RigParams(fric=stickslip.FrictionParams(law=9)))
    assert (ei.value.code, ei.value.field) == ("SS_E_ENUM", "fric.law")
    with pytest.raises(ParameterError) as ei:
        stickslip.Model(stickslip.DSNParams(n_dof=1))
    assert (ei.value.code, ei.value.field, ei.value.value) == ("SS_E_DOF", "dsn.n_dof", 1.0)
    with pytest.raises(ValueError, match="unknown ss_fric_law"):
        stickslip.FrictionParams(law="teflon")
