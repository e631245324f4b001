"""The "Where" step of the gap diagnosis against residuals whose answer is known:
a rig simulation (stick-slip at duty 0.3 / 10 N) is the "simulation", the
"measurement" is it plus an injected residual. The sensor artefacts against
recordings of the virtual rig and of the independent truth generator
(gap_truth), as they are and with injected artefacts."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.signal import lfilter

from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR
from stickslip import gap_truth as T
from stickslip.gap_plots import gap_map
from stickslip.gap_artefacts import Artefact, artefact_mask, artefacts, mask_artefacts
from stickslip.gap_where import (
    Comparison,
    direction_masks,
    lag_peak,
    localize,
    once_per_rev_amplitude,
    regime_masks,
    stall_mask,
    trend,
)
from stickslip.sim import Model, RigParams
from stickslip.virtual_rig import VirtualRig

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


# ---- coherence ---------------------------------------------------------------------------


def stepped(duration_s: float, seed: int, duty_hold_s: float = 0.7,
            force_hold_s: float = 1.0) -> dict[str, np.ndarray]:
    """Rig speeds under piecewise constant inputs, as the diagnosis' runs have
    them: duty and force held for a while, stepping at different times."""
    rng = np.random.default_rng(seed)
    k = int(duration_s * RATE)
    held = lambda hold, lo, hi: np.repeat(rng.uniform(lo, hi, k // int(hold * RATE) + 1),
                                          int(hold * RATE))[:k]
    duty, force = held(duty_hold_s, 0.25, 0.4), held(force_hold_s, 8.0, 14.0)
    w, _ = Model(RigParams()).run_inputs(duty, force, 2)
    return {"duty": duty, "force_cmd": force, "w_motor": w[:, 0], "w_rotor1": w[:, 2]}


@pytest.fixture(scope="module")
def truth_runs(tmp_path_factory) -> list[G.GapRun]:
    """Two no-effect cases of the independent truth generator, three runs each,
    read as `stickslip diagnose --csv` reads them (stick-slip, quantised encoder
    speeds, a noisy force reading in 0.05 N steps)."""
    runs = []
    for spec in [c for c in T.cases() if c.kind == "none"][:2]:
        folder = T.write_case(T.generate(spec, n_runs=3), tmp_path_factory.mktemp(spec.name))
        runs += [dataclasses.replace(r, name=f"{spec.name}/{r.name}") for r in T.load_case(folder)]
    return runs


def coherences(rep, signal: str) -> dict:
    n_in = len(rep.inputs)
    s = rep.signals.index(signal)
    return {c.input: c for c in rep.coherence[s * n_in:(s + 1) * n_in]}


def test_coherence_of_independent_noise_with_step_inputs_is_not_significant(truth_runs):
    """A residual that is noise independent of the held (step) inputs, white or
    low-pass: no significant coherence and no bin near 1, for one 6 s run (a
    single held-out recording: one 4096-sample segment would read 1.00 at
    every bin) and for all six; each with a median of at least 16 effective
    averages over its bins."""
    rng = np.random.default_rng(3)
    a = np.exp(-1 / 20.0)
    for runs in (truth_runs[:1], truth_runs):
        comps = []
        for r in runs:
            noise = {o: (0.2 * rng.standard_normal(r.n) if o == "force" else
                         lfilter([1 - a], [1, -a], rng.standard_normal(r.n)))
                     for o in r.outputs}
            comps.append(Comparison(r.name, r.rate_hz, r.outputs,
                                    {o: v - noise[o] for o, v in r.outputs.items()}, r.inputs))
        rep = localize(comps)
        for c in rep.coherence:
            kept = np.isfinite(c.coherence)
            assert np.median(c.averages[kept]) >= 16 and c.bins > 45, (c.signal, c.input)
            assert not c.significant, (c.signal, c.input, c.peak, c.peak_hz, c.threshold)
            assert np.nanmax(c.coherence) < 0.6
        assert "coherent with" not in "\n".join(rep.summary())


def test_coherence_of_bursts_at_the_input_steps_is_not_significant(truth_runs):
    """A residual that is noise in the 50 ms after each input step (a transient
    the model misses, no linear response): the input's power above a few Hz and
    the residual's are in the same few segments, i.e. few effective averages
    there: nothing significant (with the 57 averages of all the segments, every
    pair would be)."""
    rng = np.random.default_rng(5)
    comps = []
    for r in truth_runs:
        burst = np.zeros(r.n)
        for k in np.flatnonzero(np.diff(r.inputs["duty"]) != 0) + 1:
            burst[k:k + 50] = rng.standard_normal(50)
        res = {o: burst + 0.02 * rng.standard_normal(r.n) for o in r.outputs}
        comps.append(Comparison(r.name, r.rate_hz, r.outputs,
                                {o: v - res[o] for o, v in r.outputs.items()}, r.inputs))
    rep = localize(comps)
    for c in rep.coherence:
        assert not c.significant, (c.signal, c.input, c.peak, c.peak_hz, c.threshold)
        assert np.nanmax(c.coherence) < 0.5


def test_coherence_of_a_filtered_step_input_is_in_its_band():
    """Residual = a first-order lag (50 ms: 3 Hz) of the force command held for
    1 s at a time (33 steps): coherent with force_cmd below 10 Hz, not above
    30 Hz (where the lagged steps are under the sensor noise), and not with the
    duty, which steps at other times. (With 2 s holds, 15 steps, the bins
    below 8 Hz have fewer than 8 effective averages: left out.)"""
    runs = []
    for k in range(3):
        sim = stepped(12.0, 20 + k)
        f = sim["force_cmd"]
        a = np.exp(-1 / 50.0)
        r = 0.3 * lfilter([1 - a], [1, -a], f - f.mean(), zi=[f[0] - f.mean()])[0]
        runs.append(make_run(sim, {"w_rotor1": r}, seed=k, noise=0.05, name=f"s{k}"))
    rep = localize(runs)
    coh = coherences(rep, "w_rotor1")
    c = coh["force_cmd"]
    assert c.significant and c.peak_hz < 10 and np.nanmax(c.coherence[c.f_hz < 10]) > 0.9
    assert np.all(~(c.coherence > c.thresholds)[c.f_hz > 30])
    assert not coh["duty"].significant
    assert f"coherent with force_cmd at {c.peak_hz:.3g} Hz" in rep.signal_summary("w_rotor1")


def test_coherence_leaves_out_the_bins_where_the_input_has_no_power():
    """A smooth duty (two slow sines) has no power above a few Hz: those bins
    are left out (nan, not counted in the Bonferroni bins), the coherence of a
    residual made of it is where the duty is; the stepped force command keeps
    the whole band."""
    k = 12_000
    t = np.arange(k) / RATE
    duty = 0.3 + 0.03 * np.sin(2 * np.pi * 1.5 * t) + 0.02 * np.sin(2 * np.pi * 4.0 * t)
    force = np.repeat(np.random.default_rng(1).uniform(8.0, 14.0, 6), 2000)
    w, _ = Model(RigParams()).run_inputs(duty, force, 2)
    sim = {"duty": duty, "force_cmd": force, "w_motor": w[:, 0], "w_rotor1": w[:, 2]}
    rep = localize([make_run(sim, {"w_rotor1": 5.0 * (duty - duty.mean())}, noise=0.05)])
    coh = coherences(rep, "w_rotor1")
    c, f = coh["duty"], coh["duty"].f_hz
    in_band = (f > 0) & (f < 100)
    assert np.all(np.isnan(c.coherence[f > 20])) and c.bins < 0.2 * in_band.sum()
    assert c.significant and c.peak > 0.9 and c.peak_hz < 6
    assert coh["force_cmd"].bins == in_band.sum()


def test_coherence_of_the_base_model_on_an_independent_recording(truth_runs):
    """The base model at its nominal values against one no-effect recording of
    the truth generator (a held-out run as the report sees it): no bin near 1,
    and what is significant is at low frequency, not at 'arbitrary high' ones."""
    model = GR.RigGapModel()
    values = {p.name: p.value for p in model.params()}
    run = truth_runs[0]
    rep = localize([Comparison(run.name, run.rate_hz, run.outputs, model.predict(values, run),
                               run.inputs)])
    for c in rep.coherence:
        assert np.median(c.averages[np.isfinite(c.coherence)]) >= 16
        assert np.nanmax(c.coherence) < 0.9, (c.signal, c.input)
        assert not c.significant or c.peak_hz < 30


# ---- direction of motion and stall --------------------------------------------------------

#: (s, duty, force N): stick-slip from rest, full stops with the pad applied and
#: released, free running, hard stops, a sharp release, reverse stick-slip,
#: creeping against the pad (the shaft winds up), the release where the wound
#: shaft rings while the motor stands, the drive stalled, a long rest
PLAN = ((2.0, 0.3, 10.0), (1.0, 0.0, 10.0), (0.5, 0.0, 0.0), (1.0, 0.5, 0.0), (1.0, 0.35, 14.0),
        (0.5, 0.3, 2.0), (1.0, -0.4, 8.0), (1.0, 0.05, 14.0), (1.0, 0.0, 0.0), (0.5, 0.0, 14.0),
        (1.0, 0.02, 14.0), (1.0, 0.3, 12.0), (1.0, 0.0, 12.0), (1.5, 0.0, 0.0))
RING = slice(8000, 9000)        # the released, wound shaft ringing
STALL = slice(9500, 10500)      # duty 0.02 against 14 N
REST = slice(12500, 14000)      # the last segment: duty 0, pad released


def virtual_run(seed: int, plan=PLAN) -> G.GapRun:
    """A virtual-rig recording (sensor noise on) as the diagnosis reads it."""
    vr = VirtualRig(effects=B.NOISE.format(seed=seed))
    duty = np.concatenate([np.full(int(s * RATE), u) for s, u, _ in plan])
    servo = np.concatenate([np.full(int(s * RATE), vr.servo_us_for(f)) for s, _, f in plan])
    return GR.run_from_virtual(f"v{seed}", vr.run(duty, servo, RATE), vr.force_for(servo))


@pytest.fixture(scope="module")
def virtual() -> list[G.GapRun]:
    return [virtual_run(s) for s in (1, 2)]


def residual_run(run: G.GapRun, extra: dict[str, np.ndarray], seed: int = 0,
                 **kw) -> Comparison:
    """The recording as measured, its "simulation" the recording minus small
    white noise and ``extra`` per output."""
    rng = np.random.default_rng(seed)
    sim = {o: v - 0.02 * rng.standard_normal(run.n) - extra.get(o, 0.0)
           for o, v in run.outputs.items()}
    return Comparison(run.name, run.rate_hz, run.outputs, sim, run.inputs, **kw)


def test_direction_and_stall_masks(virtual):
    run = virtual[0]
    w, wm, duty = run.outputs["w_rotor1"], run.outputs["w_motor"], run.inputs["duty"]
    d = direction_masks(w, THR)
    assert not (d["forward"] & d["reverse"]).any()
    assert np.all(w[d["forward"]] >= THR) and np.all(w[d["reverse"]] <= -THR)
    assert d["reverse"][6000:7000].mean() > 0.6 and d["reverse"][:6000].mean() < 0.01
    stuck = regime_masks(w, RATE, THR)["stick"]
    assert not (stuck & (d["forward"] | d["reverse"])).any()
    st = stall_mask(wm, duty, THR)
    assert st[STALL].mean() > 0.7
    assert not st[duty == 0].any() and np.all(np.abs(wm[st]) < THR)


@pytest.mark.parametrize("where", ["reverse", "stall", "everywhere", "sliding"])
def test_direction_and_stall_name_where_the_residual_was_injected(virtual, where):
    """A residual in the reverse motion (11 % of the time) or in the stall (8 %)
    is named there, next to the regimes; one spread over the record is not, nor
    is one in all the sliding, either way (a direction is judged against the
    other direction, not against the stick)."""
    run = virtual[0]
    rng = np.random.default_rng(4)
    d = direction_masks(run.outputs["w_rotor1"], THR)
    sel = {"reverse": d["reverse"], "sliding": d["forward"] | d["reverse"],
           "stall": stall_mask(run.outputs["w_motor"], run.inputs["duty"], THR),
           "everywhere": np.ones(run.n, bool)}[where]
    extra = {o: np.where(sel, 0.5 * rng.standard_normal(run.n), 0.0) for o in run.outputs}
    rep = localize([residual_run(run, extra)])
    d, st = rep.directions, rep.stall
    assert d.regimes == ("forward", "reverse") and st.regimes == ("stall",)
    assert d.time_share[1] == pytest.approx(0.114, abs=0.01)
    assert st.time_share[0] == pytest.approx(0.077, abs=0.01)
    text = "\n".join(rep.summary())
    assert "forward / reverse / stall (next to the regimes)" in text
    for s, name in enumerate(rep.signals):
        if where in ("everywhere", "sliding"):
            assert d.concentrated[s] is None and st.concentrated[s] is None
            continue
        gap = d if where == "reverse" else st
        k = gap.regimes.index(where)
        assert gap.concentrated[s] == where and gap.energy_share[s, k] > 0.8, name
        label = "reverse motion" if where == "reverse" else "drive stall"
        assert f"concentrated in {label}" in rep.signal_summary(name)
    json.dumps(rep.as_dict())


def test_no_regime_signal_keeps_the_stall(virtual, tmp_path):
    """A model without a regime signal: no regimes nor directions, the stall
    and the artefacts still; the summary and the figure are made."""
    rep = localize([residual_run(virtual[0], {}, regime_signal=None)])
    assert rep.regimes.regimes == () and rep.directions is None
    assert rep.stall is not None and rep.stall.time_share[0] > 0.05
    assert rep.summary() and gap_map(rep, tmp_path / "map.png").exists()


# ---- sensor artefacts ---------------------------------------------------------------------


def test_no_artefacts_on_stick_slip_recordings(virtual, truth_runs):
    """Recordings of the virtual rig and of the independent truth generator
    (stick-slip with full stops, sharp releases and a wound shaft ringing at
    rest, speeds from counts, the force in ADC steps with noise): none."""
    run = virtual[0]
    step = 2 * np.pi / 2048 / 0.01       # a count over the 10 ms speed window, rad/s
    w = run.outputs["w_rotor1"][10:]
    assert np.allclose(w / step, np.round(w / step), atol=1e-6)
    f = run.outputs["force"]
    counts = f[f > 0] / 0.05 - 0.5                       # 0 while released
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.std(f[500:2000]) > 0.1                     # a noisy reading
    ring = run.outputs["w_rotor1"][RING]
    assert np.sqrt(np.mean(ring ** 2)) > 1.0 and abs(ring.mean()) < 0.3    # zero-mean ringing
    assert np.all(run.inputs["duty"][RING] == 0)
    assert np.abs(run.outputs["w_motor"][RING]).max() < 0.7                # the motor stands
    for r in virtual + truth_runs:
        assert artefacts(r.outputs, r.inputs, r.rate_hz) == [], r.name
    assert all(not r.artefacts for r in localize([residual_run(r, {}) for r in virtual]).runs)


def found_ranges(found: list[Artefact]) -> list[tuple[str, str, int, int]]:
    return [(a.signal, a.kind, a.start, a.end) for a in found]


def test_spikes_are_found_with_their_samples(virtual, truth_runs):
    """One-sided spikes of 1..3 samples, at rest and in stick-slip, up and down,
    are found with their samples; a two-sided swing and a longer burst are not
    spikes."""
    for run in (virtual[0], truth_runs[0]):
        out = {o: v.copy() for o, v in run.outputs.items()}
        f, w = out["force"], out["w_rotor1"]
        want = []
        for signal, at, n, amp in (("force", 700, 1, 4.0), ("force", 1500, 2, -3.0),
                                   ("w_rotor1", 1203, 3, 6.0), ("w_motor", 2900, 1, 3.0),
                                   ("w_rotor1", 4400, 1, -5.0)):
            out[signal][at:at + n] += amp
            want.append((signal, "spike", at, at + n))
        f[3300], f[3301] = f[3300] + 4.0, f[3301] - 4.0      # two-sided
        w[5000:5006] += 6.0                                   # six samples: no spike
        found = artefacts(out, run.inputs, run.rate_hz)
        assert sorted(found_ranges(found)) == sorted(want), run.name
        assert all(a.count == a.end - a.start for a in found)
        assert found[0].description.startswith("one-sided spike +")


def oscillation(n: int, at: int, length: int, amp: float, hz: float, step: float) -> np.ndarray:
    """A sine over samples [at, at + length), in the reading's steps."""
    out = np.zeros(n)
    out[at:at + length] = amp * np.sin(2 * np.pi * hz * np.arange(length) / RATE)
    return np.round(out / step) * step


COUNT = 2 * np.pi / 2048 / 0.01     # a speed from counts: one count over the 10 ms window


def test_rest_oscillation_is_found_with_its_samples(virtual):
    """At rest (duty 0, pad released): rotor 1's speed oscillating with zero
    mean while the motor stands, 0.6 s into the rest, and the force reading
    oscillating while the pad is released, are found with their samples
    (within the first and last samples of the sine beyond the limit); an
    oscillation of the bit speed with a mean (it moves) is not, nor is one that
    starts with the release (as the wound shaft's real ringing in RING does),
    nor one while the motor's reading says it turns."""
    run = virtual[0]
    start = REST.start
    out = {o: v.copy() for o, v in run.outputs.items()}
    out["w_rotor1"] += oscillation(run.n, start + 600, 500, 2.5, 12.0, COUNT)
    out["force"] += oscillation(run.n, start + 100, 200, 2.0, 20.0, 0.05)
    found = artefacts(out, run.inputs, run.rate_hz)
    assert [(a.signal, a.kind) for a in found] == [("force", "rest_oscillation"),
                                                   ("w_rotor1", "rest_oscillation")]
    f, w = found
    assert abs(f.start - (start + 100)) <= 5 and abs(f.end - (start + 300)) <= 5
    assert abs(w.start - (start + 600)) <= 8 and abs(w.end - (start + 1100)) <= 8
    assert "zero mean at rest" in w.description and "12" in w.description
    # the bit turning slowly with a wobble is motion, not an artefact
    moving = {o: v.copy() for o, v in run.outputs.items()}
    moving["w_rotor1"] += oscillation(run.n, start + 400, 500, 2.5, 12.0, COUNT) + \
        np.where(np.arange(run.n) >= start + 400, 2.0, 0.0) * (np.arange(run.n) < start + 900)
    assert artefacts(moving, run.inputs, run.rate_hz) == []
    ringing = {o: v.copy() for o, v in run.outputs.items()}
    ringing["w_rotor1"] += oscillation(run.n, start, 500, 2.5, 12.0, COUNT)
    assert artefacts(ringing, run.inputs, run.rate_hz) == []
    turning = {o: v.copy() for o, v in out.items() if o != "force"}
    turning["w_motor"][start + 300:start + 1200] += 2.0
    assert artefacts(turning, run.inputs, run.rate_hz) == []


class Replay:
    """A model of the force whose simulation is a recording's force, clean."""

    outputs = ("force",)

    def __init__(self, outputs: dict[str, np.ndarray]) -> None:
        self.recorded = outputs

    def simulate(self, values: dict[str, float], run: G.GapRun) -> dict[str, np.ndarray]:
        return self.recorded


def test_artefacts_are_masked_from_fits_and_reported(virtual):
    """mask_artefacts: copies with NaN at exactly the artefact samples (what the
    fit then ignores); localize leaves them out of the residual (the gap of
    the spiked recording is the clean one's) and reports them per signal and
    kind, found here or given."""
    run = virtual[0]
    out = {o: v.copy() for o, v in run.outputs.items()}
    for at in (700, 1500, 4000):
        out["force"][at] += 5.0
    out["w_rotor1"] += oscillation(run.n, REST.start + 400, 500, 2.5, 12.0, COUNT)
    found = artefacts(out, run.inputs, run.rate_hz)
    assert len(found) == 4
    masks = artefact_mask(out, found)
    assert masks["force"].sum() == 3 and masks["w_rotor1"].sum() == found[-1].count
    assert not masks["w_motor"].any()
    clean = mask_artefacts(out, masks)
    for o in out:
        assert np.array_equal(np.isnan(clean[o]), masks[o] | np.isnan(out[o])), o
        assert np.array_equal(clean[o][~masks[o]], out[o][~masks[o]], equal_nan=True)
    assert np.isfinite(out["force"][700])            # the originals are left alone
    # a fit's residuals leave them out (gap.residuals drops non-finite samples)
    masked = dataclasses.replace(run, outputs=clean)
    r = G.residuals(Replay(run.outputs), {}, [masked], {"force": 1.0})
    assert r.size == np.isfinite(clean["force"]).sum() and np.all(r == 0.0)
    # the where-analysis: left out and reported
    extra = {}
    rep = localize([residual_run(dataclasses.replace(run, outputs=out), extra)])
    ref = localize([residual_run(run, extra)])
    s = rep.signals.index("force")
    assert rep.gaps[s].rms == pytest.approx(ref.gaps[s].rms, rel=0.01)
    assert found_ranges(list(rep.runs[0].artefacts)) == found_ranges(found)
    text = "\n".join(rep.summary())
    assert "sensor artefact in force: 3 x one-sided spike (3 samples in v1" in text
    assert "sensor artefact in w_rotor1: 1 x zero-mean oscillation at rest" in text
    d = json.loads(json.dumps(rep.as_dict()))
    assert d["runs"][0]["artefacts"][0]["kind"] == "spike"
    # found before (the outputs already masked) and given: the same report
    given = localize([residual_run(dataclasses.replace(run, outputs=clean), extra,
                                   artefacts=found)])
    assert found_ranges(list(given.runs[0].artefacts)) == found_ranges(found)
    assert given.gaps[s].rms == pytest.approx(rep.gaps[s].rms, rel=1e-6)
