#!/usr/bin/env python3
"""A LuGre pad stronger than the blind set draws (sigma0 5 and 10 /rad, sigma1
0.5 s/rad; the blind set: 20-80 and 0.2-1), diagnosed with the whole library,
against the ceiling: the held-out shrink of the plant's own law (sim_c's LuGre)
fitted as if it were a candidate. friction_hysteresis' bristles form is that
law, so it should meet the ceiling: this shows the form's reach, not blind
validation. Numbers quoted in docs/diagnosis.md. About 2 min.

    .venv/bin/python tools/diagnosis/strong_lugre.py
"""
from __future__ import annotations

import dataclasses

import numpy as np

from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR

SEED = 5


@dataclasses.dataclass
class PlantLaw:
    """The plant's LuGre law as an effect (the ceiling, not a candidate)."""

    name: str = "plant_lugre"
    description: str = "sim_c's LuGre law, as the virtual rig runs it"

    def params(self) -> list[G.Param]:
        return [G.Param("fric.sigma0", 20.0, 1.0, 200.0, "1/rad"),
                G.Param("fric.sigma1", 0.5, 0.0, 2.0, "s/rad")]

    def extend(self, model: GR.RigGapModel) -> GR.RigGapModel:
        rig = dataclasses.replace(model.rig, fric=dataclasses.replace(model.rig.fric,
                                                                      law="lugre"))
        return dataclasses.replace(model, rig=rig, extra=model.extra + self.params(),
                                   name=f"{model.name} + {self.name}")


def main() -> None:
    rig = B.true_rig(np.random.default_rng(20_000 + SEED))
    for sigma0, sigma1 in ((5.0, 0.5), (10.0, 0.5), (5.0, 0.0)):
        runs, _ = B.make_runs(f"[lugre]\nenabled = true\nsigma0 = {sigma0}\n"
                              f"sigma1 = {sigma1}\n", SEED, rig=rig)
        d = G.diagnose(GR.RigGapModel(), runs, GR.library(), seed=SEED)
        train = [r for r in runs if r.name in d.train]
        hold = [r for r in runs if r.name in d.holdout]
        ceiling, _ = G._with_effect(PlantLaw(), GR.RigGapModel(), d.base, train, hold,
                                    d.base_score)
        fh = next(c for c in d.candidates if c.name == "friction_hysteresis")
        print(f"LuGre sigma0 {sigma0:g} sigma1 {sigma1:g}: base gap "
              f"{d.base_gap_holdout / d.noise_floor:.2f} noise floors; {d.summary()}")
        print(f"  friction_hysteresis shrink {100 * fh.shrink:.0f} % "
              f"({', '.join(f'{k[3:]} {v:.3g}' for k, v in fh.effect_values.items())}); "
              f"the plant's own law {100 * ceiling.shrink:.0f} % (sigma0 "
              f"{ceiling.fit.values['fric.sigma0']:.3g}, sigma1 "
              f"{ceiling.fit.values['fric.sigma1']:.3g})")


if __name__ == "__main__":
    main()
