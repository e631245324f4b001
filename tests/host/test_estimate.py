"""Parameter estimation against the virtual rig (hil/plant through
stickslip._plant): the plant's true parameters are known, its sensors are noisy
and quantised, and the estimators must recover the truth within the intervals
they report.

Measured when written (pytest -s prints it): over 6 seeds with parameters
drawn +-15 % around the defaults, every 95 % interval of the five default
parameters covered the truth (30 of 30); worst errors: motor constant
0.004 %, inertias 0.05 % and 0.11 %, shaft stiffness 0.18 %, pad kinetic
friction 0.2 %; the held-out stick-slip run is reproduced with a fit index of
80 or more. Fitting the smoothed force instead of each set-point's mean, and
without the force's uncertainty in the intervals, covered 52 %.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from stickslip import cli
from stickslip import estimate as E
from stickslip import protocol as P
from stickslip.recorder import Recorder
from stickslip.sim import Model, RigParams, SimSettings
from stickslip.virtual_rig import VirtualRig, VirtualRigError

RATE = 1000
NOISE = "[sensor]\nenabled = true\nnoise_v = 0.02\nseed = {seed}\n"   # 0.2 N rms, 4 ADC counts
# training: duty steps with the brake released (motor and shaft), then the
# brake at three forces on a fast-turning rotor (pad friction without sticking)
STEPS = [(1.0, 0.2, 0.0), (1.5, 0.5, 0.0), (1.5, 0.3, 0.0)]
BRAKE = [(1.0, 0.8, 2.0), (1.5, 0.8, 4.0), (1.5, 0.8, 3.0)]
# held out: stick-slip
STICKSLIP = [(0.3, 0.3, 0.5), (4.0, 0.3, 10.0)]


def schedule(vr: VirtualRig, pieces: list[tuple[float, float, float]]
             ) -> tuple[np.ndarray, np.ndarray]:
    duty, servo = [], []
    for dur, d, f in pieces:
        n = int(dur * RATE)
        duty.append(np.full(n, d))
        servo.append(np.full(n, vr.servo_us_for(f)))
    return np.concatenate(duty), np.concatenate(servo)


def record(truth: RigParams, pieces: list, seed: int, name: str) -> E.FitRun:
    vr = VirtualRig(truth, effects=NOISE.format(seed=seed))
    return E.FitRun.from_virtual(name, vr.run(*schedule(vr, pieces)))


def test_the_plant_without_effects_is_the_c_model() -> None:
    vr = VirtualRig()
    duty, servo = schedule(vr, STICKSLIP)
    run = vr.run(duty, servo)
    w, stuck = Model(RigParams(), SimSettings(h=1e-4)).run_inputs(duty, run.true["normal"], 10)
    assert np.array_equal(w[:, 0], run.true["w_motor"])
    assert np.array_equal(w[:, 2], run.true["w_rotor1"])
    assert np.array_equal(stuck, run.true["stuck"].astype(bool))
    assert 0.05 < stuck.mean() < 0.2          # it sticks and slips
    # the encoders quantise: within one count of the true angle
    q = 2 * np.pi / 2048
    assert np.all(np.abs(run.angle("rotor1") - run.true["theta_rotor1"]) <= q / 2 + 1e-12)


def test_bad_configuration_names_the_key_and_range() -> None:
    with pytest.raises(VirtualRigError, match=r"noise_v = 9: out of range, allowed 0\.\.0\.5"):
        VirtualRig(effects="[sensor]\nnoise_v = 9\n")
    vr = VirtualRig()
    with pytest.raises(VirtualRigError, match=r"duty\[2\] = 1\.5: allowed -1\.\.1"):
        vr.run(np.array([0.0, 0.1, 1.5]), 1000.0)
    with pytest.raises(VirtualRigError, match="force_n = 50: allowed 0..30"):
        vr.servo_us_for(50.0)
    with pytest.raises(E.EstimateError, match="no such field"):
        E.fit(RigParams(), [record(RigParams(), STEPS, 1, "s")], ["J_nothing"])
    with pytest.raises(E.EstimateError, match=r"bounds\['k_shaft2'\].*exclude the start"):
        E.fit(RigParams(), [record(RigParams(), STEPS, 1, "s")], ["k_shaft2"],
              {"k_shaft2": (5.0, 6.0)})


def test_least_squares_recovers_the_truth_within_its_intervals_over_seeds() -> None:
    base = RigParams()
    rng = np.random.default_rng(0)
    covered, rel = [], {n: [] for n in E.DEFAULT_PARAMS}
    holdout_fi = []
    for seed in range(1, 7):
        truth_vals = {n: E.get_param(base, n) * float(np.exp(rng.normal(0, 0.15)))
                      for n in E.DEFAULT_PARAMS}
        truth = E.with_params(base, truth_vals)
        train = [record(truth, STEPS, seed, "steps"), record(truth, BRAKE, seed, "brake")]
        est = E.fit(base, train)          # starts from the defaults, not the truth
        assert est.success and not est.at_bound
        covered += list(est.covers(truth_vals).values())
        for n, v in zip(est.names, est.values):
            rel[n].append(abs(v / truth_vals[n] - 1))
        fi = E.evaluate(est.params, [record(truth, STICKSLIP, seed, "stickslip")])["stickslip"]
        holdout_fi.append(min(fi.values()))
    coverage = float(np.mean(covered))
    worst = {n: max(v) for n, v in rel.items()}
    print(f"coverage of the 95 % intervals: {coverage:.2f} ({sum(covered)}/{len(covered)}); "
          f"worst relative errors {worst}; held-out stick-slip fit index >= {min(holdout_fi):.1f}")
    assert coverage >= 0.8
    assert worst["motor_Ke"] < 0.003 and worst["J_motor"] < 0.005
    assert worst["J_rotor1"] < 0.01 and worst["k_shaft2"] < 0.01 and worst["fric.mu_c"] < 0.06
    # stick-slip was never fitted, yet the estimated model reproduces it
    assert min(holdout_fi) > 75.0


def test_intervals_carry_the_force_input_uncertainty() -> None:
    truth = RigParams()
    train = [record(truth, STEPS, 3, "steps"), record(truth, BRAKE, 3, "brake")]
    est = E.fit(RigParams(), train)
    i = est.names.index("fric.mu_c")
    assert est.std_log_input[i] > 0 and np.all(est.std_log >= est.std_log_output)
    # the propagated part is linear in the declared noise (after the
    # quantisation part, absent here: 4 LSB of noise dither the ADC)
    noisier = [dataclasses.replace(r, force_noise_n=3 * r.force_noise_n) for r in train]
    est3 = E.fit(RigParams(), noisier)
    assert est3.std_log_input[i] / est.std_log_input[i] == pytest.approx(3.0, rel=0.3)
    assert np.allclose(est3.values, est.values)       # the estimate itself is the same
    without = E.fit(RigParams(), train, input_draws=0)
    assert np.all(without.std_log_input == 0) and without.std_log[i] < est.std_log[i]


def test_static_stiffness_from_torque_against_twist() -> None:
    p = RigParams()
    vr = VirtualRig(effects=NOISE.format(seed=4))
    n = 10 * RATE
    duty = np.linspace(0.0, 0.06, n)               # a slow ramp, rotor 1 held by the brake
    run = vr.run(duty, vr.servo_us_for(25.0))
    assert run.true["stuck"].all()
    # stall torque from the duty (the motor creeps at ~0.01 rad/s: its back-EMF
    # is a constant 1 % that goes into the offset, not the slope)
    torque = p.motor_Kt * p.v_supply * duty / p.motor_R
    twist = run.angle("motor") - run.angle("rotor1")
    sel = np.arange(4 * RATE, n, 10)               # after the motor's creep has settled
    fit = E.static_stiffness(torque[sel], twist[sel])
    k_series = 1.0 / (1.0 / p.k_shaft1 + 1.0 / p.k_shaft2)
    print(f"static stiffness {fit.stiffness:.4f} N m/rad, CI {fit.stiffness_ci}, "
          f"series {k_series:.4f}")
    assert fit.stiffness_ci[0] <= k_series <= fit.stiffness_ci[1]
    assert abs(fit.stiffness / k_series - 1) < 0.01 and fit.line.r2 > 0.99


def test_free_decay_and_step_response_of_the_motor() -> None:
    p = RigParams()
    vr = VirtualRig(effects=NOISE.format(seed=5))
    duty = np.concatenate([np.full(2 * RATE, 0.2), np.full(4 * RATE, 0.5)])
    run = vr.run(duty, 1000.0)                      # brake released
    t = np.arange(duty.size) / RATE
    # the twist rings at the first torsional mode after the duty step
    twist = run.angle("motor") - run.angle("rotor1")
    sel = (t >= 2.0) & (t < 4.0)
    dec = E.free_decay(t[sel], twist[sel])
    f1 = Model(p).natural_freqs()[1] / (2 * np.pi)
    print(f"free decay {dec.freq_hz:.4f} Hz (CI {dec.freq_ci}), zeta {dec.zeta:.4f}; "
          f"model's first mode {f1:.4f} Hz")
    assert abs(dec.undamped_hz / f1 - 1) < 0.01
    assert 0.003 < dec.zeta < 0.05
    # the motor speed's first-order response: gain and mechanical time constant
    step = E.step_response(t, E.window_speed(run.angle("motor"), 10, RATE), 2.0)
    w_model, _ = Model(p, SimSettings(h=1e-4)).run_inputs(duty, np.zeros(duty.size), 10)
    jump = w_model[-1, 0] - w_model[2 * RATE - 1, 0]
    tau = (p.J_motor + p.J_rotor2 + p.J_rotor1) * p.motor_R / (p.motor_Kt * p.motor_Ke)
    print(f"step: dy {step.dy:.4f} rad/s (model {jump:.4f}), tau {step.tau:.4f} s "
          f"(J R / (Kt Ke) = {tau:.4f})")
    assert abs(step.dy / jump - 1) < 0.01
    assert abs(step.tau / tau - 1) < 0.03


def write_recording(path: Path, run, pieces: list) -> None:
    """A virtual-rig run as `stickslip run` records it (rig telemetry)."""
    rows = np.zeros(run.t.size, dtype=P.TELEMETRY_DTYPE)
    rows["step"] = np.arange(rows.size) + 1
    rows["t_us"] = np.round(run.t * 1e6).astype(np.uint32)
    rows["count_motor"], rows["count_rotor"] = run.count_motor, run.count_rotor1
    rows["w_motor"] = np.nan_to_num(E.window_speed(run.angle("motor"), 10, RATE))
    rows["w_rotor"] = np.nan_to_num(E.window_speed(run.angle("rotor1"), 10, RATE))
    rows["force"] = run.force_n
    rows["duty"] = np.round(run.duty * 32767).astype(np.int16)
    rows["servo_us"] = np.round(run.servo_us).astype(np.uint16)
    units = {n: "-" for n in P.TELEMETRY_DTYPE.names}
    with Recorder(path, P.TELEMETRY_DTYPE, units=units, rate_hz=RATE,
                  params={"CPR_MOTOR": 2048, "CPR_ROTOR": 2048, "FORCE_GAIN": 0.05,
                          "SERVO_MIN_US": 1000}) as rec:
        row = 0
        for dur, d, f in pieces:
            rec.append(rows[row:row])       # events carry the row count at their time
            rec.event("setpoint", requested={"duty": d, "force_n": f})
            n = int(dur * RATE)
            rec.append(rows[row:row + n])
            row += n


def test_estimate_cli_on_recordings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = RigParams()
    paths = {}
    for name, pieces, seed in (("steps", STEPS, 7), ("brake", BRAKE, 8),
                               ("stickslip", STICKSLIP, 9)):
        vr = VirtualRig(truth, effects=NOISE.format(seed=seed))
        duty, servo = schedule(vr, pieces)
        paths[name] = tmp_path / name
        # the same duty the firmware would report (q15)
        write_recording(paths[name], vr.run(np.round(duty * 32767) / 32767, servo), pieces)
    out = tmp_path / "est"
    starts = ["--start", "J_rotor1=0.005", "--start", "k_shaft2=3.0", "--start", "fric.mu_c=0.3"]
    rc = cli.main(["estimate", str(paths["steps"]), str(paths["brake"]), "--holdout",
                   str(paths["stickslip"]), *starts, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "estimate.json").read_text())
    rows = {r["name"]: r for r in doc["parameters"]}
    for n in E.DEFAULT_PARAMS:
        r = rows[n]
        assert r["ci_low"] <= E.get_param(truth, n) <= r["ci_high"], r
    assert min(doc["fit_index_holdout"]["stickslip"].values()) > 75.0
    assert (out / "residuals.png").stat().st_size > 10_000
    capsys.readouterr()
    # bad input: exit 2, the field named, nothing written
    assert cli.main(["estimate", str(paths["steps"]), "--params", "J_rotor9",
                     "--out", str(tmp_path / "bad")]) == 2
    assert "J_rotor9" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    assert cli.main(["estimate", str(paths["steps"]), "--bound", "k_shaft2=9",
                     "--out", str(tmp_path / "bad")]) == 2
    assert "LO:HI" in capsys.readouterr().err
    assert cli.main(["estimate", str(tmp_path / "none"), "--out", str(tmp_path / "bad")]) == 2
    assert "cannot read" in capsys.readouterr().err
