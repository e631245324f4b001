"""Blind validation of the gap diagnosis (stickslip.gap_blind): the standard
32 cases of the virtual rig (8 effects x 3 at random magnitudes and
set-points, 4 without an effect, 4 with the matching candidate withheld from
the library), diagnosed without being told. Prints the score (pytest -s).

The issue's targets are top-1 >= 90 % and false attribution <= 10 %; measured
(docs/diagnosis.md): top-1 94 % of the effect cases above the noise, false
attribution 0 %. Over all effect cases, an effect within the noise counting as
a miss, 67 %: gaps within 1.5 noise floors are not attributed (gap.GAP_OVER_NOISE).
"""

from __future__ import annotations

import json

from stickslip import gap_blind as B


def test_blind_cases() -> None:
    specs = B.standard_cases()
    assert len(specs) >= 30
    res = B.run_all(specs, jobs=2)
    s = B.score(res)
    print(json.dumps(s, indent=1))
    # no effect at all: never attributed
    assert all(r.correct for r in res if r.kind == "none")
    assert s["false_attribution_rate"] <= 0.10
    assert s["top1_accuracy"] >= 0.9 and s["effect_cases_detectable"] >= 15
    assert s["top1_accuracy_all"] >= 0.65
    # the effects the library covers well are named every time they show
    for eff in ("servo", "sensor_delay", "runout", "backlash"):
        got, of = map(int, s["per_effect"][eff].split("/"))
        assert got == of and of >= 2, (eff, s["per_effect"][eff])
    assert s["median_shrink"] > 0.3
