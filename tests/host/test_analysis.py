"""The analysis library against known answers: analytic transients, the rig's
stick-slip limit cycle (C model), a linear chain's natural frequencies, the
continuous drill string; and the analyze / convergence commands."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from host_helpers import control_rate, dominant_frequency, write_recording

from stickslip import analysis, analysis_plots, cli, metrics, protocol
from stickslip.analysis import Regime
from stickslip.convergence import continuous_freqs, convergence_study, settled_n
from stickslip.recorder import Recorder
from stickslip.sim import ChainParams, DSNParams, Model, RigParams, SimSettings
from stickslip.virtual_rig import VirtualRig

H = 5e-4  # rig step, s
STICK_SLIP = (0.3, 10.0)  # duty, pad force N: period ~0.26 s, ~12 % stuck
STEADY = (0.3, 1.0)  # low force: the bit never sticks, the oscillation decays


def rig_run(duty: float, force: float, duration: float) -> dict[str, np.ndarray]:
    m = Model(RigParams(), SimSettings(h=H))
    m.set_input(duty, force)
    return m.run(int(round(duration / H)), record_every=2)  # 1 kHz


@pytest.fixture(scope="module")
def stick_slip() -> dict[str, np.ndarray]:
    return rig_run(*STICK_SLIP, 20.0)


@pytest.fixture(scope="module")
def steady() -> dict[str, np.ndarray]:
    return rig_run(*STEADY, 20.0)


# ---- steady state -------------------------------------------------------------------


def test_steady_state_of_an_analytic_decaying_transient() -> None:
    """y = 5 + (1 + B e^(-t/tau)) sin(2 pi t / T): with tol = 2 % of max(|mean|,
    range) = 0.1 the extrema settle at t* = tau ln(B / 0.1)."""
    period, tau, b = 0.25, 3.0, 2.0
    t = np.arange(0.0, 40.0, 1e-3)
    y = 5 + (1 + b * np.exp(-t / tau)) * np.sin(2 * np.pi * t / period)
    t_star = tau * math.log(b / 0.1)
    t0 = analysis.steady_state_start(t, y, rtol=0.02)
    assert t0 is not None and abs(t0 - t_star) <= period, (t0, t_star)


def whole_cycles(t: np.ndarray, w: np.ndarray, t_from: float) -> np.ndarray:
    """w over the whole cycles after t_from (between the first and last upward
    mean crossings): a fractional cycle would bias the mean."""
    tc = metrics.crossing_times(t[t >= t_from], w[t >= t_from])
    return w[(t >= tc[0]) & (t < tc[-1])]


def test_steady_state_of_the_rig_spin_up(stick_slip: dict[str, np.ndarray]) -> None:
    """From rest into stick-slip: the detected start lies between the last peak
    of the bit speed outside the final band (+-tol) and the first one inside it,
    and the metrics from there equal those of the last 5 s."""
    t, w = stick_slip["t"], stick_slip["w_last"]
    t0 = analysis.steady_state_start(t, w, rtol=0.02)
    tp, wp = metrics.peak_times(t, w)
    final = wp[tp > 15.0]
    tol = 0.02 * max(w[t > 15].mean(), np.ptp(w[t > 15]))
    outside = (wp < final.min() - tol) | (wp > final.max() + tol)
    last_out, first_in = tp[outside][-1], tp[~outside & (tp > tp[outside][-1])][0]
    print(f"\nrig spin-up: steady from {t0:.3f} s (last peak outside the band "
          f"{last_out:.3f} s, first inside {first_in:.3f} s)")
    assert t0 is not None and last_out - 0.3 < t0 < first_in, (t0, last_out, first_in)
    assert 0.5 < t0 < 3.0  # the spin-up takes a few cycles, not the whole record
    a, b = whole_cycles(t, w, t0), whole_cycles(t, w, 15.0)
    assert a.mean() == pytest.approx(b.mean(), rel=0.01)
    assert metrics.severity(a) == pytest.approx(metrics.severity(b), rel=0.02)


def test_steady_state_none_for_drift_and_short_records(stick_slip: dict[str, np.ndarray]) -> None:
    t = np.arange(0.0, 20.0, 1e-3)
    ramp = 1 + 0.1 * t + np.sin(2 * np.pi * t / 0.25)  # mean drifts 0.1 rad/s per s
    assert analysis.steady_state_start(t, ramp) is None
    creep = 2 + 0.1 * t  # no oscillation: fixed windows, still creeping at the end
    assert analysis.steady_state_start(t, creep) is None
    short = stick_slip["t"] < 1.5  # cut during the spin-up
    assert analysis.steady_state_start(stick_slip["t"][short], stick_slip["w_last"][short]) is None
    assert analysis.steady_state_start(t, np.full_like(t, 3.0)) == pytest.approx(0.0)


# ---- stick-slip, severity ---------------------------------------------------------


def test_stick_slip_set_point_is_classified_with_its_cycle(
        stick_slip: dict[str, np.ndarray]) -> None:
    t, w = stick_slip["t"], stick_slip["w_last"]
    t0 = analysis.steady_state_start(t, w)
    ss = analysis.classify_stick_slip(t, w, t_start=t0)
    model_stuck = stick_slip["stuck"][t >= t0].mean()  # the C model's own stick flag
    print(f"\nstick-slip set-point: {ss.regime.value}, period {ss.period_s:.4f} s, stuck "
          f"{100 * ss.stick_fraction:.2f} % (model flag {100 * model_stuck:.2f} %), "
          f"{ss.stick_phases_per_cycle:.3f} stick phases per cycle, severity {ss.severity:.3f}")
    assert ss.regime is Regime.STICK_SLIP
    assert ss.period_s == pytest.approx(0.257, rel=0.02)
    assert ss.stick_fraction == pytest.approx(model_stuck, abs=0.01)
    assert 0.10 < ss.stick_fraction < 0.15
    assert ss.stick_phases_per_cycle == pytest.approx(1.0, abs=0.03)
    assert ss.w_min_rad_s == 0.0 and ss.backward_fraction == 0.0
    durations = np.diff(ss.stuck_intervals_s, axis=1).ravel()
    assert np.median(durations) == pytest.approx(ss.stick_fraction * ss.period_s, rel=0.05)
    verdict = analysis.assess_severity(t, w, t_start=t0)
    assert not verdict.accepted and verdict.severity > 1.0


def test_low_force_set_point_is_steady_rotation(steady: dict[str, np.ndarray]) -> None:
    t, w = steady["t"], steady["w_last"]
    t0 = analysis.steady_state_start(t, w)
    ss = analysis.classify_stick_slip(t, w, t_start=t0)
    print(f"\nlow-force set-point: {ss.regime.value} from {t0:.2f} s, severity "
          f"{ss.severity:.4f}, stuck {ss.stick_fraction}")
    assert ss.regime is Regime.STEADY
    assert ss.n_stick_phases == 0 and ss.stick_fraction == 0.0
    assert ss.w_min_rad_s > 0.9 * ss.w_mean_rad_s
    verdict = analysis.assess_severity(t, w, t_start=t0)
    assert verdict.accepted and verdict.severity < 0.05


def test_regimes_of_shaped_signals() -> None:
    t = np.arange(0.0, 10.0, 1e-3)
    osc = 4 + 1.0 * np.sin(2 * np.pi * t / 0.3)  # severity 0.25, never below 3
    assert analysis.classify_stick_slip(t, osc).regime is Regime.OSCILLATION
    back = 2 * np.sin(2 * np.pi * t / 0.3) + 1.5  # dips to -0.5 rad/s
    r = analysis.classify_stick_slip(t, back)
    assert r.regime is Regime.BACKWARD and r.backward_fraction > 0.05
    assert analysis.classify_stick_slip(t, np.zeros_like(t)).regime is Regime.STUCK
    np.testing.assert_array_equal(analysis.accepted(np.array([0.2, 0.5, 0.7, np.nan])),
                                  [True, True, False, False])


# ---- spectra --------------------------------------------------------------------------


def test_psd_peak_is_the_stick_slip_frequency(stick_slip: dict[str, np.ndarray]) -> None:
    t, w = stick_slip["t"], stick_slip["w_last"]
    st = t >= 2.0
    period = metrics.limit_cycle(t, w, t_start=2.0).period
    sp = analysis.psd(t[st], w[st])
    f_cycle = 1.0 / period
    print(f"\nPSD peaks {np.round(sp.peaks_hz, 4)} Hz, 1/period {f_cycle:.4f} Hz, "
          f"resolution {sp.resolution_hz:.3f} Hz")
    assert abs(sp.peaks_hz[0] - f_cycle) <= sp.resolution_hz
    # the parabolic refinement does better than a bin; and the harmonics of the
    # non-sinusoidal cycle sit at integer multiples
    np.testing.assert_allclose(sp.peaks_hz[:3], f_cycle * np.arange(1, 4),
                               atol=0.25 * sp.resolution_hz)


def test_frf_of_a_noise_driven_linear_chain_peaks_at_its_natural_frequencies() -> None:
    """The rig's 3-inertia chain, torque drive, no friction or Coulomb losses
    (linear: a rigid-body mode and two elastic ones), driven by held white
    noise; structural damping x3 so each resonance decays within one segment."""
    rig = Model(RigParams()).chain
    ch = ChainParams(**{**rig.__dict__, "drive": "torque", "tc": np.zeros(3), "c": 3 * rig.c})
    m = Model(ch, SimSettings(h=1e-3))
    hold, rng = 5, np.random.default_rng(7)
    u = 0.5 * rng.standard_normal(int(120.0 / (hold * 1e-3)))
    w = []
    for ui in u:
        m.set_input(float(ui), 0.0)
        w.append(m.run(hold, 1)["w_last"])
    y = np.concatenate(w)
    t = np.arange(y.size) * 1e-3
    fr = analysis.frf(t, np.repeat(u, hold), y, nperseg=8192)
    fn = m.natural_freqs()[1:] / (2 * np.pi)
    print(f"\nFRF peaks {np.round(fr.peaks_hz, 4)} Hz, natural {np.round(fn, 4)} Hz, "
          f"resolution {fr.resolution_hz:.3f} Hz")
    assert fr.peaks_hz.size == 2
    assert np.all(np.abs(fr.peaks_hz - fn) <= fr.resolution_hz)


# ---- bifurcation points, Poincare, limit cycle ---------------------------------------


def test_period_one_orbit_collapses_on_the_poincare_section(
        stick_slip: dict[str, np.ndarray]) -> None:
    t, w = stick_slip["t"], stick_slip["w_last"]
    pair = np.column_stack([stick_slip["phi"][:, -1], stick_slip["w"][:, 0]])
    ps = analysis.poincare_section(t, w, pair, t_start=3.0)
    bp = analysis.bifurcation_points(t, w, t_start=3.0)
    print(f"\nrig limit cycle: {ps.points.shape[0]} Poincare points, relative spread "
          f"{ps.relative_spread:.2e}; maxima spread {np.ptp(bp.maxima_rad_s):.3g} rad/s")
    assert ps.points.shape[0] >= 60 and ps.relative_spread < 0.005
    assert np.ptp(bp.maxima_rad_s) < 0.01 * bp.maxima_rad_s.mean()
    np.testing.assert_array_equal(bp.minima_rad_s, 0.0)  # one stick phase per cycle
    orbit = analysis.limit_cycle_orbit(t, pair[:, 0], w, n_cycles=3, t_start=3.0)
    assert orbit.n_cycles == 3 and orbit.period_s == pytest.approx(0.2572, rel=0.005)
    assert orbit.t_s[-1] - orbit.t_s[0] == pytest.approx(3 * orbit.period_s, abs=2e-3)


def test_period_two_and_quasi_periodic_orbits_do_not_collapse() -> None:
    t = np.arange(0.0, 60.0, 1e-3)
    om = 2 * np.pi / 0.5
    sub = np.sin(om * t / 2 + 0.7)  # period doubling: a subharmonic component
    x2 = 3 + np.sin(om * t) + 0.4 * sub
    # states from the signal alone (slope and a quarter-period delay, a delay
    # embedding), so that only the signal's own period decides the section
    lag = int(round(0.125 / 1e-3))
    ps2 = analysis.poincare_section(t[lag:], x2[lag:],
                                    np.column_stack([np.gradient(x2, t), x2])[:-lag])
    pts = np.sort(ps2.points[:, 1])
    gaps = np.diff(pts)
    print(f"\nperiod 2: relative spread {ps2.relative_spread:.3g}", end="")
    assert ps2.relative_spread > 0.02  # vs < 0.005 for the rig's period-1 cycle
    assert gaps.max() > 10 * np.median(gaps)  # two clusters, not a smear
    maxima = analysis.bifurcation_points(t, x2).maxima_rad_s
    assert np.ptp(maxima) > 0.3 and np.unique(np.round(maxima, 2)).size == 2
    xq = 3 + np.sin(om * t) + 0.4 * np.sin(om * math.sqrt(2) * t)  # incommensurate
    psq = analysis.poincare_section(t[lag:], xq[lag:],
                                    np.column_stack([np.gradient(xq, t), xq])[:-lag])
    print(f"; quasi-periodic: {psq.relative_spread:.3g}")
    assert psq.relative_spread > 0.02


# ---- convergence of the N-DOF string -------------------------------------------------


def test_continuous_reference_of_a_uniform_rod() -> None:
    """BHA with the pipe's section: one fixed-free rod, omega_k = (2k-1) pi c / (2 L)."""
    p = DSNParams(od_bha=DSNParams().od_pipe, id_bha=DSNParams().id_pipe)
    c = math.sqrt(p.shear_modulus / p.density)
    want = (2 * np.arange(1, 4) - 1) * np.pi * c / (2 * (p.L_pipe + p.L_bha))
    np.testing.assert_allclose(continuous_freqs(p), want, rtol=1e-9)


def test_lumped_string_converges_to_the_continuous_one() -> None:
    study = convergence_study(n_max=40)
    err = study.rel_error
    i = {int(n): k for k, n in enumerate(study.n)}
    print(f"\ncontinuous string: {np.round(study.reference_rad_s, 5)} rad/s; error at N=15 "
          f"{np.round(100 * err[i[15]], 3)} %, at N=40 {np.round(100 * err[i[40]], 3)} %; "
          f"settled {study.settled}")
    assert study.reference == "continuous"
    # the C model at the largest N agrees with the analytic string (independent check)
    w64 = Model(DSNParams(n_dof=64)).natural_freqs()[:3]
    np.testing.assert_allclose(w64, study.reference_rad_s, rtol=1e-3)
    # lumped inertias lower the frequencies: every error is negative once N has the mode
    assert np.all(err[i[4]:] < 0)
    # converging like 1/N^2 (lumped-mass discretisation), modes 2 and 3
    ratio = err[i[40], 1:] / err[i[20], 1:]
    assert np.all((ratio > 0.15) & (ratio < 0.35)), ratio
    # monotone up to the small steps where one more element goes to the BHA
    steps = np.diff(study.freqs_rad_s[i[4]:], axis=0) / study.freqs_rad_s[i[4] + 1:]
    assert steps.min() > -1e-3
    # the reference settles near 15 DOF: here the 3rd mode is within 1 % from N = 15
    assert abs(err[i[15], 1]) < 0.004 and abs(err[i[15], 2]) < 0.011
    assert 6 <= study.settled[2][0.01] <= 10 and 13 <= study.settled[3][0.01] <= 17
    assert study.settled[3][0.005] > study.settled[3][0.01]


def test_settled_n_needs_the_error_to_stay_small() -> None:
    n = np.arange(2, 8)
    assert settled_n(n, np.array([0.5, 0.02, 0.005, 0.02, 0.004, 0.001]), 0.01) == 6
    assert settled_n(n, np.array([0.5, 0.02, 0.005, 0.002, 0.004, 0.02]), 0.01) is None
    assert settled_n(n, np.array([np.nan, 0.005, 0.005, 0.002, 0.004, 0.001]), 0.01) == 3


# ---- figures and commands ------------------------------------------------------------


def test_sweep_figures_from_plain_arrays(tmp_path: Path) -> None:
    rpm = np.linspace(40, 140, 6)
    wob = np.linspace(40, 190, 5)
    xx, yy = np.meshgrid(rpm, wob)
    sev = np.clip(1.6 - xx / 100 + yy / 300, 0, None)
    stick = np.where(sev > 0.9, 0.1, 0.0)
    up = [np.array([v, 2 * v]) if v < 100 else np.array([v]) for v in rpm / 10]
    down = [np.array([v, 2 * v]) if v < 80 else np.array([v]) for v in rpm / 10]
    paths = [
        analysis_plots.severity_curve(rpm, sev[0], tmp_path / "c.png",
                                      second=(rpm, sev[1], "experiment")),
        analysis_plots.severity_map(rpm, wob, sev, tmp_path / "m.png", stick_fraction=stick),
        analysis_plots.severity_surface(rpm, wob, sev, tmp_path / "s.png"),
        analysis_plots.bifurcation_diagram(rpm, up, tmp_path / "b.png", param_down=rpm[::-1],
                                           points_down=down[::-1]),
    ]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 15_000
    with pytest.raises(ValueError, match="one array per parameter"):
        analysis_plots.bifurcation_diagram(rpm, up[:-1], tmp_path / "x.png")


def test_convergence_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["convergence", "--n-max", "20", "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "convergence.json").read_text())
    assert d["reference"] == "continuous" and d["n_dof"][-1] == 20
    assert d["settled_n"]["mode_3"]["0.01"] == 15
    assert (tmp_path / "convergence.png").stat().st_size > 20_000
    assert "mode 3: within 1 % from N = 15" in capsys.readouterr().out
    assert cli.main(["convergence", "--n-max", "2", "--out", str(tmp_path)]) == 2
    assert "--n-max 2" in capsys.readouterr().err
    assert cli.main(["convergence", "--n-max", "99", "--out", str(tmp_path)]) == 2


def test_analyze_a_simulate_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim"
    assert cli.main(["simulate", "rig", "--u", "0.3", "--normal", "10", "--duration", "12",
                     "--out", str(out)]) == 0
    assert cli.main(["analyze", str(out.with_suffix(".npz")), "--out", str(tmp_path / "a")]) == 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["stick_slip"]["regime"] == "stick_slip" and s["steady_state"]["detected"]
    assert s["severity"]["accepted"] is False
    assert abs(s["psd"]["peaks_hz"][0] - s["psd"]["cycle_frequency_hz"]) <= \
        s["psd"]["resolution_hz"]
    for f in ("overview", "phase_plane", "poincare", "psd"):
        assert (tmp_path / "a" / f"{f}.png").stat().st_size > 15_000
    assert "regime             stick_slip" in capsys.readouterr().out


def _recording_of_a_host_run(path: Path, duty: float, force: float, duration: float) -> None:
    """A recording as `stickslip run` writes it, from the host model at 1 kHz:
    exact speeds, x4 encoder counts (2048 CPR) of motor and rotor 1."""
    r = rig_run(duty, force, duration)
    theta_r = r["theta"]
    theta_m = theta_r + r["phi"][:, 1] + r["phi"][:, 2]  # phi_j = theta_(j-1) - theta_j
    rows = np.zeros(r["t"].size, dtype=protocol.TELEMETRY_DTYPE)
    rows["step"] = np.arange(rows.size)
    rows["t_us"] = np.round(r["t"] * 1e6).astype(np.uint32)
    rows["count_motor"] = np.floor(theta_m / (2 * np.pi) * 2048).astype(np.int32)
    rows["count_rotor"] = np.floor(theta_r / (2 * np.pi) * 2048).astype(np.int32)
    rows["w_motor"], rows["w_rotor"] = r["w"][:, 0], r["w_last"]
    rows["force"] = force
    units = {n: "-" for n in protocol.TELEMETRY_DTYPE.names}
    with Recorder(path, protocol.TELEMETRY_DTYPE, units=units, rate_hz=1000.0,
                  params={"CPR_MOTOR": 2048, "CPR_ROTOR": 2048}) as rec:
        rec.event("setpoint", board_time_s=0.0, requested={"duty": duty, "force_n": force})
        rec.append(rows)


def test_analyze_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "rec"
    _recording_of_a_host_run(rec, *STICK_SLIP, 10.0)
    assert cli.main(["analyze", str(rec)]) == 0
    s = json.loads((rec / "analysis" / "summary.json").read_text())
    assert s["source_kind"] == "recording" and s["setpoint"]["force_n"] == 10.0
    assert s["stick_slip"]["regime"] == "stick_slip"
    assert s["stick_slip"]["period_s"] == pytest.approx(0.257, rel=0.02)
    # stuck from the encoder counts (+-10 ms, one count): close to the exact 12 %
    assert 0.08 < s["stick_slip"]["stick_fraction"] < 0.2
    assert s["poincare"]["relative_spread"] < 0.05
    capsys.readouterr()


def test_the_period_of_a_quantised_measured_speed_is_the_true_one(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The virtual rig stepped at 10 kHz, its rotor-1 speed estimated as the
    firmware does at 1 kHz (counts over edge-timer ticks): the flat tops ripple
    with maxima a few ms apart. analyze, plot and analyze's spectrum give the
    period of the plant's true rotor-1 speed (its spectral peak) within 2 %."""
    plan = [(1.0, 0.3, 0.5), (7.0, 0.3, 10.0)]       # (s, duty, N): stick-slip from ~1.8 s
    vr = VirtualRig()
    rate = 1.0 / vr.dt
    n = [int(d * rate) for d, _, _ in plan]
    duty = np.concatenate([np.full(k, u) for k, (_, u, _) in zip(n, plan)])
    servo = np.concatenate([np.full(k, vr.servo_us_for(f)) for k, (_, _, f) in zip(n, plan)])
    run, speeds = control_rate(vr.run(duty, servo, rate), round(rate / 1000))
    rec = tmp_path / "rec"
    write_recording(rec, run, plan, speeds)
    steady = run.t >= 4.0
    truth = 2 * np.pi / dominant_frequency(run.t[steady], run.true["w_rotor1"][steady])
    # the ripple is there: by prominence alone, maxima 2-10 ms apart count as cycles
    tp, _ = metrics.peak_times(run.t[steady], speeds["w_rotor"][steady])
    assert np.diff(tp).min() < 0.01
    assert cli.main(["analyze", str(rec), "--out", str(tmp_path / "a")]) == 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["stick_slip"]["period_s"] == pytest.approx(truth, rel=0.02)
    assert 1.0 / s["psd"]["peaks_hz"][0] == pytest.approx(truth, rel=0.02)
    assert s["stick_slip"]["regime"] == "stick_slip" and s["frames_lost"] == 0
    capsys.readouterr()
    assert cli.main(["plot", str(rec), "--out", str(tmp_path / "p.png"), "--json"]) == 0
    m = json.loads(next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")))
    assert m["period_s"] == pytest.approx(truth, rel=0.02)


def test_analyze_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["analyze", str(tmp_path / "missing.npz")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(10.0))
    assert cli.main(["analyze", str(bad)]) == 2
    assert "missing w, phi, w_last" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["analyze", str(tmp_path / "empty")]) == 2
    assert "not a recording" in capsys.readouterr().err
    txt = tmp_path / "x.txt"
    txt.write_text("1 2 3\n")
    assert cli.main(["analyze", str(txt)]) == 2
    with pytest.raises(SystemExit) as e:
        cli.main(["analyze", "--help"])
    assert e.value.code == 0
