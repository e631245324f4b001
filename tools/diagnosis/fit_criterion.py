#!/usr/bin/env python3
"""The fit criterion on the self-excited cases: the numbers quoted in
docs/diagnosis.md ("The fit criterion"), from blind cases 6 (backlash) and 5
(LuGre) of the standard set, and the model step against the noise. About 20 s.

    .venv/bin/python tools/diagnosis/fit_criterion.py

For each case: the training cost of the true rig with the candidate at
multiples of the effect's size, as a free run and restarted from the encoders
every SHOOT_S (RigGapModel.predict, what the fit minimises), then the
candidate as the diagnosis fits and scores it with either criterion.
"""
from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from stickslip import estimate as E
from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR


def _ini_value(ini: str, key: str) -> float:
    return float(re.search(rf"{key} = ([0-9.]+)", ini).group(1))


def _cost(model: GR.RigGapModel, values: dict[str, float], runs: list[G.GapRun],
          restarted: bool) -> float:
    """The fit's training cost (sum of squared normalised residuals), restarted
    or over free runs."""
    m = model if restarted else dataclasses.replace(model, shoot_s=0.0)
    return float(np.sum(G.residuals(m, values, runs, G._scales(runs, m.outputs)) ** 2))


def landscape(case: B.Case, candidate: str, key: str, size: float,
              factors: tuple[float, ...]) -> None:
    base = GR.RigGapModel()
    cand = next(e for e in GR.library() if e.name == candidate).extend(base)
    train, _ = G.split(case.runs)
    truth = {p.name: p.value for p in cand.params()}
    truth.update({n: E.get_param(case.rig, n) for n in GR.BASE_FIT})
    for restarted in (False, True):
        costs = [_cost(cand, dict(truth, **{key: f * size}), train, restarted)
                 for f in factors]
        print(f"  {'restarted' if restarted else 'free run '}: cost at "
              f"{' / '.join(f'{f:g}' for f in factors)} x the truth: "
              f"{' / '.join(f'{c:.0f}' for c in costs)}")


def fitted(case: B.Case, candidate: str) -> None:
    """The candidate as the diagnosis fits and scores it (its parameters and the
    bounded re-fit), restarted and in free runs."""
    train, hold = G.split(case.runs)
    eff = next(e for e in GR.library() if e.name == candidate)
    for shoot in (GR.SHOOT_S, 0.0):
        base = GR.RigGapModel(shoot_s=shoot)
        bf = G.fit(base, train)
        r, _ = G._with_effect(eff, base, bf, train, hold, G.score(base, bf.values, hold))
        vals = ", ".join(f"{k} {v:.4g}" for k, v in r.effect_values.items())
        print(f"  fitted and scored {'restarted' if shoot else 'free run '}: {vals}; held-out "
              f"shrink {100 * r.shrink:.0f} %")


def model_step() -> None:
    """The model's step (gap_rig.H_MAX) against the noise: the restarted gap of
    blind cases at their true parameters with 1e-4 s and with the step used."""
    print(f"model step {GR.H_MAX:g} s against 1e-4 s (held-out gap at the true parameters):")
    for seed, kind, effect in ((25, "none", None), (6, "effect", "backlash"),
                               (2, "effect", "servo"), (5, "effect", "lugre")):
        case = B.make_case(seed, kind, effect)
        base = GR.RigGapModel()
        truth = {p.name: p.value for p in base.params()}
        truth.update({n: E.get_param(case.rig, n) for n in GR.BASE_FIT})
        fine, used = (G.score(dataclasses.replace(base, h_max=h), truth, case.runs).gap()
                      for h in (1e-4, GR.H_MAX))
        print(f"  case {seed} ({effect or kind}): {fine:.4f} / {used:.4f}, noise floor "
              f"{G.noise_floor(case.runs, base.outputs):.4f}")


if __name__ == "__main__":
    model_step()
    case = B.make_case(6, "effect", "backlash")
    play = math.radians(_ini_value(case.ini, "gap_deg"))
    print(f"backlash case 6: play {play:.4f} rad")
    landscape(case, "backlash", "fx.play", play, (0.0, 0.5, 1.0, 1.5))
    fitted(case, "backlash")
    case = B.make_case(5, "effect", "lugre")
    compliance = 1.0 / _ini_value(case.ini, "sigma0")
    print(f"LuGre case 5: sigma0 {1 / compliance:g} /rad (compliance {compliance:.4f} rad)")
    landscape(case, "friction_hysteresis", "fx.contact_compliance", compliance,
              (0.1, 0.25, 0.5, 1.0, 2.0))
    fitted(case, "friction_hysteresis")
