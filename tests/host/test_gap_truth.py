"""The second truth source (stickslip.gap_truth): an independent simulator of
the rig, checked against sim_c's rig model (the two implementations share no
code), against physics with known answers, and through the CSV path a user's
data takes (gap_io).

Cross-check figures (the tolerances below sit just above them): against sim_c
at RK4, h = 1e-4, the encoder angles agree to 1e-4 count with a Coulomb pad
(mu_s = mu_c, where sim_c's tabulated friction curve is exact; every count and
stuck flag equal), to 0.18 count over 2 s of slip and to 1.7 counts over 3 s of
stick-slip with the Stribeck pad (sim_c evaluates the curve by 32 chords over
8 w_s, the truth exactly). The truth with J_rotor1 2 % off misses by 5 / 7.7 /
28.5 counts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stickslip import gap_rig as GR
from stickslip import gap_truth as T
from stickslip.params import RigParams
from stickslip.sim import Model, SimSettings

COUNT = T.CPR / (2 * math.pi)           # counts per rad
#: a short plan for per-form checks: a slip segment, then a stick-slip one
SHORT_PLAN = [[(1.5, 0.6, 5.0), (1.5, 0.32, 11.0)]]


def _sim_c(rp: RigParams, duty: np.ndarray, cmd: np.ndarray) -> dict[str, np.ndarray]:
    """sim_c's rig model (RK4 at 1e-4 s), sampled as the truth: after each sample."""
    m = Model(rp, SimSettings(h=1e-4, integrator="rk4"), precision="double")
    o = m.run_modified(duty, cmd, 10, 1e-3)
    th1 = o["theta"]
    return {"theta_m": th1 + o["twist"][:, 1] + o["twist"][:, 2], "theta_1": th1,
            "stuck": o["stuck"]}


def _compare(p: dict[str, float], rp: RigParams, duty: np.ndarray, cmd: np.ndarray
             ) -> dict[str, float]:
    ref = _sim_c(rp, duty, cmd)
    o = T.Plant(p).run(duty, cmd, record_true=True)
    return {"motor": float(np.max(np.abs(ref["theta_m"] - o["theta"][:, 0])) * COUNT),
            "rotor1": float(np.max(np.abs(ref["theta_1"] - o["theta"][:, 2])) * COUNT),
            "counts_equal": float(np.mean(np.floor(ref["theta_1"] * COUNT) == o["count_rotor1"])),
            "stuck_equal": float(np.mean(ref["stuck"] == o["stuck"])),
            "stuck": float(np.mean(o["stuck"]))}


def test_nominal_parameters_are_the_c_defaults() -> None:
    p, rp = T.nominal(), RigParams()
    assert p["k_shaft2"] == rp.k_shaft2 and p["fric.mu_s"] == rp.fric.mu_s
    assert p["motor_Kt"] == rp.motor_Kt and p["tc_rotor1"] == rp.tc_rotor1


# ---- the cross-check against sim_c --------------------------------------------------------


def test_agrees_with_sim_c_coulomb_pad_exactly() -> None:
    """mu_s = mu_c: sim_c's friction table is exact, so the two integrations of
    the same ODE must agree far below a count, through stops, stick and
    break-away (duty steps down to 0.05 and 0 and back)."""
    rp = RigParams()
    rp.fric.mu_s = rp.fric.mu_c = 0.4
    p = T.nominal()
    p["fric.mu_s"] = p["fric.mu_c"] = 0.4
    duty = np.concatenate([np.full(700, 0.6), np.full(800, 0.05), np.full(700, 0.6),
                           np.full(800, 0.0)])
    c = _compare(p, rp, duty, np.full(len(duty), 8.0))
    assert c["stuck"] > 0.1                          # it does stop and stick
    assert c["motor"] < 0.01 and c["rotor1"] < 0.01, c
    assert c["counts_equal"] == 1.0 and c["stuck_equal"] == 1.0, c


@pytest.mark.parametrize("case,duty,force,bound", [
    ("slip", 0.6, 3.0, 0.5),            # 2 s: measured 0.15 / 0.18 counts
    ("stick-slip", 0.3, 10.0, 2.5),     # 3 s: measured 1.24 / 1.70 counts
])
def test_agrees_with_sim_c_stribeck(case: str, duty: float, force: float, bound: float) -> None:
    n = 2000 if case == "slip" else 3000
    c = _compare(T.nominal(), RigParams(), np.full(n, duty), np.full(n, force))
    print(case, c)
    assert c["motor"] < bound and c["rotor1"] < bound, c
    assert c["stuck_equal"] >= 0.995, c
    if case == "stick-slip":
        assert c["stuck"] > 0.05


# ---- physics -----------------------------------------------------------------------------


def _held_rotor(torque_ratio: float) -> tuple[T.Plant, list[float], float]:
    """Rotor 1 at rest behind a shaft 2 twisted to torque_ratio x the static
    limit, rotor 2 and the motor too heavy to move: a constant torque."""
    p = T.nominal()
    p.update(J_motor=1e9, J_rotor2=1e9, c_shaft2=0.0, b_rotor1=0.0)
    pl = T.Plant(p)
    N = 10.0
    limit = p["r_brake"] * N * p["fric.mu_s"] + p["tc_rotor1"]
    x, _ = pl.rest_state()
    x[1] = torque_ratio * limit / p["k_shaft2"]      # rotor 2's angle: the twist
    return pl, x, N


def test_stick_slip_threshold_and_stick_held_exactly() -> None:
    pl, x, N = _held_rotor(0.999)
    stuck = True
    for _ in range(20000):                           # 2 s
        x, stuck = pl.step(x, stuck, 0.0, N, 1.0)
        assert stuck and x[5] == 0.0 and x[2] == 0.0  # exactly at rest, no chatter
    pl, x, N = _held_rotor(1.001)
    x, stuck = pl.step(x, True, 0.0, N, 1.0)
    assert not stuck and x[5] > 0.0                  # breaks away within the first step
    excess = 0.001 * pl._limit(x, N, 1.0) / pl.p["k_shaft2"]   # twist beyond the limit
    for _ in range(1000):          # slips, unwinding shaft 2 (rotor 2 held), and sticks again
        x, stuck = pl.step(x, stuck, 0.0, N, 1.0)
    assert stuck and 1.5 * excess < x[2] < 3.0 * excess


def _free_chain() -> tuple[T.Plant, list[float]]:
    """No losses, no pad, motor decoupled (Kt = Ke = 0): a conservative chain."""
    p = T.nominal()
    p.update(motor_Kt=0.0, motor_Ke=0.0, c_shaft1=0.0, c_shaft2=0.0, b_motor=0.0,
             b_rotor2=0.0, b_rotor1=0.0, tc_motor=0.0, tc_rotor2=0.0, tc_rotor1=0.0)
    pl = T.Plant(p)
    x, _ = pl.rest_state()
    x[0], x[3], x[5] = 0.3, 2.0, -3.0                # a twist and speeds
    return pl, x


def _energy(p: dict[str, float], x: list[float]) -> float:
    return (0.5 * (p["J_motor"] * x[3] ** 2 + p["J_rotor2"] * x[4] ** 2
                   + p["J_rotor1"] * x[5] ** 2)
            + 0.5 * p["k_shaft1"] * (x[0] - x[1]) ** 2 + 0.5 * p["k_shaft2"] * (x[1] - x[2]) ** 2)


def test_energy_of_the_free_chain_is_kept_to_the_integrators_order() -> None:
    errs = []
    for h in (4e-4, 2e-4):
        pl, x = _free_chain()
        e0 = _energy(pl.p, x)
        for _ in range(round(2.0 / h)):
            x = pl._rk4(x, h, 1, 0.0, 0.0, 1.0)      # slipping, pad force 0
        errs.append(abs(_energy(pl.p, x) - e0) / e0)
    print("relative energy error over 2 s at h = 4e-4, 2e-4:", errs)
    assert errs[1] < 1e-9
    assert errs[0] / errs[1] > 16                    # RK4: O(h^4) or better per unit time
    pl, x = _free_chain()                            # and at the module's step
    e0 = _energy(pl.p, x)
    stuck = False
    for _ in range(20000):
        x, stuck = pl.step(x, stuck, 0.0, 0.0, 1.0)
    assert abs(_energy(pl.p, x) - e0) / e0 < 1e-11


def test_first_natural_frequency_of_the_locked_motor_chain() -> None:
    p = T.nominal()
    p.update(J_motor=1e12, c_shaft1=0.0, c_shaft2=0.0, b_rotor2=0.0, b_rotor1=0.0,
             tc_rotor2=0.0, tc_rotor1=0.0, motor_Kt=0.0, motor_Ke=0.0)
    k1, k2, J2, J1 = p["k_shaft1"], p["k_shaft2"], p["J_rotor2"], p["J_rotor1"]
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    M = np.diag([J2, J1])
    lam, vec = np.linalg.eig(np.linalg.solve(M, K))
    i = int(np.argmin(lam.real))
    w1 = math.sqrt(lam.real[i])
    mode = vec[:, i].real / vec[1, i].real
    pl = T.Plant(p)
    x, _ = pl.rest_state()
    x[1], x[2] = 0.05 * mode[0], 0.05 * mode[1]      # released in the first mode
    n = 40000                                        # 4 s
    th1 = np.zeros(n)
    stuck = False
    for k in range(n):
        x, stuck = pl.step(x, stuck, 0.0, 0.0, 1.0)
        th1[k] = x[2]
    t = (np.arange(n) + 1) * T.H
    s = np.sign(th1)
    up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    tc = t[up] - th1[up] * (t[up + 1] - t[up]) / (th1[up + 1] - th1[up])
    w_meas = 2 * math.pi / float(np.mean(np.diff(tc)))
    print(f"first mode: analytic {w1:.6f} rad/s, simulated {w_meas:.6f} rad/s")
    assert abs(w_meas / w1 - 1.0) < 1e-5


# ---- effect forms ---------------------------------------------------------------------------


def _speeds(run: dict[str, np.ndarray]) -> list[np.ndarray]:
    out = []
    for c in ("motor_counts", "rotor_counts"):
        th = run[c] / COUNT
        out.append((th[GR.WINDOW:] - th[:-GR.WINDOW]) * (T.RATE / GR.WINDOW))
    return out


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    return T.generate(T.CaseSpec(1, "none"), plans=SHORT_PLAN).runs[0]


@pytest.mark.parametrize("key", list(T.FORMS))
def test_each_form_changes_the_outputs_and_vanishes_at_zero(key: str,
                                                            reference: dict[str, np.ndarray]
                                                            ) -> None:
    form = T.FORMS[key]
    kind = "outside" if form.effect == "outside" else "effect"
    spec = T.CaseSpec(1, kind, key, 0.5)
    run = T.generate(spec, plans=SHORT_PLAN,
                     fx_override=form.draw(np.random.default_rng(0), 0.5)).runs[0]
    # visible: the encoder speeds (10 ms windows) or the force reading differ by
    # more than their noise (one count over the window: 0.125 rad/s sd; the load cell)
    sd_w = GR.encoder_speed(np.zeros(20), 2 * math.pi / T.CPR, T.RATE)[1]
    dw = [float(np.sqrt(np.mean((a - b) ** 2)))
          for a, b in zip(_speeds(run), _speeds(reference))]
    df = float(np.sqrt(np.mean((run["force_N"] - reference["force_N"]) ** 2)))
    assert max(dw) > 1.2 * sd_w or df > 0.4, (key, dw, df)
    zero = T.generate(spec, plans=SHORT_PLAN, fx_override=form.zero()).runs[0]
    for c in T.CSV_COLUMNS:
        assert np.array_equal(zero[c], reference[c]), (key, c)


def test_cases_span_the_kinds_and_name_real_candidates() -> None:
    cs = T.cases()
    assert 24 <= len(cs) <= 40
    assert {c.kind for c in cs} == {"effect", "none", "outside", "param", "shifted"}
    names = {e.name for e in GR.library()}
    eff = [c for c in cs if c.kind == "effect"]
    assert all(c.expected in names for c in eff)
    for e in {"actuator_lag", "sensor_delay", "position_friction", "backlash", "friction_drift",
              "friction_hysteresis", "deadband_saturation", "bearing_coulomb"}:
        assert len({c.form for c in eff if c.expected == e}) >= 2, e
    assert all(c.expected is None for c in cs if c.kind != "effect")
    short = T.cases(short=True)
    assert 8 <= len(short) <= 10 and {c.kind for c in short} == {c.kind for c in cs}
    assert len({c.name for c in cs}) == len(cs)


# ---- files -------------------------------------------------------------------------------


def test_csv_round_trip_through_gap_io(tmp_path) -> None:
    spec = T.CaseSpec(5, "effect", "sensor_delay/antialias2", 0.6)
    data = T.generate(spec, plans=[[(1.0, 0.5, 6.0), (1.0, 0.3, 10.0)]] * 2)
    runs = T.load_case(T.write_case(data, tmp_path / spec.name))
    truth = T.load_truth(tmp_path / spec.name)
    assert truth["spec"]["form"] == spec.form and truth["effect"]["values"] == data.fx
    assert [r.name for r in runs] == ["run0", "run1"]
    # recorded one after the other, as the experimenter knows
    assert runs[0].previous is None and runs[1].previous is runs[0]
    assert runs[1].rest_s == T.PAUSE_S == truth["pause_between_runs_s"]
    step = 2 * math.pi / T.CPR
    for r, d in zip(runs, data.runs):
        assert r.rate_hz == pytest.approx(T.RATE, rel=1e-12)
        assert np.array_equal(r.inputs["duty"], d["duty"])
        assert np.array_equal(r.inputs["force_cmd"], d["force_cmd_N"])
        assert np.array_equal(r.outputs["force"], d["force_N"])
        assert np.allclose(r.signals["theta_rotor1"], (d["rotor_counts"] + 0.5) * step,
                           rtol=0, atol=1e-12)
        assert np.allclose(r.signals["theta_motor"], (d["motor_counts"] + 0.5) * step,
                           rtol=0, atol=1e-12)
        w, sd = GR.encoder_speed(r.signals["theta_motor"], step, r.rate_hz)
        assert np.array_equal(r.outputs["w_motor"], w, equal_nan=True)
        assert r.noise["w_motor"] == pytest.approx(sd)
        assert r.noise["force"] == pytest.approx(math.hypot(data.force_noise_sd,
                                                            T.FORCE_GAIN / math.sqrt(12)))
        # the reading is the ADC's: a whole count, mid-step
        assert np.allclose(np.modf(r.outputs["force"] / T.FORCE_GAIN)[0], 0.5)


@pytest.mark.parametrize("shift", [1, -1, 2])
def test_a_shifted_case_is_exactly_shifted(shift: int) -> None:
    plans = [[(0.6, 0.5, 6.0), (0.6, 0.3, 11.0)]]
    ref = T.generate(T.CaseSpec(3, "none"), plans=plans).runs[0]
    run = T.generate(T.CaseSpec(3, "shifted", shift=shift), plans=plans).runs[0]
    n = len(ref["duty"])
    k = np.arange(max(shift, 0), n + min(shift, 0))
    for c in ("duty", "force_cmd_N", "time_ms"):
        assert np.array_equal(run[c], ref[c])         # the inputs stay where they were
    for c in ("motor_counts", "rotor_counts", "force_adc", "force_N"):
        assert np.array_equal(run[c][k], ref[c][k - shift]), c
        assert not np.array_equal(run[c], ref[c]), c
    if shift > 0:                                     # logged late: rest before the run
        assert np.all(run["motor_counts"][:shift] == 0)
