#!/usr/bin/env python3
"""Why the blind validation misses backlash and LuGre: the numbers quoted in
docs/diagnosis.md ("Why backlash and LuGre are missed"), from blind cases 6
(backlash) and 5 (LuGre) of the standard set. About 2 min on one core.

    .venv/bin/python tools/diagnosis/why_missed.py
"""
from __future__ import annotations

import math
import re

import numpy as np

from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR


def _ini_value(ini: str, key: str) -> float:
    return float(re.search(rf"{key} = ([0-9.]+)", ini).group(1))


def _cost(model: GR.RigGapModel, values: dict[str, float], runs: list[G.GapRun]) -> float:
    """The fit's training cost: sum of squared normalised residuals."""
    r = G.residuals(model, values, runs, G._scales(runs, model.outputs))
    return float(np.sum(r ** 2))


def backlash(seed: int = 6) -> None:
    case = B.make_case(seed, "effect", "backlash")
    play = math.radians(_ini_value(case.ini, "gap_deg"))
    base = GR.RigGapModel()
    cand = next(e for e in GR.library() if e.name == "backlash").extend(base)
    train, _ = G.split(case.runs)
    truth = {p.name: p.value for p in cand.params()}          # the plant runs the nominal rig
    bf = G.fit(base, train)
    print(f"backlash case {seed}: play {play:.4f} rad")
    print(f"  base fit: mu_s {bf.values['fric.mu_s']:.3f}, mu_c {bf.values['fric.mu_c']:.3f} "
          f"(truth {truth['fric.mu_s']:.3f}, {truth['fric.mu_c']:.3f}); "
          f"training cost {_cost(base, bf.values, train):.0f}")
    for f in (1.0, 0.5, 1.5):
        v = dict(truth, **{"fx.play": f * play})
        print(f"  nominal rig, {f:.1f} x the play: training cost {_cost(cand, v, train):.0f}")
    v = dict(truth, **{"fx.play": play})
    worst = 0.0
    for r, plan in zip(case.runs, case.setpoints):
        w_sim, w = cand.simulate(v, r)["w_rotor1"], r.outputs["w_rotor1"]
        n = len(w) // len(plan)
        for i in range(len(plan)):
            sl = slice(i * n + 300, (i + 1) * n)             # after each set-point's transient
            worst = max(worst, abs(float(np.std(w[sl]) - np.std(w_sim[sl]))))
    print(f"  at the true play, the rotor-1 speed spread per set-point differs by at most "
          f"{worst:.3f} rad/s")
    _fitted(base, bf, "backlash", case)


def lugre(seed: int = 5) -> None:
    case = B.make_case(seed, "effect", "lugre")
    sigma0 = _ini_value(case.ini, "sigma0")
    base = GR.RigGapModel()
    cand = next(e for e in GR.library() if e.name == "friction_hysteresis").extend(base)
    train, hold = G.split(case.runs)
    bf = G.fit(base, train)
    print(f"LuGre case {seed}: sigma0 {sigma0:g} /rad")
    print(f"  base fit: held-out gap {G.score(base, bf.values, hold).gap():.4f}, "
          f"training gap {G.score(base, bf.values, train).gap():.4f}")
    v = {p.name: p.value for p in cand.params()}
    v.update(bf.values)
    v["fx.contact_compliance"] = 0.25 / sigma0
    print(f"  + elasto-plastic contact, compliance {0.25 / sigma0:.4f} rad: held-out gap "
          f"{G.score(cand, v, hold).gap():.4f}, training gap {G.score(cand, v, train).gap():.4f}")
    _fitted(base, bf, "friction_hysteresis", case)


def _fitted(base: GR.RigGapModel, bf: G.Fit, name: str, case: B.Case) -> None:
    """The candidate as the diagnosis fits it (its parameters and the bounded re-fit)."""
    train, hold = G.split(case.runs)
    eff = next(e for e in GR.library() if e.name == name)
    r, _ = G._with_effect(eff, base, bf, train, hold, G.score(base, bf.values, hold))
    vals = ", ".join(f"{k} {v:.4g}" for k, v in r.effect_values.items())
    print(f"  {name} as fitted: {vals}; held-out shrink {100 * r.shrink:.0f} %")


if __name__ == "__main__":
    backlash()
    lugre()
