"""Self-describing, crash-safe recordings of board telemetry.

A recording is a directory::

    header.json    written once, before any data (atomic rename, fsync): format,
                   columns with dtypes and units, sample rate, firmware version and
                   build id, the board's parameters, the set-point schedule, the
                   flush interval, free-form metadata
    data.csv       one header row of column names, then one row per frame;
                   appended and flushed + fsync'ed at least every flush interval
    events.jsonl   one JSON object per line (set-point changes, notes), flushed
                   with data.csv
    footer.json    written by close(): rows, reason ("completed", "interrupted",
                   "error: ..."), summary (lost frames...). Missing after a crash.

A crash, SIGKILL or Ctrl-C loses at most the rows of the last flush interval:
everything flushed is complete lines on disk. The reader drops a trailing
partial line. Floats are written with 9 significant digits, so float32 values
read back bit-exact.

The reader (:func:`load`) checks what it reads and refuses anything else with
a :class:`RecordingError` naming the file, and for data.csv the data row
(1-based, after the column-name row; its line in the file is one more) and the
column: the header's fields and types; numeric column dtypes only, and for
recordings of the board's telemetry (every column a field of fw_telemetry or
fw_hil_telemetry) the protocol's own dtype; every value a finite number, an
integer within its dtype's range in integer columns; ``step`` and ``t_us``
strictly increasing modulo 2^32 (they are uint32 counters and wrap: t_us every
71.6 minutes); the rules are :mod:`stickslip.recording_checks`. Gaps in
``step`` are frames lost, counted (:attr:`Recording.frames_lost`), not refused.
"""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import docfile
from .recording_checks import Column, RecordingError, check_header, check_values, locate
from .stream_counts import step_losses

FORMAT = "stickslip-recording"
FORMAT_VERSION = 1
#: header.json and footer.json are written by us: a few kB plus the schedule
JSON_MAX_BYTES = 16 << 20


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, default=_json_default)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class Recorder:
    """Writer of one recording directory (must not exist yet, or be empty).

    ``dtype`` is a numpy structured dtype (e.g. ``protocol.TELEMETRY_DTYPE``);
    :meth:`append` takes arrays of it. Use as a context manager: leaving the
    block closes it with reason "completed", "interrupted" (KeyboardInterrupt)
    or "error: ...".
    """

    def __init__(self, path: str | os.PathLike, dtype: np.dtype, *, units: dict[str, str],
                 rate_hz: float, firmware: dict[str, Any] | None = None,
                 params: dict[str, float] | None = None, schedule: Any = None,
                 meta: dict[str, Any] | None = None, flush_interval_s: float = 0.2) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        if any(self.path.iterdir()):
            raise FileExistsError(f"recording directory {self.path} is not empty")
        self.dtype = np.dtype(dtype)
        names = list(self.dtype.names or ())
        missing = [n for n in names if n not in units]
        if missing:
            raise ValueError(f"no unit given for column(s) {missing}")
        self.flush_interval_s = float(flush_interval_s)
        self.rows = 0
        self.header = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "columns": [{"name": n, "dtype": self.dtype[n].str, "unit": units[n]} for n in names],
            "sample_rate_hz": rate_hz,
            "firmware": firmware or {},
            "params": params or {},
            "schedule": schedule,
            "flush_interval_s": self.flush_interval_s,
            "meta": meta or {},
        }
        _write_json_atomic(self.path / "header.json", self.header)
        self._fmt = ["%d" if self.dtype[n].kind in "iub" else "%.9g" for n in names]
        self._data = open(self.path / "data.csv", "w", newline="\n")
        self._data.write(",".join(names) + "\n")
        self._events = open(self.path / "events.jsonl", "w")
        self._pending: list[str] = []
        self._pending_events: list[str] = []
        self._last_flush = time.monotonic()
        self._closed = False
        self.flush()
        _fsync_dir(self.path)

    def append(self, rows: np.ndarray) -> None:
        """Queue rows (flushed to disk at the latest one flush interval later)."""
        if self._closed:
            raise ValueError("recorder closed")
        rows = np.asarray(rows)
        if rows.dtype != self.dtype:
            rows = rows.astype(self.dtype)
        if len(rows):
            buf = io.StringIO()
            np.savetxt(buf, rows, fmt=self._fmt, delimiter=",")
            self._pending.append(buf.getvalue())
            self.rows += len(rows)
        self._maybe_flush()

    def event(self, kind: str, **data: Any) -> None:
        """A time-stamped event line (host UTC time and monotonic clock)."""
        rec = {"t_host": time.time(), "row": self.rows, "kind": kind, **data}
        self._pending_events.append(json.dumps(rec, default=_json_default) + "\n")
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write everything queued and fsync both files."""
        if self._pending:
            self._data.write("".join(self._pending))
            self._pending.clear()
        if self._pending_events:
            self._events.write("".join(self._pending_events))
            self._pending_events.clear()
        for f in (self._data, self._events):
            f.flush()
            os.fsync(f.fileno())
        self._last_flush = time.monotonic()

    def close(self, reason: str = "completed", summary: dict[str, Any] | None = None) -> None:
        if self._closed:
            return
        self.flush()
        self._data.close()
        self._events.close()
        self._closed = True
        _write_json_atomic(self.path / "footer.json",
                           {"rows": self.rows, "reason": reason, "summary": summary or {},
                            "closed_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, et: Any, ev: Any, tb: Any) -> None:
        if et is None:
            self.close("completed")
        elif issubclass(et, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close(f"error: {et.__name__}: {ev}")


@dataclass
class Recording:
    path: Path
    header: dict[str, Any]
    data: np.ndarray                       #: structured array, the header's dtypes
    events: list[dict[str, Any]] = field(default_factory=list)
    footer: dict[str, Any] | None = None   #: None: the writer did not close (crash)
    dropped_partial_line: bool = False

    @property
    def complete(self) -> bool:
        return self.footer is not None and self.footer.get("reason") == "completed"

    @property
    def units(self) -> dict[str, str]:
        return {c["name"]: c["unit"] for c in self.header["columns"]}

    @property
    def frames_lost(self) -> int:
        """Frames missing by the gaps of the step counter (0 without one)."""
        if "step" not in (self.data.dtype.names or ()):
            return 0
        return step_losses(self.data["step"])["step_lost"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {n: self.data[n] for n in self.data.dtype.names}


def _json(path: Path, max_bytes: int | None = JSON_MAX_BYTES) -> Any:
    try:
        return docfile.read(path, "json", max_bytes).data
    except docfile.DocumentError as e:
        raise RecordingError(path, e.problem) from None


def _header(path: Path) -> tuple[dict[str, Any], list[Column]]:
    header = _json(path)
    if not isinstance(header, dict):
        raise RecordingError(path, f"a JSON object expected, got a {type(header).__name__}")
    if header.get("format") != FORMAT:
        raise RecordingError(path, f"not a {FORMAT} (format {docfile.show(header.get('format'))})")
    if header.get("format_version") != FORMAT_VERSION:
        raise RecordingError(path, f"format version {docfile.show(header.get('format_version'))}"
                                   f", this reader knows {FORMAT_VERSION}")
    return header, check_header(path, header)


def _data(path: Path, cols: list[Column]) -> tuple[np.ndarray, bool]:
    """data.csv as a structured array (its trailing partial line dropped) and
    whether there was one."""
    try:
        raw = docfile.read_bytes(path, None)
    except docfile.DocumentError as e:
        raise RecordingError(path, e.problem) from None
    partial = bool(raw) and not raw.endswith(b"\n")
    if partial:
        raw = raw[: raw.rfind(b"\n") + 1]
    head = raw[: raw.find(b"\n")] if raw else b""
    names = [n for n, _ in cols]
    got = head.decode("utf-8", "replace").split(",") if head else []
    if got != names:
        raise RecordingError(path, f"columns {got} differ from header.json's {names}")
    dtype = np.dtype([(n, dt) for n, dt in cols])
    n_rows = int(np.count_nonzero(np.frombuffer(raw, np.uint8) == ord("\n"))) - 1
    data = np.zeros(n_rows, dtype=dtype)
    if not n_rows:
        return data, partial
    try:
        table = np.loadtxt(io.BytesIO(raw), delimiter=",", dtype=np.float64, ndmin=2,
                           comments=None, skiprows=1)
    except ValueError:
        table = None
    if table is None or table.shape != (n_rows, len(cols)):   # loadtxt skips blank lines
        raise locate(path, raw, cols)
    by_column = np.ascontiguousarray(table.T)
    check_values(path, raw, by_column, cols)
    for n, x in zip(names, by_column):
        data[n] = x
    return data, partial


def _events(path: Path, rows: int) -> list[dict[str, Any]]:
    """events.jsonl's complete lines (a trailing partial one is dropped)."""
    try:
        raw = docfile.read_bytes(path, None)
    except docfile.DocumentError as e:
        raise RecordingError(path, e.problem) from None
    events = []
    for k, line in enumerate(raw.split(b"\n")[:-1], 1):
        try:
            e = docfile.parse(line, path, "json")
        except docfile.DocumentError as err:
            raise RecordingError(path, f"line {k}: {err.problem}") from None
        if not isinstance(e, dict):
            raise RecordingError(path, f"line {k}: a JSON object expected, got "
                                       f"{docfile.show(e)}")
        row = e.get("row", 0)
        if not docfile.is_int(row) or not 0 <= row <= rows:
            raise RecordingError(path, f"line {k}: row = {docfile.show(row)}: allowed an "
                                       f"integer 0..{rows} (the data rows before the event)")
        if not isinstance(e.get("kind", ""), str):
            raise RecordingError(path, f"line {k}: kind = {docfile.show(e['kind'])}: allowed "
                                       "a string")
        events.append(e)
    return events


def load(path: str | os.PathLike) -> Recording:
    """Read a recording (complete or cut short by a crash) back into numpy,
    checked (RecordingError, see the module's docstring)."""
    p = Path(path)
    header, cols = _header(p / "header.json")
    data, partial = _data(p / "data.csv", cols)
    ev_path = p / "events.jsonl"
    events = _events(ev_path, len(data)) if ev_path.exists() else []
    footer_path = p / "footer.json"
    footer = _json(footer_path) if footer_path.exists() else None
    if footer is not None:
        if not isinstance(footer, dict):
            raise RecordingError(footer_path, f"a JSON object expected, got "
                                              f"{docfile.show(footer)}")
        if footer.get("rows") != len(data):
            raise RecordingError(footer_path, f"rows = {docfile.show(footer.get('rows'))}: "
                                              f"data.csv has {len(data)} data rows (a "
                                              "truncated or edited copy?)")
    return Recording(p, header, data, events, footer, partial)
