#!/usr/bin/env python3
"""Blind-validation benchmark of the gap diagnosis: the full case sets of both
truth generators (the virtual rig and the independent stickslip.gap_truth,
read as CSV), diagnosed without being told, against the targets: top-1 >= 90 %
of the effect cases above the calibrated floor, at most 20 % of the effect
cases within the noise, false attribution <= 5 %; and the independent
generator's cases drawn again from other seeds ("independent, draw 1": the
library was tuned on the misses of the standard draw, not on these). Merges
key "gap_blind" into out/bench.json (also `stickslip diagnose --blind [--draw
1]`, which prints each case)."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from stickslip import gap_blind as B

import bench_json  # tools/bench/bench_json.py, next to this script

ROOT = Path(__file__).resolve().parents[2]
TARGETS = {"top1_accuracy": (">=", 0.90), "within_noise_rate": ("<=", 0.20),
           "false_attribution_rate": ("<=", 0.05)}


def main() -> int:
    out = {"cores": os.cpu_count(), "targets": {k: f"{op} {v}" for k, (op, v) in TARGETS.items()}}
    sets = [(B.GENERATORS[0], B.GENERATORS[0], B.standard_cases()),
            (B.GENERATORS[1], B.GENERATORS[1], B.truth_specs()),
            (f"{B.GENERATORS[1]}, draw 1", B.GENERATORS[1], B.truth_specs(draw=1))]
    for key, gen, specs in sets:
        t0 = time.monotonic()
        res = B.run_all(specs, generator=gen, progress=lambda r, key=key: print(
            f"  {key}: {r.kind} {r.effect} -> {r.verdict} {r.explanation}", flush=True))
        sc = B.score(res)
        met = {k: (sc[k] >= v if op == ">=" else sc[k] <= v) for k, (op, v) in TARGETS.items()}
        out[key] = {**sc, "wall_s": round(time.monotonic() - t0, 1), "targets_met": met}
        print(B.describe_score(sc, key), flush=True)
    print(json.dumps(out, indent=1))
    print(f"wrote {bench_json.merge('gap_blind', out).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
