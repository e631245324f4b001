"""The compiled friction laws against the exact formulas of the reference."""

from __future__ import annotations

import numpy as np
import pytest

import stickslip
from stickslip import _binding, reference

LAWS = ["coulomb", "viscous", "stribeck", "piecewise"]


def compiled(precision: str, fp: stickslip.FrictionParams) -> tuple[object, object, object]:
    b = _binding.load(precision)
    p = b.ffi.new("ss_fric_params *")
    _binding.fill_struct(b.ffi, p, fp)
    f = b.ffi.new("ss_fric *")
    assert b.lib.ss_fric_init(f, p, b.ffi.new("ss_fault *")) == 0
    return b, p, f


@pytest.mark.parametrize("law", LAWS)
def test_sliding_curve_matches_the_formula(law: str, precision: str) -> None:
    fp = stickslip.FrictionParams(law=law, mu_v=0.01)
    b, _, f = compiled(precision, fp)
    tol = 1e-5 if precision == "float" else 1e-12
    if law == "stribeck":
        # chord error of the table: dx^2 / 8 * max|f''| with dx = w_end / (N w_s)
        dx = f.w_end / (b.lib.SS_LIMIT_TABLE_N * fp.w_s)
        tol += 1.01 * dx**2 / 8 * (fp.mu_s - fp.mu_c)
    for w in np.r_[np.linspace(-30, 30, 1201), [1e-6, -1e-6]]:
        want = np.sign(w) * reference.mu_kinetic(fp, w) + fp.mu_v * w
        assert b.lib.ss_fric_mu(f, w) == pytest.approx(want, abs=tol), w
    assert b.lib.ss_fric_mu(f, 0.0) == 0.0
    assert f.mu_static == pytest.approx(reference.mu_static(fp), abs=tol)


def test_table_end_is_inside_the_table(precision: str) -> None:
    ft = np.float32 if precision == "float" else np.float64
    for w_s in np.linspace(0.1, 1.0, 400):
        fp = stickslip.FrictionParams(w_s=float(w_s))
        b, p, f = compiled(precision, fp)
        w = float(np.nextafter(ft(f.w_end), ft(0)))
        assert b.lib.ss_fric_curve(f, w) == pytest.approx(b.lib.ss_fric_mu_formula(p, w), abs=0.01)
