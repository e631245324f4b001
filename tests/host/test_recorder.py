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
    a["t_us"] = a["step"] * 1000  # board time: 1 ms a frame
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


# ---- what the reader refuses ----------------------------------------------------------------


def _good(path: Path, n: int = 6, start: int = 1) -> Path:
    with recorder.Recorder(path, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1000,
                           params={"CPR_MOTOR": 2048.0}) as rec:
        rec.event("setpoint", board_time_s=0.0, requested={"duty": 0.1, "force_n": 1.0})
        rec.append(_rows(start, n))
    return path


def _edit_json(name: str, change):
    def edit(d: Path) -> None:
        doc = json.loads((d / name).read_text())
        change(doc)
        (d / name).write_text(json.dumps(doc))
    return edit


def _column(i: int, **kv):
    return _edit_json("header.json", lambda h: h["columns"][i].update(kv))


def _cell(row: int, column: str, value: str):
    """data.csv with one cell replaced (row: 1-based data row)."""
    def edit(d: Path) -> None:
        lines = (d / "data.csv").read_text().splitlines()
        j = lines[0].split(",").index(column)
        cells = lines[row].split(",")
        cells[j] = value
        lines[row] = ",".join(cells)
        (d / "data.csv").write_text("\n".join(lines) + "\n")
    return edit


def _lines(change):
    def edit(d: Path) -> None:
        lines = (d / "data.csv").read_text().splitlines()
        (d / "data.csv").write_text("\n".join(change(lines)) + "\n")
    return edit


def _write(name: str, text: str):
    return lambda d: (d / name).write_text(text)


# what is changed -> (the edit, the words of the message)
BAD_RECORDINGS = {
    "header not an object": (_write("header.json", "[1, 2]\n"),
                             ["header.json: a JSON object expected, got a list"]),
    "header not JSON": (_write("header.json", "{\"format\": \n"),
                        ["header.json: not valid JSON"]),
    "columns missing": (_edit_json("header.json", lambda h: h.pop("columns")),
                        ["header.json: columns = None: allowed a non-empty list"]),
    "unit not a string": (_column(2, unit=5),
                          ["columns[2].unit = 5: allowed a non-empty string"]),
    "unknown dtype": (_column(0, dtype="xyz"),
                      ["columns[0].dtype = 'xyz' (step): allowed a numpy number type"]),
    "non-numeric dtype": (_column(4, dtype="<U8"), ["columns[4].dtype = '<U8' (w_motor)"]),
    "64-bit integers": (_column(0, dtype="<i8"), ["columns[0].dtype = '<i8'", "32 bits"]),
    "t_us as a float": (_column(1, dtype="<f8"),
                        ["columns[1].dtype = '<f8' (t_us): allowed '<u4', the dtype of "
                         "fw_telemetry.t_us"]),
    "t_us as 16 bits": (_column(1, dtype="u2"), ["columns[1].dtype = '<u2' (t_us): allowed "
                                                 "'<u4'"]),
    "negative rate": (_edit_json("header.json", lambda h: h.update(sample_rate_hz=-5)),
                      ["sample_rate_hz = -5: allowed a finite number > 0"]),
    "rate a string": (_edit_json("header.json", lambda h: h.update(sample_rate_hz="fast")),
                      ["sample_rate_hz = 'fast'"]),
    "param a string": (_edit_json("header.json", lambda h: h["params"].update(CPR_MOTOR="2k")),
                       ["params.CPR_MOTOR = '2k': allowed a finite number"]),
    "param out of the board's range": (
        _edit_json("header.json", lambda h: h["params"].update(CPR_MOTOR=0)),
        ["params.CPR_MOTOR = 0: allowed 4 .. 65535 counts/rev (the board's range)"]),
    "text in a number column": (_cell(3, "w_motor", "abc"),
                                ["data.csv data row 3 (line 4), column 'w_motor': 'abc': not a "
                                 "number"]),
    "a fraction in an integer column": (_cell(2, "count_motor", "1.5"),
                                        ["data row 2 (line 3), column 'count_motor': '1.5': "
                                         "allowed an integer -2147483648..2147483647"]),
    "negative t_us": (_cell(1, "t_us", "-5"),
                      ["data row 1 (line 2), column 't_us': '-5': allowed an integer "
                       "0..4294967295"]),
    "duty beyond int16": (_cell(4, "duty", "40000"), ["column 'duty': '40000'", "..32767"]),
    "NaN": (_cell(5, "w_rotor", "nan"),
            ["data row 5 (line 6), column 'w_rotor': 'nan': not a finite number"]),
    "inf": (_cell(2, "force", "inf"), ["column 'force': 'inf': not a finite number"]),
    "float32 overflow": (_cell(2, "force", "1e39"), ["column 'force': '1e39': allowed |value|"]),
    "duplicated row": (_lines(lambda ls: ls[:3] + ls[2:3] + ls[3:]),
                       ["data row 3 (line 4), column 'step': '2': the same as the row before "
                        "(a duplicated row); allowed strictly increasing, modulo 2^32"]),
    "rows out of order": (_lines(lambda ls: [ls[0], ls[1], ls[3], ls[2], *ls[4:]]),
                          ["data row 3 (line 4), column 'step': '2': less than the row before "
                           "(3"]),
    "t_us backwards": (_cell(4, "t_us", "1000"),
                       ["data row 4 (line 5), column 't_us': '1000': less than the row before"]),
    "t_us repeated": (_cell(4, "t_us", "3000"), ["column 't_us': '3000': the same as the row"]),
    "a short row": (_lines(lambda ls: ls[:4] + ["4,4000,-4"] + ls[5:]),
                    ["data row 4 (line 5): 3 fields, the header has 10"]),
    "a blank row": (_lines(lambda ls: ls[:4] + [""] + ls[4:]), ["data row 4 (line 5): 1 fields"]),
    "a bad event": (_write("events.jsonl", '{"kind": "setpoint", "row": 0}\n{"kind": \n'),
                    ["events.jsonl: line 2: not valid JSON"]),
    "an event after the data": (_write("events.jsonl", '{"kind": "stop", "row": 9}\n'),
                                ["events.jsonl: line 1: row = 9: allowed an integer 0..6"]),
    "footer of another length": (_edit_json("footer.json", lambda f: f.update(rows=999)),
                                 ["footer.json: rows = 999: data.csv has 6 data rows"]),
    "data.csv a directory": (lambda d: ((d / "data.csv").unlink(), (d / "data.csv").mkdir()),
                             ["data.csv: not a regular file (a directory)"]),
}


@pytest.mark.parametrize("case", list(BAD_RECORDINGS))
def test_the_reader_refuses_bad_recordings_naming_file_row_and_column(
        case: str, tmp_path: Path) -> None:
    edit, words = BAD_RECORDINGS[case]
    d = _good(tmp_path / "r")
    recorder.load(d)                       # good before the edit
    edit(d)
    with pytest.raises(recorder.RecordingError) as e:
        recorder.load(d)
    assert isinstance(e.value, ValueError) and str(d) in str(e.value)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_counters_that_wrap_and_gaps_are_legal_and_the_gaps_are_counted(tmp_path: Path) -> None:
    a = _rows(0, 8)
    a["step"] = (np.array([1, 2, 3, 5, 6, 9, 10, 11], dtype=np.int64) + 2**32 - 4) % 2**32
    a["t_us"] = (np.arange(8, dtype=np.int64) * 1000 + 2**32 - 2500) % 2**32  # wraps at row 3
    with recorder.Recorder(tmp_path / "r", P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS,
                           rate_hz=1000) as rec:
        rec.append(a)
    r = recorder.load(tmp_path / "r")
    assert np.array_equal(r["step"], a["step"]) and np.array_equal(r["t_us"], a["t_us"])
    assert r.frames_lost == 3                        # 4, 7 and 8
    assert recorder.load(_good(tmp_path / "g")).frames_lost == 0


def _oscillating(path: Path, n: int = 3000) -> Path:
    """A recording the analyses accept: rotor 1 oscillating at 4 Hz."""
    a = _rows(1, n)
    a["w_rotor"] = (5 + 3 * np.sin(2 * np.pi * 4 * np.arange(n) / 1000)).astype(np.float32)
    a["w_motor"] = np.float32(5.0)
    a["count_rotor"] = np.arange(n) * 2
    with recorder.Recorder(path, P.TELEMETRY_DTYPE, units=TELEMETRY_UNITS, rate_hz=1000,
                           params={"CPR_MOTOR": 2048.0, "CPR_ROTOR": 2048.0}) as rec:
        rec.event("setpoint", board_time_s=0.0, requested={"duty": 0.3, "force_n": 5.0},
                  applied={"duty": 0.3, "force_n": 5.0})
        rec.append(a)
    return path


def test_every_cli_that_reads_recordings_prints_the_error_and_exits_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stickslip import cli

    good = _oscillating(tmp_path / "good")
    bad = _oscillating(tmp_path / "bad")
    _cell(1500, "w_rotor", "nan")(bad)
    words = f"{bad / 'data.csv'} data row 1500 (line 1501), column 'w_rotor': 'nan'"
    out = tmp_path / "out"
    for argv in (["plot", str(bad), "--out", str(out / "p.png")],
                 ["analyze", str(bad), "--out", str(out)],
                 ["estimate", str(bad), "--out", str(out)],
                 ["diagnose", str(good), str(bad), "--out", str(out)]):
        capsys.readouterr()
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err, (argv, err)
    assert not out.exists()
