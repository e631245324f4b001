"""Helpers of the host-package tests (a uniquely named module, so that it
never collides with another directory's conftest)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from stickslip import protocol as P
from stickslip.recorder import Recorder
from stickslip.virtual_rig import VirtualRigRun

#: the firmware's encoder timestamps: Timer1 at 2 MHz (firmware/control.c TICKS_PER_S)
TICKS_PER_S = 2e6
#: after this long without an edge the firmware's speed reads 0 (firmware/config.h ENC_STALE_MS)
ENC_STALE_S = 0.5


def dominant_frequency(t: np.ndarray, y: np.ndarray) -> float:
    """Frequency (rad/s) of the largest spectral peak of y(t), uniform t:
    Hann window, zero padding x8, Gaussian (log-parabolic) peak interpolation."""
    y = np.asarray(y, float) - np.mean(y)
    dt = float(t[1] - t[0])
    n = y.size
    nfft = 8 * int(2 ** np.ceil(np.log2(n)))
    spec = np.abs(np.fft.rfft(y * np.hanning(n), nfft))
    k = int(np.argmax(spec[1:])) + 1
    a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
    d = 0.5 * (a - c) / (a - 2 * b + c)
    return 2 * np.pi * (k + d) / (nfft * dt)


def firmware_speed(theta: np.ndarray, dt: float, cpr: int, every: int) -> np.ndarray:
    """The firmware's speed estimate (firmware/control.c estimate_speed) of an
    angle sampled every ``dt`` (the plant step), read every ``every`` samples
    (the control step): at a step that sees new counts, the counts since the
    previous such step over the time between the two steps' latest edges
    (edge times interpolated within the plant step, as the simulated board's
    encoder does, on the 2 MHz timer); at a step without, the last speed bounded
    by one count over the time since the last edge (0 after ENC_STALE_S). The
    speed is quantised: counts / ticks, hence the ripple of a measured w_rotor."""
    c = theta / (2 * np.pi) * cpr
    k = np.floor(c)
    j = np.flatnonzero(k[1:] != k[:-1]) + 1               # samples that see a new count
    boundary = np.maximum(k[j], k[j - 1])                  # the count edge crossed
    t_edge = (j - 1 + (boundary - c[j - 1]) / (c[j] - c[j - 1])) * dt
    tick = np.floor(t_edge * TICKS_PER_S).astype(np.int64)
    last = np.full(c.size, -1)
    last[j] = np.arange(j.size)
    last = np.maximum.accumulate(last)                     # the latest edge at each sample
    per_count = 2 * np.pi * TICKS_PER_S / cpr              # rad/s of one count per tick
    out = np.zeros(c.size // every, dtype=np.float32)
    w, seen = 0.0, None
    for m in range(out.size):
        s = (m + 1) * every - 1
        e = last[s]
        if seen is None:
            seen = (k[s], tick[e]) if e >= 0 else None
        elif k[s] != seen[0]:
            d = int(tick[e] - seen[1])
            if d:
                w = (k[s] - seen[0]) * per_count / d
            seen = (k[s], tick[e])
        else:
            since = int((s + 1) * dt * TICKS_PER_S) - seen[1]
            if since > ENC_STALE_S * TICKS_PER_S:
                w = 0.0
            elif since:
                w = min(max(w, -per_count / since), per_count / since)
        out[m] = w
    return out


def control_rate(run: VirtualRigRun, every: int) -> tuple[VirtualRigRun, dict[str, np.ndarray]]:
    """A plant-rate run (one sample a plant step) as the firmware sees it every
    ``every`` samples: the run at the control rate and its speed estimates
    (w_motor, w_rotor) by :func:`firmware_speed`."""
    dt = 1.0 / run.rate_hz
    pick = slice(every - 1, None, every)
    w = {"w_motor": firmware_speed(run.true["theta_motor"], dt, run.cpr_motor, every),
         "w_rotor": firmware_speed(run.true["theta_rotor1"], dt, run.cpr_rotor1, every)}
    slow = dataclasses.replace(
        run, rate_hz=run.rate_hz / every, t=run.t[pick], duty=run.duty[pick],
        servo_us=run.servo_us[pick], count_motor=run.count_motor[pick],
        count_rotor1=run.count_rotor1[pick], force_adc=run.force_adc[pick],
        force_n=run.force_n[pick], true={k: v[pick] for k, v in run.true.items()})
    return slow, w


def write_recording(path: Path, run: Any, plan: Sequence[tuple[float, float, float]],
                    speeds: dict[str, np.ndarray] | None = None,
                    firmware_order: bool = False) -> None:
    """A virtual-rig run written as `stickslip run` records it: telemetry rows,
    the plant's sensor constants as the firmware's parameters, and a
    "setpoint" event at the start of each (duration s, duty, force N) segment;
    ``speeds``: w_motor and w_rotor (else 0, as the tests that read counts only).
    ``firmware_order``: each row's counts as the firmware reads them, before
    that row's duty acts (the virtual rig's row k is after it: row k takes
    row k - 1's, the first row the rest counts 0)."""
    rows = np.zeros(run.t.size, dtype=P.TELEMETRY_DTYPE)
    rows["step"] = np.arange(rows.size) + 1
    rows["t_us"] = np.round(run.t * 1e6).astype(np.uint32)
    cm, cr = np.asarray(run.count_motor), np.asarray(run.count_rotor1)
    if firmware_order:
        cm, cr = np.concatenate([[0], cm[:-1]]), np.concatenate([[0], cr[:-1]])
    rows["count_motor"], rows["count_rotor"] = cm, cr
    rows["force"] = run.force_n
    rows["duty"] = np.round(run.duty * 32767).astype(np.int16)
    rows["servo_us"] = np.round(run.servo_us).astype(np.uint16)
    for k, v in (speeds or {}).items():
        rows[k] = v
    with Recorder(path, P.TELEMETRY_DTYPE, units={c: "-" for c in P.TELEMETRY_DTYPE.names},
                  rate_hz=run.rate_hz, params={"FORCE_GAIN": run.force_gain,
                                               "SERVO_MIN_US": 1000,
                                               "CPR_MOTOR": run.cpr_motor,
                                               "CPR_ROTOR": run.cpr_rotor1}) as rec:
        row = 0
        for dur, duty, force in plan:
            rec.append(rows[row:row])       # the event's row is the count so far
            rec.event("setpoint", board_time_s=row / run.rate_hz,
                      requested={"duty": duty, "force_n": force},
                      applied={"duty": duty, "force_n": force})
            n = int(round(dur * run.rate_hz))
            rec.append(rows[row:row + n])
            row += n
