"""``stickslip plot RECORDING_DIR``: figure of a recording made by ``stickslip run``.

Three panels: both speeds against board time (set-point changes marked), the last
few stick-slip cycles of rotor 1 with its stick phases shaded, and the rotor-1
phase plane (speed against the shaft twist between the two encoders, in rad with
the CPR parameters of the recording's header) over the steady state.

Stick is taken from the encoder counts, not from ``w_rotor``: the firmware's
edge-timing speed estimate decays like 1/t after the last edge, so it never reads
exactly 0. A sample is stuck when rotor 1 moved by at most one count in the
``STICK_WINDOW_S`` around it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error_for
from .recorder import Recording, RecordingError, load

STICK_WINDOW_S = 0.02
SETTLE_AFTER_STEP_S = 4.0
RPM = np.pi / 30


_err = error_for("plot")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="plot a recording (speeds, last cycles, phase plane)",
                       description="Plot a recording directory written by `stickslip run`: "
                                   "motor and rotor-1 speed against time, a zoom on the last "
                                   "stick-slip cycles with the stick phases shaded, and the "
                                   "rotor-1 phase plane (speed against shaft twist). Prints "
                                   "the stick-slip metrics of rotor 1 over the steady state "
                                   "(from 4 s after the last set-point change).")
    p.add_argument("recording", type=Path, help="recording directory (header.json, data.csv)")
    p.add_argument("--out", type=Path, default=None,
                   help="PNG file (default RECORDING/plot.png)")
    p.add_argument("--json", action="store_true", help="also print the metrics as JSON")


def _board_time(rec: Recording) -> np.ndarray:
    t_us = rec["t_us"].astype(np.int64)
    dt = np.diff(t_us) % (1 << 32)  # t_us wraps at 2^32
    return np.concatenate([[0], np.cumsum(dt)]) * 1e-6


def _setpoints(rec: Recording) -> list[dict[str, Any]]:
    """(board time, step dict) of each set-point change, from events.jsonl."""
    return [{"t": float(e.get("board_time_s", 0.0)), **e.get("requested", {})}
            for e in rec.events if e.get("kind") == "setpoint"]


def analyse(rec: Recording) -> dict[str, Any]:
    t = _board_time(rec)
    params = rec.header.get("params", {})
    cpr_m = float(params.get("CPR_MOTOR", 2048.0))
    cpr_r = float(params.get("CPR_ROTOR", 2048.0))
    c_m = rec["count_motor"].astype(np.int64)
    c_r = rec["count_rotor"].astype(np.int64)
    twist = 2 * np.pi * (c_m / cpr_m - c_r / cpr_r)
    rate = float(rec.header.get("sample_rate_hz") or 1000.0)
    half = max(1, int(round(0.5 * STICK_WINDOW_S * rate)))
    ahead = np.concatenate([c_r[half:], np.repeat(c_r[-1:], half)])
    behind = np.concatenate([np.repeat(c_r[:1], half), c_r[:-half]])
    stuck = np.abs(ahead - behind) <= 1
    sps = _setpoints(rec)
    last = sps[-1] if sps else {}
    t_start = (last["t"] + SETTLE_AFTER_STEP_S) if sps else 0.5 * t[-1]
    if t_start >= t[-1] - 1.0:  # short recording: its second half
        t_start = 0.5 * (last.get("t", 0.0) + t[-1]) if sps else 0.5 * t[-1]
    w_r = rec["w_rotor"].astype(np.float64)
    lc = metrics.limit_cycle(t, w_r, t_start=t_start, fraction=0.0)
    steady = t >= t_start
    return {
        "t": t, "twist": twist, "stuck": stuck, "steady": steady, "t_start": t_start,
        "setpoints": sps, "last": last, "lc": lc,
        "metrics": {
            "setpoint": last and {k: v for k, v in last.items() if k != "t"},
            "steady_from_s": t_start,
            "rotor_mean_speed_rad_s": lc.w_mean,
            "motor_mean_speed_rad_s": float(rec["w_motor"][steady].mean()) if steady.any()
            else float("nan"),
            "severity": lc.severity,
            "stick_fraction": float(stuck[steady].mean()) if steady.any() else float("nan"),
            "period_s": lc.period,
            "period_crossings_s": lc.period_crossings,
            "n_cycles": lc.n_cycles,
            "frames_lost": rec.frames_lost,
            "twist_range_rad": [float(twist[steady].min()), float(twist[steady].max())]
            if steady.any() else [float("nan")] * 2,
        },
    }


def _describe(sp: dict[str, Any]) -> str:
    if not sp:
        return "no set-point events"
    drive = f"{sp['speed_rpm']:g} RPM" if sp.get("speed_rpm") is not None else \
        f"duty {sp.get('duty', float('nan')):g}"
    return f"{drive}, brake {sp.get('force_n', float('nan')):g} N"


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True in mask."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def plot(rec: Recording, a: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, w_m, w_r = a["t"], rec["w_motor"], rec["w_rotor"]
    m = a["metrics"]
    fig, (ax1, ax3, ax2) = plt.subplots(1, 3, figsize=(16, 4.8),
                                        gridspec_kw={"width_ratios": [2, 1.3, 1]})
    ax1.plot(t, w_m, lw=0.7, color="C0", label="motor (encoder 1)")
    ax1.plot(t, w_r, lw=0.5, color="C3", label="rotor 1, braked (encoder 2)")
    for sp in a["setpoints"]:
        ax1.axvline(sp["t"], color="0.4", lw=0.8, ls="--")
        ax1.annotate(_describe(sp), (sp["t"], 1.0), xycoords=("data", "axes fraction"),
                     xytext=(3, -12), textcoords="offset points", fontsize=8, color="0.3")
    ax1.axvspan(a["t_start"], t[-1], color="0.9", zorder=0, label="steady state (metrics)")
    ax1.set_xlabel("board time [s]")
    ax1.set_ylabel("speed [rad/s]")
    ax1.set_title(f"{_describe(a['last'])}: severity {m['severity']:.2f}, "
                  f"stuck {100 * m['stick_fraction']:.0f} %, period {m['period_s']:.3g} s")
    ax1.legend(loc="lower right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_xlim(t[0], t[-1])

    period = m["period_s"]
    t_zoom = max(t[-1] - (5 * period if np.isfinite(period) else 0.1 * t[-1]), a["t_start"])
    z = t >= t_zoom
    ax3.plot(t[z], w_m[z], lw=1.0, color="C0", label="motor")
    ax3.plot(t[z], w_r[z], lw=1.0, color="C3", label="rotor 1")
    tz = t[z]
    for i, j in _spans(a["stuck"][z]):
        ax3.axvspan(tz[i], tz[j], color="C1", alpha=0.25, lw=0,
                    label="rotor 1 stuck" if i == _spans(a["stuck"][z])[0][0] else None)
    ax3.set_xlabel("board time [s]")
    ax3.set_ylabel("speed [rad/s]")
    ax3.set_title(f"last cycles (period {period:.3g} s)")
    ax3.legend(loc="upper right", fontsize=8)
    ax3.grid(alpha=0.3)
    ax3.set_xlim(tz[0], tz[-1])

    s = a["steady"]
    ax2.plot(a["twist"][s], w_r[s], lw=0.5, color="C3")
    stuck_s = s & a["stuck"]
    ax2.plot(a["twist"][stuck_s], w_r[stuck_s], ".", ms=1.5, color="C1", label="stuck")
    ax2.set_xlabel("shaft twist, motor - rotor 1 [rad]")
    ax2.set_ylabel("rotor-1 speed [rad/s]")
    ax2.set_title("rotor-1 phase plane (steady state)")
    ax2.legend(loc="upper left", fontsize=8, markerscale=6)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def command(args: argparse.Namespace) -> int:
    d: Path = args.recording
    if not d.is_dir():
        _err(f"{d}: no such recording directory")
        return EXIT_USAGE
    if not (d / "header.json").is_file() or not (d / "data.csv").is_file():
        _err(f"{d}: not a recording (needs header.json and data.csv, from `stickslip run`)")
        return EXIT_USAGE
    try:
        rec = load(d)
    except RecordingError as e:          # it names the file, row and column
        _err(str(e))
        return EXIT_USAGE
    except (ValueError, KeyError) as e:
        _err(f"{d}: unreadable recording: {e}")
        return EXIT_USAGE
    if len(rec.data) < 10:
        _err(f"{d}: only {len(rec.data)} rows, nothing to plot")
        return EXIT_USAGE
    out = args.out or d / "plot.png"
    a = analyse(rec)
    try:
        plot(rec, a, out)
    except OSError as e:
        _err(f"cannot write {out}: {e}")
        return EXIT_FAIL
    m = a["metrics"]
    print(f"set-point          {_describe(a['last'])}")
    for k in ("steady_from_s", "rotor_mean_speed_rad_s", "motor_mean_speed_rad_s",
              "severity", "stick_fraction", "period_s"):
        print(f"{k:22} {m[k]:.4g}")
    print(f"{'n_cycles':22} {m['n_cycles']}")
    print(f"{'frames_lost':22} {m['frames_lost']}")
    if args.json:
        print(json.dumps(m))
    print(f"wrote {out}")
    return EXIT_OK
