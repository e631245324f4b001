#!/usr/bin/env python3
"""Build and run the sim_c benchmarks; print a table and write out/bench.json.

Native: steps per second on one core (float and double builds).
AVR: cycles per step, mean and worst, counted by Timer1 on the ATmega328P under
simavr (cycle-exact), and the real-time step rate that leaves half the CPU free.

Other benchmark sections (HIL, sweeps, diagnosis) may be merged into the same
JSON by their own scripts: this one only replaces its "sim_c" key.
"""
from __future__ import annotations

import argparse
import configparser
import platform
import re
import subprocess
import sys
from pathlib import Path

import bench_json  # tools/bench/bench_json.py, next to this script

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "out"
BUILD = OUT / "bench"
SIM_C = sorted(str(p) for p in (ROOT / "sim_c").glob("*.c"))
F_CPU = 16_000_000
TARGET_CYCLES = 4000  # rig model, worst case: 2 kHz at 50 % CPU
TARGET_NATIVE = 20e6  # steps/s

CASE = re.compile(r"^case (\S+) (\S+) (\S+)(.*)$")


def run(cmd: list[str], timeout: float) -> str:
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        sys.stderr.write(res.stdout + res.stderr)
        raise SystemExit(f"bench: command failed ({res.returncode}): {' '.join(cmd)}")
    return res.stdout


def parse(text: str) -> dict[tuple[str, str, str], dict[str, float]]:
    cases = {}
    for line in text.splitlines():
        m = CASE.match(line.strip().rstrip("."))
        if not m:
            continue
        fields = dict(kv.split("=", 1) for kv in m.group(4).split())
        cases[m.groups()[:3]] = {k: float(v) for k, v in fields.items()}
    return cases


def native(double: bool) -> dict:
    exe = BUILD / ("native_bench_double" if double else "native_bench_float")
    cmd = ["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{ROOT/'sim_c'}",
           f"-I{ROOT/'tools/bench'}", str(ROOT / "tools/bench/native_bench.c"), *SIM_C,
           "-lm", "-o", str(exe)]
    if double:
        cmd.insert(1, "-DSS_REAL_DOUBLE=1")
    run(cmd, 120)
    return parse(run([str(exe)], 600))


def avr_flags() -> list[str]:
    """The AVR code-generation flags of platformio.ini's [avr] section."""
    ini = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=(";",))
    ini.read(ROOT / "platformio.ini")
    return ini["avr"]["build_flags"].split()


def avr() -> tuple[dict, dict]:
    elf = BUILD / "avr_bench.elf"
    run(["avr-gcc", *avr_flags(), "-std=c99", "-Wall",
         "-Wextra", "-Werror", "-ffunction-sections", "-fdata-sections", "-Wl,--gc-sections",
         f"-I{ROOT/'sim_c'}", f"-I{ROOT/'tools/bench'}", str(ROOT / "tools/bench/avr_bench.c"),
         *SIM_C, "-lm", "-o", str(elf)], 120)
    size = run(["avr-size", str(elf)], 30).splitlines()[-1].split()
    runner = OUT / "bin" / "simavr_run"
    if not runner.exists():
        run(["make", "-C", str(ROOT), "simavr-run"], 120)
    out = run([str(runner), "--quiet", str(elf)], 1200)
    return parse(out), {"text": int(size[0]), "data": int(size[1]), "bss": int(size[2])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-avr", action="store_true", help="native numbers only")
    args = ap.parse_args()
    BUILD.mkdir(parents=True, exist_ok=True)

    nat_f, nat_d = native(False), native(True)
    av, size = ({}, {}) if args.skip_avr else avr()

    rows = []
    for key, nf in nat_f.items():
        model, integ, law = key
        a = av.get(key, {})
        row = {
            "model": model, "integrator": integ, "friction": law,
            "h_s": nf.get("h_us", 0) * 1e-6,
            "native_float_steps_per_s": nf.get("steps_per_s"),
            "native_double_steps_per_s": nat_d.get(key, {}).get("steps_per_s"),
        }
        if a and "mean" in a:
            worst = a["worst"]
            row.update({
                "avr_cycles_mean": a["mean"], "avr_cycles_worst": worst,
                "avr_steps_measured": a["steps"],
                "avr_max_rate_hz_at_50pct_cpu": 0.5 * F_CPU / worst,
            })
        rows.append(row)

    print(f"{'model':6} {'integ':6} {'friction':14} {'h [us]':>7} {'native f [M/s]':>14} "
          f"{'native d [M/s]':>14} {'AVR mean':>9} {'AVR worst':>9} {'Hz @50%':>8}")
    for r in rows:
        print(f"{r['model']:6} {r['integrator']:6} {r['friction']:14} {r['h_s']*1e6:7.0f} "
              f"{(r['native_float_steps_per_s'] or 0)/1e6:14.1f} "
              f"{(r['native_double_steps_per_s'] or 0)/1e6:14.1f} "
              f"{r.get('avr_cycles_mean', float('nan')):9.0f} "
              f"{r.get('avr_cycles_worst', float('nan')):9.0f} "
              f"{r.get('avr_max_rate_hz_at_50pct_cpu', float('nan')):8.0f}")

    rig = next((r for r in rows if (r["model"], r["integrator"], r["friction"]) ==
                ("rig", "euler", "stribeck")), None)
    summary = {}
    if rig:
        summary = {
            "rig_euler_stribeck_avr_worst_cycles": rig.get("avr_cycles_worst"),
            "target_avr_worst_cycles": TARGET_CYCLES,
            "avr_target_met": (rig.get("avr_cycles_worst") or 1e9) <= TARGET_CYCLES,
            "rig_euler_stribeck_native_steps_per_s": rig["native_float_steps_per_s"],
            "target_native_steps_per_s": TARGET_NATIVE,
            "native_target_met": rig["native_float_steps_per_s"] >= TARGET_NATIVE,
        }
        print("\nrig model (motor electrics + 3 inertias + Stribeck brake + stick switch), Euler:")
        for k, v in summary.items():
            print(f"  {k}: {v}")

    bench_file = bench_json.merge("sim_c", {
        "host": {"machine": platform.machine(), "processor": platform.processor(),
                 "python": platform.python_version()},
        "avr": {"mcu": "atmega328p", "f_cpu_hz": F_CPU, "measured_in": "simavr, Timer1 at clk/1",
                "bench_elf_size": size},
        "cases": rows,
        "summary": summary,
    })
    print(f"\nwrote {bench_file.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
