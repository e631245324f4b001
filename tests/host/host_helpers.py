"""Helpers of the host-package tests (a uniquely named module, so that it
never collides with another directory's conftest)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from stickslip import protocol as P
from stickslip.recorder import Recorder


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


def write_recording(path: Path, run: Any, plan: Sequence[tuple[float, float, float]]) -> None:
    """A virtual-rig run written as `stickslip run` records it: telemetry rows,
    the plant's sensor constants as the firmware's parameters, and a
    "setpoint" event at the start of each (duration s, duty, force N) segment."""
    rows = np.zeros(run.t.size, dtype=P.TELEMETRY_DTYPE)
    rows["step"] = np.arange(rows.size) + 1
    rows["t_us"] = np.round(run.t * 1e6).astype(np.uint32)
    rows["count_motor"], rows["count_rotor"] = run.count_motor, run.count_rotor1
    rows["force"] = run.force_n
    rows["duty"] = np.round(run.duty * 32767).astype(np.int16)
    rows["servo_us"] = np.round(run.servo_us).astype(np.uint16)
    with Recorder(path, P.TELEMETRY_DTYPE, units={c: "-" for c in P.TELEMETRY_DTYPE.names},
                  rate_hz=run.rate_hz, params={"FORCE_GAIN": run.force_gain,
                                               "SERVO_MIN_US": 1000,
                                               "CPR_MOTOR": run.cpr_motor,
                                               "CPR_ROTOR": run.cpr_rotor1}) as rec:
        row = 0
        for dur, duty, force in plan:
            rec.append(rows[row:row])       # the event's row is the count so far
            rec.event("setpoint", requested={"duty": duty, "force_n": force},
                      applied={"duty": duty, "force_n": force})
            n = int(round(dur * run.rate_hz))
            rec.append(rows[row:row + n])
            row += n
