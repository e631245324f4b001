"""Model wrapper: recording, state access, energy, consistency between run(),
step() and the two precisions."""

from __future__ import annotations

import numpy as np
import pytest

import stickslip


def make(precision: str = "double") -> stickslip.Model:
    m = stickslip.Model(stickslip.RigParams(), stickslip.SimSettings(h=5e-4), precision=precision)
    m.set_input(0.38, 7.5)
    return m


def test_run_records_every_kth_step(precision: str) -> None:
    m = make(precision)
    rec = m.run(1003, record_every=10)
    assert m.steps == 1003  # the 3 extra steps run unrecorded
    n = m.n
    assert (
        rec["t"].shape == (100,)
        and rec["w"].shape == (100, n)
        and rec["x"].shape == (100, 2 * n + 4)
    )
    np.testing.assert_array_equal(rec["steps"], np.arange(1, 101) * 10)
    np.testing.assert_allclose(rec["t"], rec["steps"] * m.h)
    for key in ("w_last", "theta", "current", "friction_torque", "stuck", "phi", "z", "pi_int"):
        assert rec[key].shape[0] == 100, key
    assert rec["stuck"].dtype == bool
    np.testing.assert_array_equal(rec["w_last"], rec["w"][:, -1])


def test_run_equals_step_loop(precision: str) -> None:
    a, b = make(precision), make(precision)
    rec = a.run(500, record_every=50)
    for _ in range(500):
        b.step()
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(rec["x"][-1], b.state)
    assert rec["friction_torque"][-1] == b.friction_torque()


def test_state_layout_and_setter() -> None:
    m = make()
    m.advance(4000)
    x = m.state
    n = m.n
    assert x.shape == (2 * n + 4,)
    assert x[2 * n] > 0  # motor current, A
    np.testing.assert_array_equal(m.deriv()[:n], np.r_[0.0, x[n : 2 * n - 1] - x[n + 1 : 2 * n]])
    assert 0.0 <= x[2 * n + 3] < 2 * np.pi
    assert m.angle(n - 1) == pytest.approx(x[2 * n + 3] + 2 * np.pi * m.turns)
    y = x.copy()
    y[n : 2 * n] = [1.0, 2.0, 3.0]
    m.state = y
    np.testing.assert_array_equal(m.state, y)
    with pytest.raises(ValueError):
        m.state = y[:-1]
    m.reset()
    assert m.steps == 0 and not m.state.any() and m.u == 0.0


def test_float_and_double_agree_closely() -> None:
    a, b = make("float"), make("double")
    ra, rb = a.run(20_000, 100), b.run(20_000, 100)  # 10 s
    assert a.ffi.sizeof("ss_real") == 4
    # float32 values are exact in float64
    np.testing.assert_array_equal(ra["x"].astype(np.float32).astype(np.float64), ra["x"])
    np.testing.assert_allclose(ra["w"][:400], rb["w"][:400], atol=5e-3)  # first 2 s


def test_energy_and_torques() -> None:
    m = stickslip.Model(stickslip.RigParams())
    assert m.energy() == 0.0
    n = m.n
    x = m.state
    x[1], x[n + 2] = 0.1, 2.0  # twist of shaft 1, speed of rotor 1
    m.state = x
    p = m.params
    assert m.energy() == pytest.approx(0.5 * p.k_shaft1 * 0.01 + 0.5 * p.J_rotor1 * 4.0)
    # external torque on rotor 1: shaft 2 damping and the bearing's viscous loss
    assert m.external_torque() == pytest.approx(-(p.c_shaft2 + p.b_rotor1) * 2.0)
    dx = m.deriv()
    assert dx[n + 2] == pytest.approx((m.external_torque() - m.friction_torque()) / p.J_rotor1)


def test_chain_of_params_and_repr() -> None:
    m = stickslip.Model(stickslip.DSNParams(n_dof=12), stickslip.SimSettings(h=1e-3))
    ch = m.chain
    assert ch.n == 12 and ch.J.shape == (12,) and np.all(ch.J > 0) and np.all(ch.k > 0)
    m2 = stickslip.Model(ch, stickslip.SimSettings(h=1e-3))
    np.testing.assert_allclose(m2.natural_freqs(), m.natural_freqs())
    assert "DSNParams" in repr(m)


@pytest.mark.parametrize(
    "mode",
    ["switch", "tanh", "lugre"],
)
def test_euler_speed_update_follows_deriv(mode: str, precision: str) -> None:
    """One semi-implicit Euler step moves the speeds by h * (the speed rates of
    ss_model_deriv) up to O(h) (whichever of twists or speeds it updates first),
    in every stick mode: the friction element must act in all of them."""
    fric = stickslip.FrictionParams(law="lugre", mu_s=0.8, mu_c=0.5, w_s=1.0 / 0.9)
    p = stickslip.DS2Params(fric=fric) if mode == "lugre" else stickslip.DS2Params()
    st = stickslip.SimSettings(h=1e-3, stick_mode="tanh" if mode == "tanh" else "switch")
    m = stickslip.Model(p, st, precision=precision)
    m.set_input(40 * np.pi / 30, 120e3)
    m.advance(20_000)
    for _ in range(100_000):  # until slipping forward, well away from rest
        if m.state[2 * m.n - 1] > 0.5:
            break
        m.step()
    assert m.state[2 * m.n - 1] > 0.5
    n, x0 = m.n, m.state
    rate = m.deriv(x0, slip_dir=1)[n : 2 * n]
    assert abs(m.friction_torque()) > 1e3  # the bit's friction acts
    m.step()
    # rates are ~50 rad/s^2 here (bit friction ~1.6e4 N m on 374 kg m^2)
    est = (m.state[n : 2 * n] - x0[n : 2 * n]) / m.h
    np.testing.assert_allclose(est, rate, rtol=0.01, atol=0.5)


def test_free_play_offsets_the_loaded_coupling_by_half_the_play() -> None:
    """Driven steadily against the pad, shaft 1 carries the same torque with and
    without play: its twist is larger by exactly half the play."""
    rig = stickslip.RigParams()
    twists = []
    for play in (0.0, 0.1):
        m = stickslip.Model(rig, stickslip.SimSettings(h=1e-4), precision="double")
        m.set_play(play)
        out = m.run_modified(np.full(30000, 0.6), np.full(30000, 3.0), 10, 1e-3)
        assert np.ptp(out["w"][-500:, 2]) < 0.01           # steady sliding
        twists.append(out["twist"][-1, 1])
    assert twists[1] - twists[0] == pytest.approx(0.05, abs=5e-4)


def test_a_settling_drift_scales_the_pad_force_as_its_formula_says() -> None:
    """run_modified's drift factor 1 + drift_rate t + drift_step exp(-t / drift_tau)
    (t from the run's start) equals that factor applied to the normal force given."""
    rig = stickslip.RigParams()
    n, dt = 4000, 1e-3
    t = np.arange(n) * dt
    u = np.full(n, 0.5)
    runs = []
    for normal, fx in ((np.full(n, 6.0), {"drift_rate": 0.02, "drift_step": 0.5,
                                          "drift_tau": 0.8}),
                       (6.0 * (1 + 0.02 * t + 0.5 * np.exp(-t / 0.8)), {})):
        m = stickslip.Model(rig, stickslip.SimSettings(h=5e-4), precision="double")
        runs.append(m.run_modified(u, normal, 2, dt, **fx)["w"])
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9, atol=1e-12)
    assert np.ptp(runs[0][:, -1]) > 1.0        # the pad acts: the rotor's speed varies


def test_the_angle_harmonics_scale_the_pad_force_as_their_formula_says() -> None:
    """run_modified's angle factors, from the last inertia's angle th at the
    sample's start: (N + A cos(th - phi) + a2 cos 2th + b2 sin 2th) (1 + b cos(th
    - phi) + c2 cos 2th + s2 sin 2th + c3 cos 3th + s3 sin 3th), equal those
    factors applied to the normal force given along the same trajectory."""
    rig = stickslip.RigParams()
    n, dt = 3000, 1e-3
    u, normal = np.full(n, 0.6), np.full(n, 4.0)
    fx = {"pos_amp": 0.1, "pos_phase": 0.7, "pos_add": 0.8, "pos_harmonics": (0.1, -0.2, 0.15, 0.05),
          "pos_add2": (0.3, -0.4)}
    m = stickslip.Model(rig, stickslip.SimSettings(h=5e-4), precision="double")
    out = m.run_modified(u, normal, 2, dt, **fx)
    th = np.concatenate([[0.0], out["theta"][:-1]])          # at each sample's start
    c2, s2, c3, s3 = fx["pos_harmonics"]
    once = np.cos(th - fx["pos_phase"])
    factor = (1 + fx["pos_amp"] * once + c2 * np.cos(2 * th) + s2 * np.sin(2 * th)
              + c3 * np.cos(3 * th) + s3 * np.sin(3 * th))
    given = (normal + fx["pos_add"] * once + 0.3 * np.cos(2 * th) - 0.4 * np.sin(2 * th)) * factor
    m = stickslip.Model(rig, stickslip.SimSettings(h=5e-4), precision="double")
    plain = m.run_modified(u, given, 2, dt)
    np.testing.assert_allclose(out["w"], plain["w"], rtol=1e-7, atol=1e-9)
    assert np.ptp(th) > 4 * np.pi and np.ptp(factor) > 0.5     # turns, and the factor moves


def test_free_play_out_of_range_names_the_field_and_changes_nothing() -> None:
    m = stickslip.Model(stickslip.RigParams(), precision="double")
    m.set_play(0.05)
    with pytest.raises(stickslip.ParameterError, match=r"input\.play = 1\.5 .*\[0, 1\]"):
        m.set_play(1.5)
    assert m.cdata.play_half == pytest.approx(0.025)


def test_a_restart_from_the_runs_own_state_changes_nothing_and_one_elsewhere_does() -> None:
    """Multiple shooting (run_modified's resets): restarted from the state the run
    itself had, the run is bit-identical; restarted at rest with an untwisted
    shaft, rotor 1 sticks under the pad; NaN keeps a state."""
    u, normal = np.full(3000, 0.3), np.full(3000, 10.0)

    def run(at=None, state=None):
        m = stickslip.Model(stickslip.RigParams(), stickslip.SimSettings(h=1e-4),
                            precision="double")
        return m.run_modified(u, normal, 10, 1e-3, reset_at=at, reset_state=state)

    free = run()
    k = np.array([1000, 2000])
    own = np.column_stack([free["w"][k - 1, 0], free["w"][k - 1, 2],
                           free["twist"][k - 1, 1:].sum(axis=1), free["theta"][k - 1]])
    assert np.array_equal(run(k, own)["w"], free["w"])
    assert np.array_equal(run(k, np.full((2, 4), np.nan))["w"], free["w"])
    rest = run(k[:1], np.array([[0.0, 0.0, 0.0, free["theta"][999]]]))
    assert np.array_equal(rest["w"][:1000], free["w"][:1000])
    assert rest["stuck"][1000] and rest["w"][1000, 2] == 0.0
    assert rest["theta"][1000] == pytest.approx(free["theta"][999])
    with pytest.raises(ValueError, match="reset_at ascending"):
        run(k[::-1], own)
