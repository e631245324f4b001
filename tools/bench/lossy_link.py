#!/usr/bin/env python3
"""`stickslip run` through a lossy link: the fault relay (stickslip.faultlink) with
bit errors both ways between the host and the simulated board paced to the wall
clock, 60 s of a 1 kHz stream per bit-error rate. Reports what the relay damaged
(commands, telemetry), what passed the CRC although damaged, what the board and
the host counted, the host's retries and how the run ended. Then a storm of
commands (no retries, the board flat out) through the same faults, to count on
many more commands how many were damaged and how many a damaged one the board
accepted. Merges the key "lossy_link" into out/bench.json.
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
from stickslip.faultlink import FaultRelay, Faults
from stickslip.rig import Rig

import bench_json  # tools/bench/bench_json.py, next to this script


def run_at(ber: float, seconds: float, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        exp = Path(tmp) / "run.toml"
        exp.write_text(f"rate_hz = 1000\n[[steps]]\nduration_s = {seconds}\nspeed_rpm = 40\n"
                       f"force_n = 2\n")
        out = Path(tmp) / "rec"
        t0 = time.monotonic()
        with simboard.SimBoard(options=["--rig", "--quiet", "--realtime"], calibrated=True) as sb:
            with FaultRelay(sb.port, down=Faults(ber=ber), up=Faults(ber=ber), seed=seed,
                            keep_lost=1_000_000) as relay:
                p = subprocess.run([sys.executable, "-m", "stickslip.cli", "run", str(exp),
                                    "--port", relay.port, "--out", str(out)],
                                   capture_output=True, text=True)
                fl = relay.stats()
                lost = relay.lost_packets("up")
            with Rig(sb.port, board_clock=sb.board_seconds) as rig:
                board = rig.status()
        wall = time.monotonic() - t0
        res: dict = {"ber": ber, "exit_code": p.returncode, "wall_s": round(wall, 1),
                     "last_error_line": (p.stderr.strip().splitlines() or [""])[-1][:300]}
        down, up = fl["down"], fl["up"]
        res["commands"] = {"sent": down["sent"]["total"], "damaged": down["lost"]["total"],
                           "damaged_but_valid": down["corrupted_valid"],
                           "board_rx_errors": board["rx_errors"],
                           "relay_bad_frames": down["bad_frames"] + down["crc_errors"]}
        res["telemetry"] = {"sent": up["sent"]["telemetry"], "lost": up["lost"]["telemetry"],
                            "damaged_but_valid": up["corrupted_valid"]}
        if out.is_dir():
            r = recorder.load(out)
            steps = r["step"].astype(np.int64)
            inside = sum(1 for q in lost if q.kind == "telemetry" and steps.size
                         and steps[0] < q.step < steps[-1])
            s = (r.footer or {}).get("summary", {})
            span = (int(steps[-1] - steps[0]) + 1) / 1000 if steps.size else 0.0
            res["recording"] = {"rows": len(r.data), "board_s": round(span, 1),
                                "reason": (r.footer or {}).get("reason"),
                                "host_counted_lost": s.get("losses", {}).get("lost"),
                                "relay_lost_inside": inside,
                                "retries": s.get("link", {}).get("retries"),
                                "keepalives_lost": s.get("keepalives_lost"),
                                "safety_trips": {k: v for k, v in
                                                 s.get("flagged_frames", {}).items()
                                                 if k in ("FW_F_TIMEOUT", "FW_F_OVERSPEED")}}
        return res


def command_storm(ber: float, n: int, seed: int) -> dict:
    """n commands, each SET_PARAM SPEED_KP to a value of its own or a PING, sent
    through the faults without retries; the board's counters after it."""
    from stickslip import protocol as P
    from stickslip.link import Link, LinkTimeout

    L = P.lib
    t0 = time.monotonic()
    answered = 0
    with simboard.SimBoard(options=["--quiet"]) as sb:
        with FaultRelay(sb.port, down=Faults(ber=ber), up=Faults(ber=ber), seed=seed) as relay:
            with Link(relay.port, timeout=0.02, retries=0) as link:
                for i in range(n):
                    payload = (P.pack("fw_param_value", id=L.FW_P_SPEED_KP, value=i * 1e-6)
                               if i % 2 else b"")
                    try:
                        link.request(L.FW_CMD_SET_PARAM if i % 2 else L.FW_CMD_PING, payload)
                        answered += 1
                    except LinkTimeout:
                        pass
            fl = relay.stats()
        with Rig(sb.port, board_clock=sb.board_seconds) as rig:
            board = rig.status()
    down = fl["down"]
    return {"ber": ber, "commands_sent": down["sent"]["total"],
            "commands_damaged": down["lost"]["total"],
            "damaged_but_valid": down["corrupted_valid"],
            "board_rx_errors": board["rx_errors"],
            "relay_bad_frames": down["bad_frames"] + down["crc_errors"],
            "answered": answered, "wall_s": round(time.monotonic() - t0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--ber", type=float, action="append", default=None)
    args = ap.parse_args()
    bers = args.ber or [1e-3, 1e-2]
    results = {"runs": [run_at(b, args.seconds, seed=7) for b in bers],
               "command_storms": [command_storm(b, 5000, seed=11) for b in bers]}
    for kind, rows in results.items():
        for res in rows:
            print(kind, res)
    print(f"wrote {bench_json.merge('lossy_link', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
