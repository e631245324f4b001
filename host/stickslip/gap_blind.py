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
    kind: str                 # "effect", "none", "outside"
    effect: str | None        # plant section, or None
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


def make_runs(effects_ini: str, seed: int, *, rig: RigParams | None = None, n_runs: int = 5,
              segments: int = 3, segment_s: float = 2.0
              ) -> tuple[list[G.GapRun], list[list[tuple]]]:
    """Virtual-rig runs of the true ``rig`` (default: the nominal) at random
    set-points (``segments`` per run: duty 0.25..0.8 at 1..12 N, alternating
    with duty 0.25..0.4 at 8..14 N), each with its own sensor-noise seed."""
    g = np.random.default_rng(seed)
    runs, plans = [], []
    for i in range(n_runs):
        vr = VirtualRig(rig, effects=NOISE.format(seed=seed * 100 + i + 1) + effects_ini)
        # every other segment in the stick-slip region (low duty, high force), where
        # friction shapes the motion; the others anywhere
        plan = [(segment_s, float(g.uniform(0.25, 0.4)), float(g.uniform(8.0, 14.0))) if j % 2
                else (segment_s, float(g.uniform(0.25, 0.8)), float(g.uniform(1.0, 12.0)))
                for j in range(segments)]
        n = int(segment_s * RATE)
        duty = np.concatenate([np.full(n, u) for _, u, _ in plan])
        servo = np.concatenate([np.full(n, vr.servo_us_for(f)) for _, _, f in plan])
        run = vr.run(duty, servo, RATE)
        runs.append(GR.run_from_virtual(f"run{i}", run, vr.force_for(servo)))
        plans.append(plan)
    return runs, plans


def make_case(seed: int, kind: str, effect: str | None = None) -> Case:
    """A case of ``kind`` ("effect" needs ``effect``; "outside": ``effect``'s
    candidate is left out of the library)."""
    g = np.random.default_rng(10_000 + seed)
    rig = true_rig(np.random.default_rng(20_000 + seed))
    names = [e.name for e in GR.library()]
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


def standard_cases(n_effect_rounds: int = 3, n_none: int = 4, n_outside: int = 4
                   ) -> list[tuple[int, str, str | None]]:
    """(seed, kind, effect) of the standard blind set: every effect
    ``n_effect_rounds`` times, plus no-effect and outside-the-library cases."""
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
    return out


@dataclass
class CaseResult:
    seed: int
    kind: str
    effect: str | None
    expected: str | None
    verdict: str
    explanation: list[str]
    shrink: float | None       # of the attributed effect
    base_gap: float
    noise_floor: float
    top: list[tuple[str, float]]

    @property
    def detectable(self) -> bool:
        """The base model's held-out gap is above the noise: something to explain."""
        return self.base_gap > G.GAP_OVER_NOISE * self.noise_floor

    @property
    def correct(self) -> bool:
        if self.kind == "effect":
            return self.verdict == "explained" and self.explanation[:1] == [self.expected]
        return self.verdict != "explained"


def run_case(spec: tuple[int, str, str | None]) -> CaseResult:
    seed, kind, effect = spec
    case = make_case(seed, kind, effect)
    lib = [e for e in GR.library() if e.name in case.library]
    d = G.diagnose(GR.RigGapModel(), case.runs, lib, seed=seed, jobs=1)   # cases run in parallel
    chosen = next((c for c in d.candidates + d.pairs if c.name == " + ".join(d.explanation)),
                  None)
    return CaseResult(seed, kind, effect, case.expected, d.verdict, d.explanation,
                      chosen.shrink if chosen else None, d.base_gap_holdout, d.noise_floor,
                      [(c.name, round(c.shrink, 4)) for c in d.candidates[:3]])


def score(results: Sequence[CaseResult]) -> dict[str, Any]:
    """Top-1 accuracy over the effect cases whose gap is detectable (an effect
    below the noise has no right answer but "no significant gap", reported as
    undetected), false attribution over the no-effect and outside-the-library
    cases, and the median held-out shrink of the correct attributions."""
    eff = [r for r in results if r.kind == "effect" and r.detectable]
    hidden = [r for r in results if r.kind == "effect" and not r.detectable]
    neg = [r for r in results if r.kind != "effect"]
    shrinks = [r.shrink for r in eff if r.correct and r.shrink is not None]
    return {
        "cases": len(results), "effect_cases": len(eff) + len(hidden),
        "effect_cases_detectable": len(eff), "none_cases": sum(r.kind == "none" for r in results),
        "outside_cases": sum(r.kind == "outside" for r in results),
        "top1_accuracy": float(np.mean([r.correct for r in eff])) if eff else math.nan,
        # the same over every effect case, an effect below the noise counting as a miss
        "top1_accuracy_all": float(np.mean([r.correct for r in eff + hidden]))
        if eff or hidden else math.nan,
        "false_attribution_rate": float(np.mean([not r.correct for r in neg])) if neg
        else math.nan,
        "median_shrink": float(np.median(shrinks)) if shrinks else math.nan,
        "per_effect": {e: f"{sum(r.correct for r in eff if r.effect == e)}/"
                          f"{sum(1 for r in eff if r.effect == e)}" for e in EFFECTS},
        "undetected": [f"{r.effect} (gap {r.base_gap:.3f}, noise {r.noise_floor:.3f})"
                       for r in hidden],
        "misses": [f"{r.effect}: {r.verdict} {r.explanation} (top {r.top})"
                   for r in eff if not r.correct],
        "false_attributions": [f"{r.kind} {r.effect}: {r.explanation}"
                               for r in neg if not r.correct],
    }


def run_all(specs: Sequence[tuple[int, str, str | None]], jobs: int | None = None
            ) -> list[CaseResult]:
    """Every case, on ``jobs`` processes (default: all cores)."""
    import concurrent.futures as cf
    import os

    jobs = jobs or os.cpu_count() or 1
    if jobs == 1:
        return [run_case(s) for s in specs]
    with cf.ProcessPoolExecutor(jobs) as ex:
        return list(ex.map(run_case, specs))


__all__ = ["EFFECTS", "PERTURB", "Case", "CaseResult", "make_case", "make_runs", "run_all",
           "run_case", "score", "standard_cases", "true_rig"]
