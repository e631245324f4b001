"""The sim-to-real gap diagnosis (stickslip.gap with the rig instance
stickslip.gap_rig) on withheld-effect cases of the virtual rig, a model that is
not ours (docs/examples/thermal_gap.py), and the CLI.

These are single cases with clear answers; the blind validation over the
standard set (`stickslip diagnose --blind`) is what scores the method.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from host_helpers import write_recording

from stickslip import cli
from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR

ROOT = Path(__file__).resolve().parents[2]


def diagnose(case: B.Case) -> G.Diagnosis:
    lib = [e for e in GR.library() if e.name in case.library]
    return G.diagnose(GR.RigGapModel(), case.runs, lib, seed=case.seed,
                      signatures=GR.signatures)


def test_a_late_force_sensor_is_named_with_its_delay() -> None:
    case = B.make_case(4, "effect", "sensor_delay")
    true_delay = float(re.search(r"delay = ([0-9.]+)", case.ini).group(1))
    d = diagnose(case)
    assert d.verdict == "explained" and d.explanation == ["sensor_delay"], d.summary()
    best = d.candidates[0]
    assert best.effect_values["fx.sens_delay"] == pytest.approx(true_delay, rel=0.1)
    assert best.shrink > 0.15 and best.shrink_ci[0] > 0.1
    # it removes all of the gap above the floor; the runner-up (the servo, also in
    # the force path) explains less, and in every bootstrap replicate of the
    # held-out runs: the attribution is not a coin toss
    assert best.share > 0.95 and d.left_above == []
    assert d.candidates[1].shrink < 0.8 * best.shrink and best.p_best > 0.95
    # its signature: the measured force trails the base model's by the delay
    for run, ev in best.evidence.items():
        assert ev["force_lag_s"] == pytest.approx(true_delay, rel=0.1), run


@pytest.mark.parametrize("lag", ["delay", "first_order"])
def test_the_force_lag_signature_is_the_lag_of_the_force_path(lag: str) -> None:
    """The force residual's area per unit command step is the lag: a delay d
    or a first-order lag tau (measured minus model, model = the command)."""
    rate, n = 1000.0, 6000
    cmd = np.repeat([2.0, 9.0, 4.0], n // 3)
    meas = GR._delay(cmd, 30.0) if lag == "delay" else GR._lag(cmd, 0.05, rate)
    run = G.GapRun("r", rate, {"force_cmd": cmd}, {"force": meas})
    ev = GR.signatures("sensor_delay", run, {"force": meas - cmd, "w_rotor1": np.zeros(n)})
    assert ev["force_command_steps"] == 2
    assert ev["force_lag_s"] == pytest.approx(0.030 if lag == "delay" else 0.050, rel=0.02)
    # a command that changes every sample has no steps to measure on
    wave = 5.0 + np.sin(np.arange(n) / rate * 2 * np.pi)
    run = G.GapRun("r", rate, {"force_cmd": wave}, {"force": wave})
    ev = GR.signatures("sensor_delay", run, {"force": np.zeros(n), "w_rotor1": np.zeros(n)})
    assert ev == {"force_command_steps": 0}


def test_a_slow_servo_is_named() -> None:
    d = diagnose(B.make_case(3, "effect", "servo"))
    assert d.explanation == ["actuator_lag"], d.summary()
    assert d.candidates[0].shrink > 0.4


def test_no_effect_gives_no_significant_gap() -> None:
    d = diagnose(B.make_case(17, "none"))
    assert d.verdict == "no significant gap", d.summary()
    assert d.above_floor == [] and d.floor.method == "simulated"
    # the simulated floor is what the base leaves: a model at its fitted values
    # is within a few per cent of a perfect one on every output
    for o, v in d.floors().items():
        assert v["gap"] == pytest.approx(v["floor"], rel=0.06), o


def test_sensor_spikes_are_masked_from_the_fit_and_reported() -> None:
    """One-sided spikes of the force reading (a loose load-cell wire) are the
    sensor's: nearly all found, nothing else masked; the no-effect case then
    stays within the noise, while left in they would put its force gap above
    the floor."""
    case = B.make_case(17, "none")
    g = np.random.default_rng(3)
    spiky, injected = [], {}
    for r in case.runs:
        force = r.outputs["force"].copy()
        at = g.choice(np.flatnonzero(force > 2.0)[::10], 20, replace=False)   # apart
        force[at] += 4.0
        injected[r.name] = set(at.tolist())
        spiky.append(dataclasses.replace(r, outputs={**r.outputs, "force": force}))
    masked, lines = G.mask_artefacts(GR.RigGapModel(), spiky)
    found = {r.name: set(np.flatnonzero(np.isnan(r.outputs["force"])).tolist()) for r in masked}
    assert all(found[k] <= injected[k] for k in found)             # nothing else masked
    assert sum(map(len, found.values())) >= 0.95 * sum(map(len, injected.values()))
    assert all(np.array_equal(np.isnan(m.outputs[o]), np.isnan(r.outputs[o]))
               for m, r in zip(masked, spiky) for o in ("w_motor", "w_rotor1"))
    d = G.diagnose(GR.RigGapModel(), spiky, GR.library(), seed=17)
    assert d.artefacts == lines and all("spike" in a for a in lines)
    assert any(m.startswith(f"sensor artefacts masked from the fit ({len(lines)})")
               for m in d.messages)
    assert d.verdict == "no significant gap", d.summary()
    hold = [r for r in spiky if r.name in d.holdout]
    unmasked = G.score(GR.RigGapModel(), d.base.values, hold).output_gap("force")
    assert unmasked > d.floors()["force"]["limit"] > d.base_score.output_gap("force")


def test_an_effect_outside_the_library_is_not_attributed() -> None:
    case = B.make_case(21, "outside", "servo")        # actuator_lag withheld
    assert "actuator_lag" not in case.library
    d = diagnose(case)
    # the force is no better predicted than by its mean, and nothing in the
    # library cures that: no attribution
    assert d.verdict in ("unexplained", "model inadequate") and not d.explanation, d.summary()
    assert d.base_gap_holdout > 3 * d.noise_floor and "force" in d.above_floor


def test_free_play_is_found_by_the_restarted_fit() -> None:
    """Free play changes the stick-slip period, so a free run's cost is a needle
    in the play (the phase drifts within seconds); restarted from the encoders
    every SHOOT_S (RigGapModel.predict) the fit finds the play and names it."""
    case = B.make_case(6, "effect", "backlash")
    play = math.radians(float(re.search(r"gap_deg = ([0-9.]+)", case.ini).group(1)))
    d = diagnose(case)
    assert d.explanation == ["backlash"], d.summary()
    best = d.candidates[0]
    assert best.effect_values["fx.play"] == pytest.approx(play, rel=0.15)
    assert best.shrink > 0.25 and best.shrink_ci[0] > 0.2


def test_a_pad_cooling_from_a_hot_start_is_named_as_drift() -> None:
    """The plant's pad starts 40 K warm and cools (time constant C / G = 2.5 s),
    its friction 3 %/K above nominal: friction_drift's settling start names it."""
    rig = B.true_rig(np.random.default_rng(20_005))
    runs, _ = B.make_runs("[drift]\nenabled = true\nheat_capacity = 1\ncooling = 0.4\n"
                          "mu_per_kelvin = 0.03\ntemp0 = 40\n", 5, rig=rig)
    d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=5)
    assert d.explanation == ["friction_drift"], d.summary()
    best = d.candidates[0]
    print(d.summary(), best.effect_values)
    assert best.effect_values["fx.drift_step"] > 0.3          # more friction at the start
    assert best.effect_values["fx.drift_tau"] == pytest.approx(2.5, rel=0.3)
    assert best.shrink > 0.3


def test_a_damped_bristle_pad_is_named_with_its_bristles() -> None:
    """A LuGre pad with soft, damped bristles (sigma0 5 /rad, sigma1 0.5 s/rad):
    the elasto-plastic form leaves it unexplained (5 % of the gap, the plant's
    own law 49 %); friction_hysteresis' bristles form names it and finds the
    bristles. The plant's LuGre is sim_c's law, as the form's is: this checks
    the form's reach; the independent generator's damped Dahl pads are the
    blind check."""
    rig = B.true_rig(np.random.default_rng(20_005))
    runs, _ = B.make_runs("[lugre]\nenabled = true\nsigma0 = 5\nsigma1 = 0.5\n", 5, rig=rig)
    d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=5)
    assert d.explanation == ["friction_hysteresis"], d.summary()
    assert d.chosen.form == "bristles" and d.chosen.share > 0.7
    assert 1.0 / d.chosen.effect_values["fx.bristle_compliance"] == pytest.approx(5.0, rel=0.3)
    assert d.chosen.effect_values["fx.bristle_damping"] == pytest.approx(0.5, rel=0.3)


def _truth_runs(form: str, tmp_path: Path) -> tuple[list[G.GapRun], dict[str, float], int]:
    """The independent generator's standard case of ``form``, read back through
    the CSV path as the blind set reads it, with its true effect values."""
    from stickslip import gap_truth as T

    spec = next(s for s in B.truth_specs() if s.form == form and s.kind == "effect")
    return T.load_case(T.write_case(spec, tmp_path / "case")), T.effect_values(spec), spec.seed


def test_a_brake_disc_on_a_compliant_hub_is_named_and_a_light_one_is_not(tmp_path) -> None:
    """The independent generator's disc on a compliant hub (the encoder on the
    hub): disc_compliance names it and finds the disc's share and the hub's
    stiffness. A LuGre pad with friction_hysteresis withheld: the disc form
    imitates the contact's compliance with the lightest disc it may (a fifth
    of rotor 1) and is not named (DISC_MIN); before that rule it was, "partly"."""
    runs, fx, seed = _truth_runs("disc_compliance/hub", tmp_path)
    d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=seed)
    assert d.explanation == ["disc_compliance"] and d.chosen.share > 0.7, d.summary()
    v = d.chosen.effect_values
    assert v["fx.disc_share"] == pytest.approx(1.0 - fx["hub_share"], abs=0.1)
    assert v["fx.disc_k"] == pytest.approx(1.0 / fx["comp"], rel=0.3)
    case = B.make_case(30, "outside", "lugre")
    assert "friction_hysteresis" not in case.library
    d = diagnose(case)
    assert not d.explanation, d.summary()
    assert any("disc_compliance" in m and "not the effect named" in m for m in d.messages)


def test_a_warm_winding_is_named_over_the_runs_in_order(tmp_path) -> None:
    """The independent generator's winding, 79 K warm at the first run and
    cooling over the five: a constant armature resistance is a torque scale
    the re-fit of stiffnesses and inertias matches (as much of the gap: "model
    inadequate", as when the runs are taken afresh); told that the runs are a
    sequence, the warm winding form follows its temperature from run to run
    and is named."""
    runs, fx, seed = _truth_runs("motor_electrics/winding_heat", tmp_path)
    assert runs[1].previous is runs[0]
    d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=seed)
    assert d.explanation == ["motor_electrics"] and d.chosen.form == "warm", d.summary()
    refit = next(c for c in d.candidates if c.name == "parameters")
    assert d.chosen.share > refit.share + 0.1
    assert any("one sequence" in m for m in d.messages)


def _thermal_example():
    spec = importlib.util.spec_from_file_location("thermal_gap",
                                                  ROOT / "docs" / "examples" / "thermal_gap.py")
    ex = importlib.util.module_from_spec(spec)
    sys.modules["thermal_gap"] = ex          # dataclasses look their module up
    spec.loader.exec_module(ex)
    return ex


def test_a_model_that_is_not_ours() -> None:
    ex = _thermal_example()
    d = G.diagnose(ex.Block(), ex.make_runs(delay_s=20.0), ex.CANDIDATES)
    assert d.explanation == ["sensor_delay"]
    assert d.candidates[0].effect_values["delay_s"] == pytest.approx(20.0, abs=0.5)
    # with the delay in, the re-fitted physics comes out right (the base alone absorbs
    # part of the delay into a larger heat capacity)
    assert d.candidates[0].fit.values["C"] == pytest.approx(500.0, rel=0.02)
    assert d.base.values["C"] > 520.0
    # and with an honest sensor there is nothing to explain
    d0 = G.diagnose(ex.Block(), ex.make_runs(delay_s=0.0), ex.CANDIDATES)
    assert d0.verdict == "no significant gap", d0.summary()


@dataclasses.dataclass
class _Form:
    """One of a family's forms: an effect of the example with a form name."""

    effect: object
    form: str
    name: str = "heat_path"
    requires: dict = dataclasses.field(default_factory=dict)

    @property
    def description(self) -> str:
        return self.effect.description

    def params(self) -> list:
        return self.effect.params()

    def extend(self, model):
        return self.effect.extend(model)


@dataclasses.dataclass
class _Family:
    forms: list
    name: str = "heat_path"
    description: str = "the heat path differs: the heater saturates, or the thermometer lags"

    def params(self) -> list:
        return [p for f in self.forms for p in f.params()]

    def extend(self, model):
        raise AssertionError("a family is fitted form by form, never as their sum")


def test_a_family_is_fitted_form_by_form_and_stands_for_the_one_that_fits() -> None:
    """The example's two candidates as the forms of one family: each is fitted
    alone (never both parameters at once), the family is named with the form
    the training runs favour, and the report's model is that form's."""
    ex = _thermal_example()
    fam = _Family([_Form(ex.CANDIDATES[0], "saturation"), _Form(ex.CANDIDATES[1], "lag")])
    runs = ex.make_runs(delay_s=20.0)
    d = G.diagnose(ex.Block(), runs, [fam], jobs=1)
    assert d.explanation == ["heat_path"], d.summary()
    best = d.candidates[0]
    assert best.form == "lag" and set(best.effect_values) == {"delay_s"}
    assert best.effect_values["delay_s"] == pytest.approx(20.0, abs=0.5)
    assert d.summary().startswith("explained by heat_path (lag):")
    assert [p.name for p in G.extended(ex.Block(), [fam], best).params()] == ["C", "R", "delay_s"]


def test_a_candidate_fitted_short_of_what_it_requires_is_not_named() -> None:
    """An effect that is only what it is named above a magnitude (a free play
    of 0 is none): the thermometer's delay, required to be at least 30 s, is
    fitted at 20 s and so not named, with a note; required at 5 s it is."""
    ex = _thermal_example()
    runs = ex.make_runs(delay_s=20.0)
    d = G.diagnose(ex.Block(), runs, [_Form(ex.CANDIDATES[1], "", requires={"delay_s": 30.0})],
                   jobs=1)
    assert d.explanation == [] and d.candidates[0].absent, d.summary()
    assert any("not the effect named" in m for m in d.messages), d.messages
    d = G.diagnose(ex.Block(), runs, [_Form(ex.CANDIDATES[1], "", requires={"delay_s": 5.0})],
                   jobs=1)
    assert d.explanation == ["heat_path"] and not d.candidates[0].absent, d.summary()


def _free_block(ex):
    """The example's block as a model that says nothing of how it measures:
    free runs only, no predict(), no synthesize()."""

    @dataclasses.dataclass
    class FreeBlock:
        extra: list = dataclasses.field(default_factory=list)
        name: str = "heated block"
        outputs: tuple = ("T",)
        params = ex.Block.params
        simulate = ex.Block.simulate

    return FreeBlock()


def test_the_floor_of_a_model_without_a_sensor_model_is_simulated_too() -> None:
    """A model without synthesize(): its floor is its own free run plus the
    declared noise, scored as the runs. A 1.5 s thermometer delay (gap 1.5
    floors) is then above it and named; a 0.2 s one is not."""
    ex = _thermal_example()
    model = _free_block(ex)
    assert not hasattr(model, "synthesize") and not hasattr(model, "predict")
    d = G.diagnose(model, ex.make_runs(delay_s=1.5), ex.CANDIDATES)
    assert d.floor.method == "simulated" and d.floor.sd() > 0
    assert d.verdict == "explained" and d.explanation == ["sensor_delay"], d.summary()
    assert d.candidates[0].effect_values["delay_s"] == pytest.approx(1.5, abs=0.3)
    d = G.diagnose(model, ex.make_runs(delay_s=0.2), ex.CANDIDATES)
    assert d.verdict == "no significant gap" and d.explanation == [], d.summary()


def test_candidates_and_pairs_fitted_in_parallel_equal_the_serial_fits() -> None:
    ex = _thermal_example()
    model, runs = ex.Block(), ex.make_runs(delay_s=20.0)
    train, hold = G.split(runs)
    base_fit = G.fit(model, train)
    ctx = (model, base_fit, train, hold, G.score(model, base_fit.values, hold))
    effects = list(ex.CANDIDATES) + [G._Pair(ex.CANDIDATES[0], ex.CANDIDATES[1])]
    serial = G._fit_effects(effects, ctx, 1, None)
    parallel = G._fit_effects(effects, ctx, 2, None)
    assert [r.name for r, _ in parallel] == [e.name for e in effects]
    for (a, _), (b, _) in zip(serial, parallel, strict=True):
        assert a.fit.values == b.fit.values and a.shrink == b.shrink


def test_diagnose_cli_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    from stickslip.virtual_rig import VirtualRig

    fx = "[sensor_delay]\nenabled = true\ndelay = 0.03\n"
    g = np.random.default_rng(5)
    paths = []
    for i in range(4):
        vr = VirtualRig(effects=B.NOISE.format(seed=i + 1) + fx)
        plan = [(2.0, float(g.uniform(0.3, 0.8)), float(g.uniform(2, 12))) for _ in range(3)]
        duty = np.concatenate([np.full(2000, u) for _, u, _ in plan])
        servo = np.concatenate([np.full(2000, vr.servo_us_for(f)) for _, _, f in plan])
        run = vr.run(np.round(duty * 32767) / 32767, servo)
        paths.append(tmp_path / f"rec{i}")
        write_recording(paths[-1], run, plan, firmware_order=True)
    out = tmp_path / "diag"
    assert cli.main(["diagnose", *map(str, paths), "--out", str(out)]) == 0
    doc = json.loads((out / "diagnosis.json").read_text())
    assert doc["verdict"] == "explained" and doc["explanation"] == ["sensor_delay"]
    # every candidate's stick-slip metric errors on the held-out run, and the base's
    for e in [doc["base_stick_slip_errors"]] + [c["stick_slip_errors"] for c in doc["ranking"]]:
        assert set(e) == {"severity", "stick_fraction"} and all(0 <= v < 2 for v in e.values())
    # per output before and after: the force (the sensor's delay) shrinks most
    po = doc["per_output"]
    assert set(po) == {"w_motor", "w_rotor1", "force"}
    assert po["force"]["after"] < po["force"]["before"]
    assert po["force"]["shrink"] == max(v["shrink"] for v in po.values())
    # four recordings hold one out: its interval is a point, and the report says so
    assert doc["holdout"] == ["rec1"] and any("one held-out run" in m for m in doc["messages"])
    text = (out / "report.md").read_text()
    for part in ("## Where", "## Which", "## How much", "sensor_delay", "gap_map.png"):
        assert part in text
    for png in ("gap_map.png", "gap_map_after.png", "overlay.png"):
        assert (out / png).stat().st_size > 20_000
    # with both force-path candidates withheld: unexplained, and localized in the force
    capsys.readouterr()
    out2 = tmp_path / "diag2"
    assert cli.main(["diagnose", *map(str, paths), "--exclude", "sensor_delay", "actuator_lag",
                     "--out", str(out2)]) == 0
    doc2 = json.loads((out2 / "diagnosis.json").read_text())
    assert doc2["verdict"] == "unexplained", doc2["summary"]
    # the outputs above their floor, as the headline says, with where in them
    assert doc2["localized"].startswith("the gap above the floor is in force; force: ")
    assert f"**localized: {doc2['localized']}**" in (out2 / "report.md").read_text()
    assert f"localized: {doc2['localized']}" in capsys.readouterr().out
    assert doc["localized"] is None
    assert cli.main(["diagnose", str(paths[0]), "--out", str(out)]) == 2
    assert "at least two recordings" in capsys.readouterr().err
