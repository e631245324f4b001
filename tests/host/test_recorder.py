"""Recordings: self-describing, read back exactly, and a writer killed with
SIGKILL mid-run loses at most its last flush interval."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stickslip import protocol as P
from stickslip import recorder
from stickslip.rig import TELEMETRY_UNITS


def _rows(start: int, n: int) -> np.ndarray:
    a = np.zeros(n, P.TELEMETRY_DTYPE)
    i = np.arange(start, start + n)
    a["step"] = i
    a["t_us"] = i * 1000
    a["count_motor"] = -i
    a["w_motor"] = np.float32(0.1) * i
    a["force"] = np.float32(1 / 3)
    a["duty"] = -32767
    a["flags"] = 0x1FF
    return a


def test_round_trip_is_exact_and_self_describing(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    fw = {"protocol": 1, "fw_major": 0, "fw_minor": 3, "build_id": 0xDEADBEEF}
    with recorder.Recorder(out, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1000,
                           firmware=fw, params={"SPEED_KP": 0.004},
                           schedule={"steps": [{"duration_s": 1, "speed_rpm": 55}]}) as rec:
        rec.append(_rows(0, 700))
        rec.event("setpoint", speed_rpm=55.0)
        rec.append(_rows(700, 300))
    r = recorder.load(out)
    assert r.complete and r.footer["rows"] == 1000
    assert r.data.dtype == P.TELEMETRY_DTYPE.descr or r.data.dtype.names == P.TELEMETRY_DTYPE.names
    ref = _rows(0, 1000)
    for n in P.TELEMETRY_DTYPE.names:
        assert np.array_equal(r[n], ref[n]), n  # float32 bit-exact through CSV
    assert r.units["w_motor"] == "rad/s"
    assert r.header["sample_rate_hz"] == 1000 and r.header["firmware"]["build_id"] == 0xDEADBEEF
    assert r.header["params"] == {"SPEED_KP": 0.004}
    assert r.events[0]["kind"] == "setpoint" and r.events[0]["row"] == 700


def test_refuses_a_non_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "x").write_text("")
    with pytest.raises(FileExistsError):
        recorder.Recorder(tmp_path, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1)


def test_interrupt_is_recorded(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt):
        with recorder.Recorder(tmp_path / "r", P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS,
                               rate_hz=10) as rec:
            rec.append(_rows(0, 5))
            raise KeyboardInterrupt
    r = recorder.load(tmp_path / "r")
    assert r.footer["reason"] == "interrupted" and len(r.data) == 5 and not r.complete


def test_partial_last_line_is_dropped(tmp_path: Path) -> None:
    rec = recorder.Recorder(tmp_path / "r", P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1)
    rec.append(_rows(0, 3))
    rec.flush()
    with open(tmp_path / "r" / "data.csv", "a") as f:
        f.write("3,3000,-3,0,0.3")  # a crash in the middle of a row
    r = recorder.load(tmp_path / "r")
    assert len(r.data) == 3 and r.dropped_partial_line and r.footer is None


WRITER = r"""
import sys, time
import numpy as np
from stickslip import protocol as P, recorder
from stickslip.rig import TELEMETRY_UNITS
out, flush = sys.argv[1], float(sys.argv[2])
rec = recorder.Recorder(out, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1000,
                        flush_interval_s=flush)
i = 0
while True:                      # ~1000 rows/s in 10-row chunks, like a 1 kHz stream
    a = np.zeros(10, P.TELEMETRY_DTYPE)
    a["step"] = np.arange(i, i + 10)
    rec.append(a)
    i += 10
    print(i, flush=True)         # rows handed to the recorder so far
    time.sleep(0.01)
"""


def test_sigkill_loses_at_most_the_last_flush_interval(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    flush = 0.1
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(out), str(flush)],
                         stdout=subprocess.PIPE, text=True)
    produced = [0]

    def follow() -> None:
        assert p.stdout is not None
        for line in p.stdout:
            produced[0] = int(line)

    th = threading.Thread(target=follow, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 20
        while produced[0] < 1500 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(5)
        th.join(5)
    assert p.returncode == -signal.SIGKILL and produced[0] >= 1500
    r = recorder.load(out)
    assert r.footer is None                     # the writer never closed
    steps = r["step"]
    n = len(steps)
    assert np.array_equal(steps, np.arange(n))  # complete rows, in order, nothing corrupt
    # lost: only the rows appended since the last flush, i.e. one flush interval
    # of a 1000 rows/s writer (100 rows) plus the chunk that triggered it
    header = json.loads((out / "header.json").read_text())
    assert header["flush_interval_s"] == flush
    assert produced[0] - 1000 * flush - 20 <= n <= produced[0] + 10, (n, produced[0])
