"""The "Where" step of the gap diagnosis against residuals whose answer is known:
a rig simulation (stick-slip at duty 0.3 / 10 N) is the "simulation", the
"measurement" is it plus an injected residual."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from stickslip.gap_plots import gap_map
from stickslip.gap_where import (
    Comparison,
    lag_peak,
    localize,
    once_per_rev_amplitude,
    regime_masks,
    trend,
)
from stickslip.sim import Model, RigParams

RATE = 1000.0  # Hz; the rig steps at 0.5 ms, two steps per sample
THR = 0.05  # stick threshold, rad/s
HOLD = 20  # samples each random input level is held


def rig(duration_s: float, seed: int, force_pm: float = 1.0, duty_pm: float = 0.02,
        normal: float = 10.0) -> dict[str, np.ndarray]:
    """Rig speeds under random held levels of duty around 0.3 and force around
    ``normal``: inputs that vary, as a diagnosis needs, but stick-slip throughout."""
    rng = np.random.default_rng(seed)
    k = int(duration_s * RATE)
    held = lambda pm: np.repeat(rng.uniform(-pm, pm, k // HOLD + 1), HOLD)[:k]
    duty, force = 0.3 + held(duty_pm), normal + held(force_pm)
    w, _ = Model(RigParams()).run_inputs(duty, force, 2)
    return {"duty": duty, "force_cmd": force, "w_motor": w[:, 0], "w_rotor1": w[:, 2]}


@pytest.fixture(scope="module")
def base() -> dict[str, np.ndarray]:
    return rig(20.0, 0)


def make_run(sim: dict[str, np.ndarray], extra: dict[str, np.ndarray], seed: int = 1,
             noise: float = 0.01, name: str = "r", setpoint: dict | None = None) -> Comparison:
    """measured = simulated + white sensor noise + ``extra`` residual per signal."""
    rng = np.random.default_rng(seed)
    simulated = {k: sim[k] for k in ("w_motor", "w_rotor1")}
    measured = {k: v + noise * rng.standard_normal(v.size) + extra.get(k, 0.0)
                for k, v in simulated.items()}
    return Comparison(name, RATE, measured, simulated,
                      {"duty": sim["duty"], "force_cmd": sim["force_cmd"]},
                      setpoint or {"duty": 0.3, "normal_N": 10.0})


def slip_onsets(w: np.ndarray) -> np.ndarray:
    """Indices where the speed leaves the stick band (written independently of
    regime_masks: a plain diff of the thresholded speed)."""
    stuck = np.abs(w) < THR
    return np.flatnonzero(stuck[:-1] & ~stuck[1:]) + 1


def bursts(n: int, at: np.ndarray, offset: int, length: int, amp: float) -> np.ndarray:
    out = np.zeros(n)
    for i in at + offset:
        out[i:i + length] = amp
    return out


def idx(rep, signal: str) -> int:
    return rep.signals.index(signal)


def test_regime_masks_partition_and_steady_setpoint(base):
    m = regime_masks(base["w_rotor1"], RATE, THR)
    total = sum(v.astype(int) for v in m.values())
    assert np.all(total == 1)  # exclusive and complete
    assert m["transition"].mean() > 0.1 and m["steady"].mean() == 0  # stick-slip: no steady part
    # low pad force: the bit never sticks and settles, so the end is steady rotation
    calm = rig(10.0, 3, force_pm=0.0, duty_pm=0.0, normal=1.0)["w_rotor1"]
    mc = regime_masks(calm, RATE, THR)
    after_start = slice(2000, None)  # the bit starts from rest, i.e. stuck
    assert mc["stick"][after_start].sum() == 0 and mc["transition"][after_start].sum() == 0
    assert mc["steady"][-5000:].mean() > 0.9


@pytest.mark.parametrize("offset_ms, expect", [(0, "transition"), (100, "slip")])
def test_regime_names_where_the_residual_was_injected(base, offset_ms, expect):
    """(a) a 10 ms bump after each slip onset lies in the transitions; the same
    bump 100 ms later (mid-slip) must not be called a transition."""
    w = base["w_rotor1"]
    at = slip_onsets(w)[:-2]
    rep = localize([make_run(base, {"w_rotor1": bursts(w.size, at, offset_ms, 10, 0.3)})])
    s = idx(rep, "w_rotor1")
    k = rep.regimes.regimes.index(expect)
    assert rep.regimes.concentrated[s] == expect
    assert rep.regimes.energy_share[s, k] > 0.9
    assert rep.regimes.energy_share[s, k] > rep.regimes.time_share[k] + 0.25
    assert f"concentrated in {expect}" in "\n".join(rep.summary())


def test_overall_gap_nrmse_and_nan_start(base):
    """NRMSE of a white residual of std sigma is sigma / std(measured); NaN at the
    start of a record is ignored."""
    run = make_run(base, {}, noise=0.2)
    meas = {k: v.copy() for k, v in run.measured.items()}
    meas["w_motor"][:300] = np.nan
    sim = {k: v.copy() for k, v in run.simulated.items()}
    sim["w_rotor1"][:150] = np.nan
    rep = localize([Comparison("nan", RATE, meas, sim, run.inputs)])
    for name in rep.signals:
        ok = np.isfinite(meas[name]) & np.isfinite(sim[name])
        want = 0.2 / np.std(meas[name][ok])
        g = rep.gaps[idx(rep, name)]
        assert g.nrmse == pytest.approx(want, rel=0.02)
        assert g.fit_percent == pytest.approx(100 * (1 - g.nrmse))
        assert g.rms == pytest.approx(0.2, rel=0.02)
    assert all(np.isfinite(x.p_value) for x in rep.whiteness)
    json.dumps(rep.as_dict())  # JSON-safe


def test_lag_peak_and_xcorr_verdict_find_a_delay(base):
    """(b) residual = u(t - 30 ms) - u(t) of the force command: lag_peak finds
    30 ms to the sample, for either sign of the effect; the report says the
    residual is correlated with force_cmd at that lag (within one test-rate
    sample) and not with the independent duty."""
    f, d = base["force_cmd"], 30
    r = 0.2 * (np.roll(f, d) - f)
    r[:d] = 0.0
    for sign in (1.0, -1.0):
        lp = lag_peak(f, sign * r, RATE, 0.2)
        assert abs(lp.lag_s - 0.030) <= 1.0 / RATE
        assert abs(lp.value) > 10 * lp.band
    assert abs(lag_peak(base["duty"], r, RATE, 0.2).value) < 0.15 * abs(lp.value)
    rep = localize([make_run(base, {"w_rotor1": r})])
    s, n_in = idx(rep, "w_rotor1"), len(rep.inputs)
    xc = {x.input: x for x in rep.xcorr[s * n_in:(s + 1) * n_in]}
    assert xc["force_cmd"].correlated
    assert abs(xc["force_cmd"].peak_lag_s - 0.030) <= 1.0 / rep.test_rate_hz
    assert not xc["duty"].correlated
    assert "correlated with force_cmd at lag" in "\n".join(rep.summary())


def test_no_gap_few_false_verdicts(base):
    """Sensor noise only: the verdicts at alpha = 1 % rarely fire (cross-correlation
    with the coloured inputs, coherence, drift, regime concentration, whiteness)."""
    reps = [localize([make_run(base, {}, seed=k)]) for k in range(25)]
    xc = np.mean([x.correlated for r in reps for x in r.xcorr])
    coh = np.mean([c.significant for r in reps for c in r.coherence])
    drift = np.mean([t.p_value < 0.01 for r in reps for t in r.trends])
    white = np.mean([w.white for r in reps for w in r.whiteness])
    assert xc <= 0.05 and coh <= 0.05 and drift <= 0.05
    assert white >= 0.9
    assert all(g is None for r in reps for g in r.regimes.concentrated)


def test_once_per_rev_amplitude(base):
    """(c) A cos(theta) in noise: A within 5 %, p < 1e-3; white noise alone is
    significant at 1 % in about 1 % of the cases, and so is low-pass noise,
    thanks to the autocorrelation-reduced degrees of freedom."""
    theta = np.cumsum(base["w_rotor1"]) / RATE  # ~13 revolutions
    rng = np.random.default_rng(5)
    amp = 0.1
    for _ in range(5):
        noise = 0.15 * rng.standard_normal(theta.size)
        opr = once_per_rev_amplitude(amp * np.cos(theta + 0.4) + noise, theta)
        assert opr.amplitude == pytest.approx(amp, rel=0.05)
        assert opr.p_value < 1e-3
        assert opr.phase_rad == pytest.approx(0.4, abs=0.1)
    assert opr.n_revolutions > 10
    p_white = [once_per_rev_amplitude(rng.standard_normal(theta.size), theta).p_value
               for _ in range(40)]
    assert np.mean(np.array(p_white) > 0.01) >= 0.9
    a = np.exp(-1 / 50.0)  # 50 ms time constant
    p_col = [once_per_rev_amplitude(lfilter([1 - a], [1, -a], rng.standard_normal(theta.size)),
                                    theta).p_value for _ in range(40)]
    assert np.mean(np.array(p_col) > 0.01) >= 0.85


def test_whiteness_white_and_coloured(base):
    """(d) white residual: Ljung-Box p > 0.01, ~5 % of lags outside the band; a
    low-pass filtered one (20 ms): not white, most lags outside."""
    rng = np.random.default_rng(7)
    n = base["w_rotor1"].size
    white = 0.3 * rng.standard_normal(n)
    a = np.exp(-1 / 20.0)
    coloured = lfilter([1 - a], [1, -a], rng.standard_normal(n))
    rw = localize([make_run(base, {"w_rotor1": white}, noise=0.0)])
    rc = localize([make_run(base, {"w_rotor1": coloured}, noise=0.0)])
    s = idx(rw, "w_rotor1")
    assert rw.whiteness[s].white and rw.whiteness[s].p_value > 0.01
    assert rw.whiteness[s].fraction_outside < 0.15
    assert not rc.whiteness[s].white and rc.whiteness[s].p_value < 1e-6
    assert rc.whiteness[s].fraction_outside > 0.3  # exp(-lag / 20 ms) > band up to ~70 ms
    assert "w_rotor1: " in rc.summary()[1] and "residual not white" in rc.summary()[1]


def test_drift_trend(base):
    """(e) residual whose amplitude grows over each run: trend flags it (and the
    summary says drift); a stationary residual is not flagged."""
    rng = np.random.default_rng(11)
    n = base["w_rotor1"].size
    grow = 0.1 * (1 + 2 * np.arange(n) / n) * rng.standard_normal(n)
    runs = [make_run(base, {"w_rotor1": grow}, seed=s, name=f"g{s}") for s in (1, 2)]
    rep = localize(runs)
    s = idx(rep, "w_rotor1")
    tr = rep.trends[s]
    assert tr.rho > 0.7 and tr.p_value < 1e-6
    assert tr.relative_change == pytest.approx(1.0, rel=0.4)  # 1x -> 3x: mean 2, +2 over span
    assert all(r.trends[s].p_value < 0.01 for r in rep.runs)
    assert "drift: residual RMS grows" in "\n".join(rep.summary())
    flat = localize([make_run(base, {"w_rotor1": 0.2 * rng.standard_normal(n)}, seed=s)
                     for s in (3, 4)])
    assert flat.trends[s].p_value > 0.01
    assert "drift" not in "\n".join(flat.summary())
    # the helper on its own: a linear ramp plus noise
    t = np.arange(60.0)
    assert trend(1 + 0.02 * t + 0.05 * rng.standard_normal(60), t).p_value < 1e-6


def test_band_and_coherence(base):
    """(f) a 7 Hz sine residual puts its energy in 3-10 Hz; a residual that is a
    filtered force command is coherent with force_cmd, not with duty."""
    n = base["w_rotor1"].size
    t = np.arange(n) / RATE
    rep = localize([make_run(base, {"w_rotor1": 0.3 * np.sin(2 * np.pi * 7 * t)})])
    s = idx(rep, "w_rotor1")
    assert rep.bands.dominant[s] == "3-10 Hz"
    assert rep.bands.share[s, 2] > 0.9
    assert "3-10 Hz band" in rep.summary()[1]
    f = base["force_cmd"]
    a = np.exp(-1 / 30.0)
    r = 0.3 * lfilter([1 - a], [1, -a], f - f.mean())
    rep = localize([make_run(base, {"w_rotor1": r})])
    n_in = len(rep.inputs)
    coh = {c.input: c for c in rep.coherence[s * n_in:(s + 1) * n_in]}
    assert coh["force_cmd"].significant and coh["force_cmd"].peak > 0.9
    assert coh["force_cmd"].peak_hz < 10
    assert not coh["duty"].significant


def test_per_run_setpoint_and_gap_map(base, tmp_path):
    """The run with the larger residual is named as the largest gap; the figure
    is written."""
    n = base["w_rotor1"].size
    rng = np.random.default_rng(2)
    runs = [make_run(base, {"w_rotor1": a * rng.standard_normal(n)}, seed=k, name=f"run{k}",
                     setpoint={"normal_N": 10.0 + k}) for k, a in enumerate((0.05, 0.3, 0.1))]
    rep = localize(runs)
    s = idx(rep, "w_rotor1")
    assert int(np.argmax([r.nrmse[s] for r in rep.runs])) == 1
    assert "largest gap in w_rotor1 at run run1 (normal_N 11)" in rep.summary()[-1]
    out = gap_map(rep, tmp_path / "gap" / "map.png")
    assert out.exists() and out.stat().st_size > 20_000


def test_localize_takes_10_runs_of_60_s():
    """10 runs x 60 s at 1 kHz, three signals, two inputs: the bench's size (its
    time is measured in tools/bench/gap_bench.py, not asserted here)."""
    rng = np.random.default_rng(0)
    n = 60_000
    runs = []
    for k in range(10):
        sim = {s: np.abs(np.cumsum(rng.standard_normal(n))) * 0.01 for s in ("a", "b", "w_rotor1")}
        meas = {s: v + 0.01 * rng.standard_normal(n) for s, v in sim.items()}
        runs.append(Comparison(f"r{k}", RATE, meas, sim,
                               {"u1": rng.standard_normal(n), "u2": rng.standard_normal(n)}))
    rep = localize(runs)
    assert len(rep.runs) == 10
