#!/usr/bin/env python3
"""Sweep benchmark: a bifurcation sweep of the rig through the C fast path against
scipy solve_ivp (stickslip.reference) at matched accuracy; merges key "sweep" into
out/bench.json (the other keys are kept).

The sweep: 200 motor speeds 50..125 RPM at 7.5 N pad force, each from rest for 60 s
(30 s settle, 30 s dwell recorded at 1 kHz), the firmware's speed PI at 1 kHz on
the DC-motor rig model (sim_c/ss_speed_pi), `stickslip.sweep.run_host` on all cores.

The reference: the same set-points from rest with scipy (DOP853, exact Karnopp
events) on a subset, the speed PI re-written here from firmware/control.c (ramp,
anti-windup, 8-bit PWM) and applied between 1 ms solve_ivp segments.

Matched accuracy: both must be within ACCURACY of a converged solution (the C model
at a 10x smaller step) in severity, stick fraction and limit-cycle period, on every
subset point (absolute ACCURACY on severities below 0.1, where 1 % of nothing is
noise). The speed-up is the reference's time per set-point over the C model's, one
core each; the sweep figure compares wall times (the reference's extrapolated from
the subset).
"""
from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from stickslip import protocol as P
from stickslip import reference as R
from stickslip import sweep as S
from stickslip.sim import RigParams, SimSettings

import bench_json  # tools/bench/bench_json.py, next to this script

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "out"
SWEEP = {"model": "rig", "direction": "up", "start": "rest", "settle_s": 30.0, "dwell_s": 30.0,
         "record_rate_hz": 1000,
         "axes": {"speed_rpm": {"from": 50.0, "to": 125.0, "points": 200}, "force_n": 7.5}}
SUBSET = (0, 40, 160)  # 50 RPM and ~65 RPM (stick-slip), ~110 RPM (smooth sliding)
ACCURACY = 0.01
FINE = 10  # converged solution: the C step / FINE
REF_TOL = {"rtol": 1e-6, "atol": 1e-8}
TARGET_SPEEDUP = 100.0


def reference_point(rpm: float, force: float, settle_s: float, dwell_s: float
                    ) -> tuple[S.PointSeries, float]:
    """One set-point from rest with solve_ivp, the speed PI between 1 ms segments.
    Returns the dwell window and the wall time, s."""
    ch = R.chain_from_rig(RigParams())
    st = SimSettings()
    n = ch.n
    g = {k: P.PARAM_BY_NAME[k].default for k in ("SPEED_KP", "SPEED_KI", "SPEED_RAMP")}
    dt = 1.0 / S.CONTROL_RATE_HZ
    n_settle = int(round(settle_s / dt))
    n_ticks = n_settle + int(round(dwell_s / dt))
    y = np.zeros(2 * n + 2)
    ramp_sp = integ = 0.0
    rec = np.zeros((n_ticks - n_settle, 3))
    t0 = time.perf_counter()
    for k in range(n_ticks):
        # firmware/control.c speed_pi: ramped set-point, anti-windup, clamped integral
        step = g["SPEED_RAMP"] * dt
        ramp_sp += min(max(rpm - ramp_sp, -step), step)
        e = ramp_sp - y[n] * 30.0 / math.pi
        u = g["SPEED_KP"] * e + integ
        usat = min(max(u, -1.0), 1.0)
        if usat == u or (u > 1 and e < 0) or (u < -1 and e > 0):
            integ = min(max(integ + g["SPEED_KI"] * e * dt, -1.0), 1.0)
        duty = math.copysign(math.floor(abs(usat) * S.PWM_LEVELS + 0.5) / S.PWM_LEVELS, usat)
        out = R.simulate(ch, duty, force, np.array([dt]), st, y0=y, **REF_TOL)
        y = np.concatenate([out["theta_all"][-1], out["w"][-1],
                            [out["current"][-1], out["z"][-1]]])
        if k >= n_settle:
            rec[k - n_settle] = (y[n], y[2 * n - 1], y[0] - y[n - 1])
    wall = time.perf_counter() - t0
    t = (np.arange(n_settle, n_ticks) + 1) * dt
    return S.PointSeries(t, rec[:, 1], rec[:, 0], rec[:, 2]), wall


def _ref_job(args: tuple[float, float, float, float]) -> tuple[S.PointSeries, float]:
    return reference_point(*args)


def c_point(sw: S.Sweep, sp: S.SetPoint) -> tuple[S.PointSeries, float]:
    sim = S.HostSim(sw)
    t0 = time.perf_counter()
    series = sim.run_point(sp)
    return series, time.perf_counter() - t0


def error(a: dict, truth: dict) -> dict[str, float]:
    """Severity, stick fraction and period errors against the converged solution
    (relative; absolute where the truth is below 0.1, and for the period of a
    point that does not stick)."""
    out = {}
    for k in ("severity", "stick_fraction", "period_s"):
        x, x0 = float(a[k]), float(truth[k])
        if k == "period_s" and not truth["stick_slip"]:
            continue  # the ripple of smooth sliding has no meaningful period
        out[k] = abs(x - x0) if abs(x0) < 0.1 else abs(x - x0) / abs(x0)
    return out


def main() -> int:
    sw = S.parse(SWEEP, "sweep_bench")
    jobs = os.cpu_count() or 1
    out_dir = OUT / "bench" / "sweep"
    shutil.rmtree(out_dir, ignore_errors=True)
    print(f"sweep: {sw.describe()}, {jobs} processes", file=sys.stderr)
    run = S.run_host(sw, out_dir, jobs=jobs)
    assert run.complete
    idx = {p["key"]: p for p in S.load_index(out_dir)["points"]}

    points = [sp for c in sw.chains() for sp in c]
    subset = [points[i] for i in SUBSET]
    fine = dataclasses.replace(sw, host=dataclasses.replace(sw.host, h_s=sw.host.h_s / FINE))
    ctx = mp.get_context("fork")
    print(f"reference (solve_ivp): {len(subset)} set-points x {sw.settle_s + sw.dwell_s:g} s "
          f"on {min(jobs, len(subset))} cores ...", file=sys.stderr)
    with ctx.Pool(min(jobs, len(subset))) as pool:
        refs = pool.map(_ref_job, [(sp.speed_rpm, sp.load, sw.settle_s, sw.dwell_s)
                                   for sp in subset])
    rows = []
    for sp, (ref_series, ref_wall) in zip(subset, refs):
        c_series, c_wall = c_point(sw, sp)
        fine_series, _ = c_point(fine, sp)
        m_c = S.point_metrics(c_series, sw.stick_threshold_rad_s)[0]
        m_ref = S.point_metrics(ref_series, sw.stick_threshold_rad_s)[0]
        m_fine = S.point_metrics(fine_series, sw.stick_threshold_rad_s)[0]
        stored = {k: v for k, v in idx[sp.key].items() if k in m_c}
        assert json.dumps(m_c, sort_keys=True) == json.dumps(stored, sort_keys=True), sp.key
        e_c, e_ref = error(m_c, m_fine), error(m_ref, m_fine)
        rows.append({
            "speed_rpm": sp.speed_rpm, "force_n": sp.load,
            "severity": {"c": m_c["severity"], "reference": m_ref["severity"],
                         "converged": m_fine["severity"]},
            "stick_fraction": {"c": m_c["stick_fraction"], "reference": m_ref["stick_fraction"],
                               "converged": m_fine["stick_fraction"]},
            "period_s": {"c": m_c["period_s"], "reference": m_ref["period_s"],
                         "converged": m_fine["period_s"]},
            "error_c": e_c, "error_reference": e_ref,
            "matched": max(e_c.values()) <= ACCURACY and max(e_ref.values()) <= ACCURACY,
            "c_s": c_wall, "reference_s": ref_wall, "speedup": ref_wall / c_wall,
        })
    c_per = float(np.mean([r["c_s"] for r in rows]))
    ref_per = float(np.mean([r["reference_s"] for r in rows]))
    ref_sweep_wall = ref_per * len(points) / jobs
    result = {
        "sweep": {"set_points": len(points), "simulated_s_each": sw.settle_s + sw.dwell_s,
                  "processes": jobs, "wall_s": run.wall_s,
                  "stick_slip_set_points": sum(bool(p["stick_slip"]) for p in idx.values())},
        "accuracy": {"bound": ACCURACY, "converged": f"C model at h = {fine.host.h_s:g} s",
                     "c_step_s": sw.host.h_s, "reference": {"method": "DOP853", **REF_TOL}},
        "subset": rows,
        "c_per_set_point_s": c_per, "reference_per_set_point_s": ref_per,
        "speedup_per_set_point": ref_per / c_per,
        "reference_sweep_wall_s_extrapolated": ref_sweep_wall,
        "speedup_sweep_wall": ref_sweep_wall / run.wall_s,
        "target_speedup": TARGET_SPEEDUP,
        "all_matched": all(r["matched"] for r in rows),
    }
    result["meets_target"] = bool(result["all_matched"]
                                  and result["speedup_per_set_point"] >= TARGET_SPEEDUP)

    print(f"\nsweep: {len(points)} set-points x {sw.settle_s + sw.dwell_s:g} s on {jobs} "
          f"processes: {run.wall_s:.2f} s wall "
          f"({result['sweep']['stick_slip_set_points']} with stick-slip)")
    print(f"{'RPM':>7} {'severity C / ref / conv':>26} {'stuck C / ref / conv':>24} "
          f"{'C s':>7} {'ref s':>7} {'x':>8}  matched")
    for r in rows:
        s, f = r["severity"], r["stick_fraction"]
        print(f"{r['speed_rpm']:7.2f} {s['c']:8.4f} {s['reference']:8.4f} {s['converged']:8.4f} "
              f"{f['c']:7.4f} {f['reference']:7.4f} {f['converged']:7.4f} {r['c_s']:7.4f} "
              f"{r['reference_s']:7.1f} {r['speedup']:8.0f}  {r['matched']}")
    print(f"per set-point: C {c_per * 1e3:.1f} ms, reference {ref_per:.1f} s: "
          f"{result['speedup_per_set_point']:.0f}x (target >= {TARGET_SPEEDUP:g}x); whole sweep "
          f"{result['speedup_sweep_wall']:.0f}x (reference extrapolated "
          f"{ref_sweep_wall / 60:.0f} min)")

    bench_file = bench_json.merge("sweep", result)
    print(f"accuracy matched on every subset point: {result['all_matched']}; target met: "
          f"{result['meets_target']}; wrote {bench_file} (key sweep)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
