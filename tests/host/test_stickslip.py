"""Stick-slip limit cycles: the C model (double and float) against the
independent scipy reference (event-located Karnopp stick, exact friction law).

Cases (simulated first to check that they clearly stick and slip):
* rig defaults at duty 0.38 and pad force 7.5 N: rotor 1 sticks ~8 % of a
  0.255 s cycle and peaks at ~2x its mean speed;
* 2-DOF drill string defaults (PI top drive) at 40 RPM and WOB 120 kN: the bit
  sticks ~55 % of an 8.3 s cycle (severity ~1.9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

import stickslip
from stickslip import metrics, reference


@dataclass(frozen=True)
class Case:
    name: str
    params: Any
    u: float
    normal: float
    t_end: float  # s
    t_start: float  # start of the steady-state window, s
    dt_out: float  # sampling of both, s
    h: float  # C step, s
    tol: float  # relative tolerance on period and amplitude


# Required: agreement within 1 % on period and amplitude. Measured: ~0.01 % (rig)
# and ~0.15 % (ds2: the C model's tabulated Stribeck curve). The rig uses 0.25 %
# so that the check also catches a 3 % stiffness error there, which moves the
# rig's stick-slip period by only ~0.7 % (the same error moves ds2's by ~2.4 %).
CASES = {
    "rig": Case("rig", stickslip.RigParams(), 0.38, 7.5, 20.0, 10.0, 1e-3, 2e-4, 0.0025),
    "ds2": Case(
        "ds2", stickslip.DS2Params(), 40 * 2 * np.pi / 60, 120e3, 100.0, 30.0, 1e-2, 1e-3, 0.01
    ),
}


@pytest.fixture(scope="module", params=list(CASES))
def case_ref(request: pytest.FixtureRequest) -> tuple[Case, dict[str, Any], metrics.LimitCycle]:
    c = CASES[request.param]
    t = np.arange(1, int(round(c.t_end / c.dt_out)) + 1) * c.dt_out
    r = reference.simulate(c.params, c.u, c.normal, t)
    return c, r, metrics.limit_cycle(t, r["w_last"], t_start=c.t_start)


def run_c(c: Case, precision: str) -> dict[str, np.ndarray]:
    m = stickslip.Model(c.params, stickslip.SimSettings(h=c.h), precision=precision)
    m.set_input(c.u, c.normal)
    return m.run(int(round(c.t_end / c.h)), int(round(c.dt_out / c.h)))


def test_case_really_sticks_and_slips(
    case_ref: tuple[Case, dict[str, Any], metrics.LimitCycle],
) -> None:
    c, r, lc = case_ref
    assert lc.n_cycles >= 5
    assert 0.03 < lc.stick_fraction < 0.9
    assert lc.w_min == 0.0 and lc.severity > 0.8
    stick_events = [t for t, kind in r["events"] if kind == "stick" and t > c.t_start]
    assert len(stick_events) >= lc.n_cycles  # one stick phase per cycle
    assert lc.period_std < 1e-3 * lc.period  # a settled limit cycle


def test_c_matches_reference(
    case_ref: tuple[Case, dict[str, Any], metrics.LimitCycle], precision: str
) -> None:
    c, r, lr = case_ref
    rec = run_c(c, precision)
    np.testing.assert_allclose(rec["t"], r["t"], rtol=1e-6)  # float: h is float32(h)
    lc = metrics.limit_cycle(rec["t"], rec["w_last"], t_start=c.t_start)
    assert lc.n_cycles == pytest.approx(lr.n_cycles, abs=1)
    # shown with `pytest -s`: the figures quoted in the docs come from here
    print(f"\n{c.name} {precision}: period {lc.period:.6g} s vs {lr.period:.6g} s "
          f"({metrics.relative_difference(lc.period, lr.period):.2e}), amplitude "
          f"{lc.amplitude:.6g} vs {lr.amplitude:.6g} rad/s "
          f"({metrics.relative_difference(lc.amplitude, lr.amplitude):.2e})")
    assert metrics.relative_difference(lc.period, lr.period) < c.tol
    assert metrics.relative_difference(lc.amplitude, lr.amplitude) < c.tol
    assert lc.stick_fraction == pytest.approx(lr.stick_fraction, abs=0.01)
    assert lc.severity == pytest.approx(lr.severity, rel=c.tol)
    # the C stick flag and the reference agree on when the body is held
    sel = rec["t"] >= c.t_start
    assert np.all(rec["w_last"][sel][rec["stuck"][sel]] == 0.0)
