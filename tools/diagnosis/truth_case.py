#!/usr/bin/env python3
"""One case of the independent truth generator (stickslip.gap_truth), written
as CSV and read back as the blind validation reads it, diagnosed with the
whole library; prints the verdict and the first candidates with their shares.
The per-case figures of docs/diagnosis.md ("What is still missed") come from
it. About 30-60 s a case.

    .venv/bin/python tools/diagnosis/truth_case.py FORM [--nth K] [--draw D] [--forms FAMILY]
        [--afresh]

FORM: a case's form (e.g. backlash/hub) or kind (none, shifted); --nth: the
K-th case of it (0 first); --draw: the generator's draw (gap_blind.truth_specs);
--forms: rank that family's forms as candidates of their own; --afresh: the
runs as if each started afresh (not told that they were recorded in order).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile

from stickslip import gap as G
from stickslip import gap_blind as B
from stickslip import gap_rig as GR
from stickslip import gap_truth as T


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("form")
    ap.add_argument("--nth", type=int, default=0)
    ap.add_argument("--draw", type=int, default=0)
    ap.add_argument("--forms", metavar="FAMILY")
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--afresh", action="store_true")
    a = ap.parse_args(argv)
    hits = [s for s in B.truth_specs(draw=a.draw) if a.form in (s.form, s.kind)]
    if a.nth >= len(hits):
        print(f"form: {a.form!r} has {len(hits)} case(s) in draw {a.draw}", file=sys.stderr)
        return 2
    spec = hits[a.nth]
    lib = []
    for e in GR.library():
        if e.name == a.forms and e.forms:
            lib += [dataclasses.replace(f, name=f"{f.name}/{f.form}", form="") for f in e.forms]
        else:
            lib.append(e)
    with tempfile.TemporaryDirectory() as tmp:
        runs = T.load_case(T.write_case(spec, tmp))
    if a.afresh:
        runs = [dataclasses.replace(r, previous=None, rest_s=0.0) for r in runs]
    d = G.diagnose(GR.RigGapModel(), runs, lib, seed=spec.seed, jobs=1)
    print(f"{spec.name} (seed {spec.seed}): {d.summary()}")
    for c in d.candidates[:a.top]:
        vals = ", ".join(f"{k.split('.')[-1]} {v:.3g}" for k, v in c.effect_values.items())
        print(f"  {c.label:36s} share {100 * c.share:4.0f} % ({100 * c.share_ci[0]:.0f}.."
              f"{100 * c.share_ci[1]:.0f} %) significant {c.significant}  {vals}")
    for m in d.problems + d.messages:
        print(f"  {m}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
