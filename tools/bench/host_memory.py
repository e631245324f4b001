#!/usr/bin/env python3
"""Host memory over a long `stickslip run`: the CLI in its own process records a
1 kHz stream from the simulated board running flat out (10 minutes of board time
in about 3-4 minutes), its resident memory sampled against the board's clock.
Merges the key "host_memory" into out/bench.json.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from stickslip import recorder, simboard

import bench_json  # tools/bench/bench_json.py, next to this script


def rss_bytes(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except FileNotFoundError:
        return None
    return None


def measure(minutes: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        exp = Path(tmp) / "long.toml"
        exp.write_text(f"rate_hz = 1000\n[[steps]]\nduration_s = {60 * minutes}\n"
                       f"speed_rpm = 40\nforce_n = 2\n")
        out = Path(tmp) / "rec"
        samples: list[tuple[float, int]] = []
        t0 = time.monotonic()
        with simboard.SimBoard(options=["--rig", "--quiet"], calibrated=True) as sb:
            p = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "run", str(exp),
                                  "--port", sb.port, "--out", str(out), "--timeout", "2"],
                                 stderr=subprocess.DEVNULL)
            while p.poll() is None:
                rss = rss_bytes(p.pid)
                if rss is not None:
                    samples.append((sb.board_seconds(), rss))
                time.sleep(0.2)
        wall = time.monotonic() - t0
        if p.returncode != 0:
            raise SystemExit(f"stickslip run failed with exit code {p.returncode}")
        r = recorder.load(out)
        t = np.array([s[0] for s in samples]) - int(r["t_us"][0]) * 1e-6
        m = np.array([s[1] for s in samples], dtype=float)
        rows = len(r.data)
    at = {f"{k:g}_min": round(float(np.median(m[(t > 60 * k - 10) & (t <= 60 * k)])) / 1e6, 2)
          for k in (1, minutes / 2, minutes)}
    late = (t > 60) & (t <= 60 * minutes)
    slope = float(np.polyfit(t[late] / 60, m[late], 1)[0])
    return {"board_minutes": minutes, "rate_hz": 1000, "rows_recorded": rows,
            "wall_s": round(wall, 1), "rss_mb_at": at,
            "rss_slope_kb_per_min_after_1_min": round(slope / 1e3, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0, help="board minutes (default 10)")
    res = measure(ap.parse_args().minutes)
    print(f"host memory over a {res['board_minutes']:g}-minute 1 kHz run ({res['wall_s']:g} s "
          f"wall): RSS {res['rss_mb_at']} MB, slope after the first minute "
          f"{res['rss_slope_kb_per_min_after_1_min']:+g} kB/min")
    print(f"wrote {bench_json.merge('host_memory', res)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
