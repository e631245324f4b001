"""Natural frequencies from C against eigenvalues of M^-1 K assembled here
from the physical parameters, and the frequency of a simulated free vibration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from host_helpers import dominant_frequency

import stickslip


def chain_mk(
    J: list[float], k_springs: list[float], k_ground: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """M, K of inertias J in series; k_springs[j] joins inertia j and j+1;
    k_ground joins inertia 0 to a fixed (or kinematically driven) end."""
    n = len(J)
    K = np.zeros((n, n))
    K[0, 0] += k_ground
    for j, kj in enumerate(k_springs):
        K[j, j] += kj
        K[j + 1, j + 1] += kj
        K[j, j + 1] -= kj
        K[j + 1, j] -= kj
    return np.diag(J), K


def eig_freqs(M: np.ndarray, K: np.ndarray) -> np.ndarray:
    lam = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return np.sqrt(np.sort(np.clip(lam, 0.0, None)))


def rig_mk(p: stickslip.RigParams) -> tuple[np.ndarray, np.ndarray]:
    # motor - shaft 1 - rotor 2 - shaft 2 - rotor 1; the DC motor is free (no ground)
    return chain_mk([p.J_motor, p.J_rotor2, p.J_rotor1], [p.k_shaft1, p.k_shaft2])


def dsn_mk(p: stickslip.DSNParams) -> tuple[np.ndarray, np.ndarray]:
    """Lumped string (ss_params.h): elements split between pipe and BHA in
    proportion to length, at least one each; element stiffness G Ip / L, its
    inertia rho Ip L shared half-and-half by its end nodes; speed drive: the top
    end of the first element is the (fixed for the modes) driver."""
    n = p.n_dof
    n_bha = min(max(round(n * p.L_bha / (p.L_pipe + p.L_bha)), 1), n - 1)
    ip_p = math.pi * (p.od_pipe**4 - p.id_pipe**4) / 32
    ip_b = math.pi * (p.od_bha**4 - p.id_bha**4) / 32
    elems = [(p.L_pipe / (n - n_bha), ip_p)] * (n - n_bha) + [(p.L_bha / n_bha, ip_b)] * n_bha
    J = [0.0] * n
    ks = []
    for e, (L, ip) in enumerate(elems):  # element e: node e-1 (driver for e=0) -> node e
        J[e] += 0.5 * p.density * ip * L
        if e > 0:
            J[e - 1] += 0.5 * p.density * ip * L
        ks.append(p.shear_modulus * ip / L)
    return chain_mk(J, ks[1:], k_ground=ks[0])


def test_rig_natural_frequencies(precision: str) -> None:
    p = stickslip.RigParams()
    want = eig_freqs(*rig_mk(p))
    got = stickslip.Model(p, precision=precision).natural_freqs()
    assert got.shape == (3,)
    rtol = 1e-4 if precision == "double" else 1e-3
    assert got[0] == pytest.approx(0.0, abs=1e-2)  # free chain: rigid-body mode
    np.testing.assert_allclose(got[1:], want[1:], rtol=rtol)


@pytest.mark.parametrize("n_dof", [5, 15, 30])
def test_dsn_natural_frequencies(n_dof: int, precision: str) -> None:
    p = stickslip.DSNParams(n_dof=n_dof)
    assert p.drive == stickslip.Model(p).lib.SS_DRIVE_SPEED
    want = eig_freqs(*dsn_mk(p))
    m = stickslip.Model(p, stickslip.SimSettings(h=1e-3), precision=precision)
    got = m.natural_freqs()
    assert got.shape == (n_dof,)
    np.testing.assert_allclose(got, want, rtol=1e-4 if precision == "double" else 1e-3)


def test_ds2_pi_natural_frequencies() -> None:
    # the PI's integral gain acts as a spring from the top drive to the set-point
    p = stickslip.DS2Params()
    want = eig_freqs(*chain_mk([p.J_td, p.J_bha], [p.k], k_ground=p.pi_ki))
    np.testing.assert_allclose(stickslip.Model(p).natural_freqs(), want, rtol=1e-4)


def test_free_vibration_rig_chain(precision: str) -> None:
    """Undamped, frictionless rig chain (torque drive, u = 0) released in its
    first elastic mode shape: the simulated frequency is the lowest nonzero one."""
    rig = stickslip.Model(stickslip.RigParams()).chain
    ch = stickslip.ChainParams(
        **{**rig.__dict__, "drive": "torque", "c": np.zeros(3), "b": np.zeros(3), "tc": np.zeros(3)}
    )
    M, K = rig_mk(stickslip.RigParams())
    lam, vec = np.linalg.eig(np.linalg.solve(M, K))
    order = np.argsort(lam.real)
    w1 = math.sqrt(lam.real[order[1]])
    mode = vec[:, order[1]].real
    theta = 0.05 * mode / np.abs(mode).max()
    m = stickslip.Model(ch, stickslip.SimSettings(h=2e-4), precision=precision)
    m.set_input(0.0, 0.0)
    x = m.state
    x[1:3] = theta[:-1] - theta[1:]  # twists phi_j = theta_{j-1} - theta_j
    m.state = x
    rec = m.run(100_000, 5)  # 20 s, ~80 periods
    f = dominant_frequency(rec["t"], rec["w"][:, 2])
    assert f == pytest.approx(w1, rel=0.01)
    assert m.natural_freqs()[1] == pytest.approx(f, rel=0.01)
    # undamped: energy is conserved up to the integrator's bounded oscillation
    e = m.energy()
    assert e == pytest.approx(0.5 * theta @ K @ theta, rel=0.02)


def test_free_vibration_dsn_string() -> None:
    """Undamped 15-DOF string, top drive held (speed 0), released from the
    static wind-up under a bit torque: the first mode dominates."""
    p = stickslip.DSNParams(n_dof=15, beta=0.0, b_per_length=0.0)
    m = stickslip.Model(p, stickslip.SimSettings(h=5e-3))
    m.set_input(0.0, 0.0)
    ch = m.chain
    x = m.state
    x[:15] = 1e4 / ch.k  # the same torque through every spring
    m.state = x
    w_low = m.natural_freqs()[0]
    rec = m.run(100_000, 4)  # 500 s, ~60 periods
    f = dominant_frequency(rec["t"], rec["w"][:, -1])
    assert f == pytest.approx(eig_freqs(*dsn_mk(p))[0], rel=0.01)
    assert f == pytest.approx(w_low, rel=0.01)
