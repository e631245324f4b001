"""Blind validation of the gap diagnosis on the virtual rig.

Each case draws, with its own seed: one of the virtual rig's effects (its
physical models in hil/plant, run through :mod:`stickslip.virtual_rig`) at a
random magnitude, or none, or an effect whose candidate is removed from the
library ("outside the library"); random set-points; sensor noise. The
diagnosis runs without being told which; :func:`score` compares.

The mapping below is the tester's knowledge, not the diagnoser's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from . import estimate as E
from . import gap as G
from . import gap_rig as GR
from .sim import RigParams
from .virtual_rig import VirtualRig

RATE = 1000.0
NOISE = "[sensor]\nenabled = true\ntau = 0\nnoise_v = 0.02\nseed = {seed}\n"
#: The true rig of a case differs from the model's nominal: each of the base
#: fit's parameters by a random factor within 1 -+ PERTURB (a model is never
#: exactly its rig; the base fit has to find them).
PERTURB = 0.15

#: plant effect -> (the candidate that names it, magnitude sampler -> INI body)
EFFECTS: dict[str, tuple[str, Callable[[np.random.Generator], str]]] = {
    "hbridge": ("deadband_saturation", lambda g: (
        f"deadband = {g.uniform(0.04, 0.10):.4f}\nv_drop = {g.uniform(0.5, 2.0):.3f}\n"
        f"r_source = {g.uniform(0.1, 0.5):.3f}\n")),
    "servo": ("actuator_lag", lambda g: (
        f"tau = {g.uniform(0.03, 0.12):.4f}\nrate = {g.uniform(30, 100):.1f}\n"
        f"k_linkage = {g.uniform(8, 30):.2f}\n")),
    "sensor_delay": ("sensor_delay", lambda g: f"delay = {g.uniform(0.015, 0.05):.4f}\n"),
    "runout": ("position_friction", lambda g: (
        f"runout_mm = {g.uniform(0.05, 0.15):.4f}\nmu_ripple = {g.uniform(0.05, 0.15):.4f}\n"
        f"phase_deg = {g.uniform(-180, 180):.1f}\n")),
    "lugre": ("friction_hysteresis", lambda g: (
        f"sigma0 = {g.uniform(20, 80):.0f}\nsigma1 = {g.uniform(0.2, 1):.3f}\n")),
    "backlash": ("backlash", lambda g: f"gap_deg = {g.uniform(1.0, 4.0):.3f}\n"),
    "drift": ("friction_drift", lambda g: (
        f"heat_capacity = {g.uniform(1, 2):.3f}\ncooling = {g.uniform(0.2, 0.4):.3f}\n"
        f"mu_per_kelvin = {g.uniform(0.01, 0.02):.4f}\ntemp0 = {g.uniform(20, 40):.1f}\n")),
    "bearing": ("bearing_coulomb", lambda g: (
        f"tc_motor = {g.uniform(0.1, 0.25):.4f}\ntc_rotor2 = {g.uniform(0.01, 0.03):.4f}\n"
        f"tc_rotor1 = {g.uniform(0.02, 0.05):.4f}\n")),
}


@dataclass
class Case:
    """One blind case: what the tester knows (``effect``, ``expected``) and the
    runs the diagnoser sees."""

    seed: int
    kind: str                 # one of KINDS
    effect: str | None        # plant section (or the parameter, or the shift), or None
    expected: str | None      # candidate that names it, or None
    ini: str
    runs: list[G.GapRun]
    library: list[str]        # candidates offered to the diagnoser
    setpoints: list[list[tuple[float, float, float]]] = field(default_factory=list)
    rig: RigParams = field(default_factory=RigParams)    # the true rig


def true_rig(g: np.random.Generator, perturb: float = PERTURB) -> RigParams:
    """The nominal rig with each base-fit parameter scaled by U(1 -+ perturb)."""
    nominal = RigParams()
    return E.with_params(nominal, {n: E.get_param(nominal, n) * float(g.uniform(1 - perturb,
                                                                                 1 + perturb))
                                   for n in GR.BASE_FIT})


def make_runs(effects_ini: str, seed: int, *, rig: RigParams | None = None, n_runs: int = 5
              ) -> tuple[list[G.GapRun], list[list[tuple]]]:
    """Virtual-rig runs of the true ``rig`` (default: the nominal) at random
    set-points (the plan of the independent generator, gap_truth.setpoints:
    stick-slip segments among others, ending with a coast-down), each with its
    own sensor-noise seed."""
    from .gap_truth import setpoints

    g = np.random.default_rng(seed)
    runs, plans = [], []
    for i in range(n_runs):
        vr = VirtualRig(rig, effects=NOISE.format(seed=seed * 100 + i + 1) + effects_ini)
        plan = setpoints(g)
        duty = np.concatenate([np.full(int(round(s * RATE)), u) for s, u, _ in plan])
        servo = np.concatenate([np.full(int(round(s * RATE)), vr.servo_us_for(f))
                                for s, _, f in plan])
        run = vr.run(duty, servo, RATE)
        runs.append(GR.run_from_virtual(f"run{i}", run, vr.force_for(servo)))
        plans.append(plan)
    return runs, plans


#: The kinds of case: an effect; none; an effect whose candidate is left out of
#: the library; a parameter the base does not fit several % off ("param", its
#: ``effect`` one of PARAMS); no effect but the measurements logged a few
#: samples early or late ("shifted", ``effect`` the shift in samples).
KINDS = ("effect", "none", "outside", "param", "shifted")
#: parameter-only cases: rig fields the base does not re-fit, off by 5..15 %
PARAMS = ("k_shaft1", "k_shaft2", "J_rotor2", "J_motor")


def make_case(seed: int, kind: str, effect: str | None = None) -> Case:
    """A case of ``kind`` (KINDS; "effect" and "outside" need the plant
    effect, "param" the parameter, "shifted" the shift)."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: allowed {', '.join(KINDS)}")
    g = np.random.default_rng(10_000 + seed)
    rig = true_rig(np.random.default_rng(20_000 + seed))
    names = [e.name for e in GR.library()]
    if kind in ("param", "shifted"):
        if effect is None:
            raise ValueError(f"kind {kind!r} needs a parameter or a shift")
        if kind == "param":
            factor = float(g.choice([-1.0, 1.0]) * g.uniform(0.05, 0.15))
            rig = E.with_params(rig, {effect: E.get_param(rig, effect) * (1.0 + factor)})
        runs, plans = make_runs("", seed, rig=rig)
        if kind == "shifted":
            # measurements logged `effect` samples early (negative: late)
            runs = [G.shifted(r, -int(effect)) for r in runs]
        return Case(seed, kind, effect, None, "", runs, names, plans, rig)
    if kind == "none":
        ini, expected = "", None
    else:
        if effect is None:
            raise ValueError(f"kind {kind!r} needs an effect")
        cand, sample = EFFECTS[effect]
        ini = f"[{effect}]\nenabled = true\n" + sample(g)
        expected = cand if kind == "effect" else None
        if kind == "outside":
            names = [n for n in names if n != cand]
    runs, plans = make_runs(ini, seed, rig=rig)
    return Case(seed, kind, effect, expected, ini, runs, names, plans, rig)


def standard_cases(n_effect_rounds: int = 3, n_none: int = 4, n_outside: int = 4,
                   n_param: int = 4, n_shifted: int = 2) -> list[tuple[int, str, str | None]]:
    """(seed, kind, effect) of the standard blind set: every effect
    ``n_effect_rounds`` times, plus no-effect, outside-the-library,
    parameter-only and shifted cases."""
    out: list[tuple[int, str, str | None]] = []
    seed = 1
    for _ in range(n_effect_rounds):
        for eff in EFFECTS:
            out.append((seed, "effect", eff))
            seed += 1
    for _ in range(n_none):
        out.append((seed, "none", None))
        seed += 1
    effs = list(EFFECTS)
    for i in range(n_outside):
        out.append((seed, "outside", effs[(3 * i + 1) % len(effs)]))
        seed += 1
    for i in range(n_param):
        out.append((seed, "param", PARAMS[i % len(PARAMS)]))
        seed += 1
    for i in range(n_shifted):
        out.append((seed, "shifted", str((1, -1, 2, -2)[i % 4])))
        seed += 1
    return out


#: The verdicts that name a cause.
NAMING = ("explained", "partly explained")


@dataclass
class CaseResult:
    seed: int
    kind: str
    effect: str | None
    expected: str | None
    verdict: str
    explanation: list[str]
    share: float | None        # of the gap above the floor, by the named effect(s)
    base_gap: float
    noise_floor: float
    above_floor: list[str]     # outputs whose base gap is above their floor
    top: list[tuple[str, float]]
    generator: str = "virtual rig"

    @property
    def detectable(self) -> bool:
        """The base model's held-out gap is above the floor on some output."""
        return bool(self.above_floor)

    @property
    def named(self) -> bool:
        return self.verdict in NAMING

    @property
    def correct(self) -> bool:
        if self.kind == "effect":
            return self.named and self.explanation[:1] == [self.expected]
        return not self.named


def result_of(spec: tuple[int, str, str | None], expected: str | None, d: G.Diagnosis,
              generator: str = "virtual rig") -> CaseResult:
    chosen = d.chosen
    seed, kind, effect = spec
    return CaseResult(seed, kind, effect, expected, d.verdict, d.explanation,
                      chosen.share if chosen else None, d.base_gap_holdout, d.noise_floor,
                      d.above_floor, [(c.name, round(c.share, 4)) for c in d.candidates[:3]],
                      generator)


def run_case(spec: tuple[int, str, str | None]) -> CaseResult:
    case = make_case(*spec)
    lib = [e for e in GR.library() if e.name in case.library]
    d = G.diagnose(GR.RigGapModel(), case.runs, lib, seed=spec[0], jobs=1)  # cases in parallel
    return result_of(spec, case.expected, d)


def score(results: Sequence[CaseResult]) -> dict[str, Any]:
    """Top-1 over the effect cases whose gap is above the floor (named first,
    "explained" or "partly explained"), the share of effect cases left within
    the noise, false attribution over the no-effect, outside-the-library,
    parameter-only and shifted cases, and the median share of the gap above
    the floor that correct attributions remove."""
    eff = [r for r in results if r.kind == "effect" and r.detectable]
    hidden = [r for r in results if r.kind == "effect" and not r.detectable]
    neg = [r for r in results if r.kind != "effect"]
    shares = [r.share for r in eff if r.correct and r.share is not None]
    effects = sorted({r.effect for r in results if r.kind == "effect"})
    return {
        "cases": len(results), "effect_cases": len(eff) + len(hidden),
        "effect_cases_detectable": len(eff),
        **{f"{k}_cases": sum(r.kind == k for r in results) for k in KINDS if k != "effect"},
        "top1_accuracy": float(np.mean([r.correct for r in eff])) if eff else math.nan,
        "explained_share": float(np.mean([r.correct and r.verdict == "explained"
                                          for r in eff])) if eff else math.nan,
        # the same over every effect case, an effect below the noise counting as a miss
        "top1_accuracy_all": float(np.mean([r.correct for r in eff + hidden]))
        if eff or hidden else math.nan,
        "within_noise_rate": len(hidden) / (len(eff) + len(hidden)) if eff or hidden
        else math.nan,
        "false_attribution_rate": float(np.mean([not r.correct for r in neg])) if neg
        else math.nan,
        "median_share": float(np.median(shares)) if shares else math.nan,
        "per_effect": {e: f"{sum(r.correct for r in eff if r.effect == e)}/"
                          f"{sum(1 for r in eff if r.effect == e)}" for e in effects},
        "undetected": [f"{r.effect} (gap {r.base_gap:.3f}, floor {r.noise_floor:.3f})"
                       for r in hidden],
        "misses": [f"{r.effect}: {r.verdict} {r.explanation} (top {r.top})"
                   for r in eff if not r.correct],
        "false_attributions": [f"{r.kind} {r.effect}: {r.verdict} {r.explanation}"
                               for r in neg if not r.correct],
    }


#: The virtual rig's short subset (seed, kind, effect) of the standard set (the
#: test suite's, `diagnose --blind --short`): four effects the library covers in
#: the plant's own forms, and one case of each other kind.
SHORT_CASES = [(2, "effect", "servo"), (3, "effect", "sensor_delay"), (4, "effect", "runout"),
               (6, "effect", "backlash"), (25, "none", None), (32, "outside", "sensor_delay"),
               (36, "param", "J_motor"), (38, "shifted", "-1")]

#: The truth generators: our virtual rig (hil/plant) and the independent one
#: (:mod:`stickslip.gap_truth`, read back through the CSV path).
GENERATORS = ("virtual rig", "independent")


#: Seeds of another draw of the independent generator's cases are the standard
#: ones plus this per draw.
DRAW_SEED_STEP = 1000


def truth_specs(short: bool = False, draw: int = 0) -> list[Any]:
    """The independent generator's cases (gap_truth.cases); ``draw`` > 0:
    the same forms and levels from other seeds (other magnitudes, set-points,
    true rigs and noise: cases the library was not tuned on)."""
    import dataclasses

    from . import gap_truth

    return [dataclasses.replace(c, seed=c.seed + DRAW_SEED_STEP * draw)
            for c in gap_truth.cases(short)]


def run_truth_case(spec: Any) -> CaseResult:
    """One case of the independent generator, written as CSV files and a
    channel map and read back as a user's data would be, diagnosed with the
    whole library."""
    import tempfile

    from . import gap_truth

    with tempfile.TemporaryDirectory(prefix="stickslip-blind-") as tmp:
        runs = gap_truth.load_case(gap_truth.write_case(spec, tmp))
    d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=spec.seed, jobs=1)
    label = spec.form if spec.kind in ("effect", "outside", "param") else (
        f"{spec.shift:+d}" if spec.kind == "shifted" else None)
    return result_of((spec.seed, spec.kind, label), spec.expected, d, GENERATORS[1])


def describe_score(sc: dict[str, Any], generator: str = "virtual rig") -> str:
    """The score in one paragraph (the CLI's and the report's)."""
    return (f"{generator}: top-1 {100 * sc['top1_accuracy']:.0f} % over the "
            f"{sc['effect_cases_detectable']} effect cases above the floor "
            f"({100 * sc['explained_share']:.0f} % explained, the rest partly; "
            f"{100 * sc['top1_accuracy_all']:.0f} % over all {sc['effect_cases']}); "
            f"{100 * sc['within_noise_rate']:.0f} % of the effect cases within the noise; "
            f"false attribution {100 * sc['false_attribution_rate']:.0f} % over "
            f"{sc['cases'] - sc['effect_cases']} cases without a library effect; median "
            f"share removed {100 * sc['median_share']:.0f} %")


def run_all(specs: Sequence[Any], jobs: int | None = None, generator: str = GENERATORS[0],
            progress: Callable[[CaseResult], None] | None = None) -> list[CaseResult]:
    """Every case of ``generator`` (its specs: standard_cases or truth_specs),
    on ``jobs`` processes (default: all cores), in the order given;
    ``progress`` gets each result as it is done."""
    import concurrent.futures as cf
    import os

    one = run_case if generator == GENERATORS[0] else run_truth_case
    jobs = jobs or os.cpu_count() or 1
    out: list[CaseResult | None] = [None] * len(specs)
    if jobs == 1:
        for i, s in enumerate(specs):
            out[i] = one(s)
            if progress:
                progress(out[i])
        return out      # type: ignore[return-value]
    with cf.ProcessPoolExecutor(jobs, initializer=G.one_blas_thread) as ex:
        futs = {ex.submit(one, s): i for i, s in enumerate(specs)}
        for f in cf.as_completed(futs):
            out[futs[f]] = f.result()
            if progress:
                progress(out[futs[f]])
    return out      # type: ignore[return-value]


__all__ = ["EFFECTS", "GENERATORS", "KINDS", "NAMING", "PARAMS", "PERTURB", "SHORT_CASES", "Case",
           "CaseResult",
           "describe_score", "make_case", "make_runs", "result_of", "run_all", "run_case",
           "run_truth_case", "score", "standard_cases", "true_rig", "truth_specs"]
