#!/usr/bin/env python3
"""Gap-diagnosis benchmark: 10 runs x 60 s at 1 kHz of the virtual rig (a slow
brake servo), the whole candidate library; wall time of the whole diagnosis
(noise-floor calibration included) against the target of 2 min on 2 cores.
Merges key "gap" into out/bench.json."""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from stickslip import gap as G
from stickslip import gap_rig as GR
from stickslip.virtual_rig import VirtualRig

import bench_json  # tools/bench/bench_json.py, next to this script

ROOT = Path(__file__).resolve().parents[2]
TARGET_S = 120.0
N_RUNS, RUN_S, SEGMENT_S = 10, 60.0, 5.0
EFFECTS = ("[sensor]\nenabled = true\ntau = 0\nnoise_v = 0.02\nseed = {seed}\n"
           "[servo]\nenabled = true\ntau = 0.06\nrate = 60\nk_linkage = 20\n")


def runs() -> list[G.GapRun]:
    g = np.random.default_rng(7)
    out = []
    n_seg = int(RUN_S / SEGMENT_S)
    for i in range(N_RUNS):
        vr = VirtualRig(effects=EFFECTS.format(seed=i + 1))
        plan = [(float(g.uniform(0.25, 0.8)), float(g.uniform(1.0, 12.0))) for _ in range(n_seg)]
        n = int(SEGMENT_S * 1000)
        duty = np.concatenate([np.full(n, u) for u, _ in plan])
        servo = np.concatenate([np.full(n, vr.servo_us_for(f)) for _, f in plan])
        out.append(GR.run_from_virtual(f"run{i}", vr.run(duty, servo), vr.force_for(servo)))
    return out


def main() -> int:
    data = runs()
    lib = GR.library()                                 # the whole library
    t0 = time.monotonic()
    d = G.diagnose(GR.RigGapModel(), data, lib,
                   progress=lambda s: print(f"  {time.monotonic() - t0:6.1f} s: {s}", flush=True))
    wall = time.monotonic() - t0
    res = {"runs": N_RUNS, "run_s": RUN_S, "rate_hz": 1000, "candidates": len(lib),
           "wall_s": round(wall, 1), "target_s": TARGET_S, "target_met": wall <= TARGET_S,
           "cores": os.cpu_count(), "verdict": d.verdict, "explanation": d.explanation,
           "machine": platform.machine()}
    print(json.dumps(res, indent=1))
    print(f"wrote {bench_json.merge('gap', res).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
