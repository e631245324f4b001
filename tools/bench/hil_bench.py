#!/usr/bin/env python3
"""HIL benchmark: the HIL image on the simulated board (cycle-exact ATmega328P).

For each model and step rate: cycles per model step as the board measures them
(Timer1 around ss_model_step, sampled in every telemetry frame; the status
worst case covers every step), CPU load, overruns, telemetry frames lost, and
the link bandwidth the telemetry uses. The rig model also runs 10 simulated
minutes at 1 kHz. Merges the key "hil" into out/bench.json.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from stickslip import experiment as X
from stickslip import hil as H
from stickslip import protocol as P
from stickslip import simboard
from stickslip.rig import FirmwareError, Rig

import bench_json  # tools/bench/bench_json.py, next to this script

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "out"
ELF = OUT / "firmware" / "hil.elf"
F_CPU = 16_000_000
LINK_BYTES_PER_S = P.BAUD / 10          # 8N1
STREAM_HZ = 250

# (name, model, step rate, n_dof, steps of the schedule); stick-slip set-points
RIG_STEPS = [{"duration_s": 0.3, "duty": 0.3, "force_n": 0.5},
             {"duty": 0.3, "force_n": 10.0}]
DS2_STEPS = [{"duration_s": 1.0, "speed_rpm": 60.0, "force_n": 60e3},
             {"speed_rpm": 40.0, "force_n": 120e3}]


def cases(long_s: float, short_s: float) -> list[tuple[str, str, int, int | None, list[dict]]]:
    def sched(steps: list[dict], total: float) -> list[dict]:
        head = sum(s.get("duration_s", 0.0) for s in steps[:-1])
        return steps[:-1] + [dict(steps[-1], duration_s=total - head)]
    out = [("rig 1 kHz, 10 min", "rig", 1000, None, sched(RIG_STEPS, long_s)),
           ("rig 2 kHz", "rig", 2000, None, sched(RIG_STEPS, short_s)),
           ("ds2 1 kHz", "ds2", 1000, None, sched(DS2_STEPS, short_s))]
    for n in range(2, 65):
        out.append((f"dsn N={n} 250 Hz", "dsn", 250, n, sched(DS2_STEPS, short_s / 2)))
    return out


def wire_bytes(payload_len: int) -> int:
    """Bytes on the wire of one frame: COBS of id, seq, payload, CRC-16, plus
    the delimiters before and after it (COBS adds one byte per 254)."""
    raw = 2 + payload_len + 2
    return raw + 1 + raw // 254 + 2


def measure(name: str, model: str, rate: int, n_dof: int | None, steps: list[dict]) -> dict:
    hil = {"model": model, "step_rate_hz": rate, "one_step_checks": 0}
    if n_dof is not None:
        hil["n_dof"] = n_dof
    exp = X.parse({"rate_hz": STREAM_HZ, "mode": "hil", "hil": hil, "steps": steps}, name)
    t0 = time.monotonic()
    with simboard.SimBoard(ELF, options=["--quiet"]) as sb:
        with Rig(sb.port, timeout=2.0) as rig:
            run = H.run_scenario(rig, exp, n_pings=5)
    wall = time.monotonic() - t0
    fr = run.frames
    budget = F_CPU / rate
    cyc = fr["step_cycles"].astype(np.float64)
    n_steps = int(run.status_after["steps"] - run.status_before["steps"])
    frame_b = wire_bytes(P.sizeof("fw_hil_telemetry"))
    return {
        "case": name, "model": model, "step_rate_hz": rate, "n_dof": int(run.config["n_dof"]),
        "simulated_s": n_steps / rate, "steps": n_steps, "wall_s": round(wall, 1),
        "cycles_mean": float(cyc.mean()), "cycles_worst_sampled": int(cyc.max()),
        "cycles_worst_all_steps": int(run.status_after["worst_step_cycles"]),
        "cycle_budget": budget,
        "cpu_load_mean": float(cyc.mean() / budget),
        "cpu_load_worst": float(run.status_after["worst_step_cycles"] / budget),
        "overruns": int(run.status_after["overruns"] - run.status_before["overruns"]),
        "frames": int(len(fr)), "frames_lost": int(run.losses["lost"]),
        "telemetry_hz": STREAM_HZ, "telemetry_frame_bytes": frame_b,
        "telemetry_bytes_per_s": frame_b * STREAM_HZ,
        "telemetry_link_share": frame_b * STREAM_HZ / LINK_BYTES_PER_S,
    }


def board_max_dof() -> int:
    """The largest n_dof the HIL image accepts (its NACK's upper bound)."""
    with simboard.SimBoard(ELF, options=["--quiet"]) as sb:
        with Rig(sb.port, timeout=2.0) as rig:
            try:
                H.HilBoard(rig).configure("dsn", 250, 255)
            except FirmwareError as e:  # the NACK carries the allowed range
                return int(e.hi)
    raise SystemExit("bench: the board accepted n_dof = 255")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long-s", type=float, default=600.0,
                    help="simulated seconds of the rig at 1 kHz (default 600)")
    ap.add_argument("--short-s", type=float, default=60.0,
                    help="simulated seconds of the other cases (default 60)")
    args = ap.parse_args()
    if not ELF.exists():
        raise SystemExit(f"bench: {ELF} missing (make firmware)")
    n_max = board_max_dof()
    rows = []
    for c in cases(args.long_s, args.short_s):
        if c[1] == "dsn" and c[3] > n_max:
            continue
        r = measure(*c)
        rows.append(r)
        print(f"{r['case']:18} {r['simulated_s']:6.0f} s sim {r['wall_s']:6.1f} s wall  cycles "
              f"mean {r['cycles_mean']:6.0f} worst {r['cycles_worst_all_steps']:6d} of "
              f"{r['cycle_budget']:6.0f} ({100 * r['cpu_load_worst']:3.0f} %)  overruns "
              f"{r['overruns']:5d}  lost {r['frames_lost']}  telemetry "
              f"{r['telemetry_bytes_per_s'] / 1000:.1f} kB/s "
              f"({100 * r['telemetry_link_share']:.0f} % of the link)", flush=True)

    def ok(r: dict) -> bool:
        return r["overruns"] == 0 and r["frames_lost"] == 0

    rig1k = rows[0]
    dsn_ok = [r["n_dof"] for r in rows if r["model"] == "dsn" and ok(r)]
    summary = {
        "rig_1khz_simulated_s": rig1k["simulated_s"], "rig_1khz_overruns": rig1k["overruns"],
        "rig_1khz_target_met": ok(rig1k) and rig1k["simulated_s"] >= 600.0,
        "rig_2khz_overruns": rows[1]["overruns"], "rig_2khz_goal_met": ok(rows[1]),
        "dsn_largest_n_at_250hz": max(dsn_ok) if dsn_ok else None,
        "dsn_largest_n_the_image_holds": n_max,
        "dsn_n_limited_by": "RAM (HIL_MAX_DOF, stack margin)" if dsn_ok and max(dsn_ok) == n_max
                            else "cycles",
    }
    for k, v in summary.items():
        print(f"  {k}: {v}")
    bench_file = bench_json.merge("hil", {
        "measured_in": "simboard (simavr, ATmega328P at 16 MHz), flat out",
        "elf": str(ELF.relative_to(ROOT)), "cases": rows, "summary": summary})
    print(f"wrote {bench_file.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
