"""What a recording (:mod:`stickslip.recorder`) must satisfy to be read: the
fields and types of header.json, numeric column dtypes (the protocol's own for
the board's telemetry), finite values within their dtype, the board's counters
strictly increasing modulo 2^32. Every refusal is a :class:`RecordingError`
naming the file and, for data.csv, the data row and the column.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import docfile
from . import protocol as P

#: the board's telemetry structs: a recording whose columns are all fields of
#: one of them must have the protocol's dtypes
TELEMETRY_STRUCTS = {"fw_telemetry": P.TELEMETRY_DTYPE,
                     "fw_hil_telemetry": P.HIL_TELEMETRY_DTYPE}
#: uint32 counters of the board that increase by at least one from frame to frame
COUNTERS = ("step", "t_us")
_WRAP = 1 << 32
#: a column of data.csv: its name and dtype
Column = tuple[str, np.dtype]


class RecordingError(ValueError):
    """A recording that is not what it claims to be. The message names the file
    and, for data.csv, the data row (1-based after the column-name row) with its
    line and the column."""

    def __init__(self, path: Path, problem: str, *, row: int | None = None,
                 column: str | None = None) -> None:
        self.path, self.problem, self.row, self.column = path, problem, row, column
        where = str(path)
        if row is not None:
            where += f" data row {row} (line {row + 1})"
        if column is not None:
            where += f", column {column!r}"
        super().__init__(f"{where}: {problem}")


def _column(path: Path, i: int, c: Any) -> Column:
    """(name, dtype) of header.json's columns[i]: numeric, scalar, integers of
    up to 32 bits (data.csv is read through float64, exact to 2^53)."""
    where = f"columns[{i}]"
    if not isinstance(c, dict):
        raise RecordingError(path, f"{where} = {docfile.show(c)}: allowed a table "
                                   "{name, dtype, unit}")
    for k in ("name", "dtype", "unit"):
        if not isinstance(c.get(k), str) or not c[k]:
            raise RecordingError(path, f"{where}.{k} = {docfile.show(c.get(k))}: allowed a "
                                       "non-empty string")
    try:
        dt = np.dtype(c["dtype"])
    except (TypeError, ValueError, SyntaxError):
        dt = None
    if dt is None or dt.shape != () or dt.names is not None or dt.kind not in "iuf" \
            or (dt.kind in "iu" and dt.itemsize > 4):
        raise RecordingError(path, f"{where}.dtype = {docfile.show(c['dtype'])} ({c['name']}): "
                                   "allowed a numpy number type: integers of up to 32 bits or "
                                   "floats, e.g. '<u4', '<i2', '<f4', '<f8'")
    return c["name"], dt


def _check_telemetry(path: Path, cols: list[Column]) -> None:
    """Columns that are the board's telemetry fields carry the protocol's dtypes."""
    for struct, tdt in TELEMETRY_STRUCTS.items():
        if all(n in tdt.names for n, _ in cols):
            for i, (n, dt) in enumerate(cols):
                want = tdt[n].base
                if dt != want:
                    raise RecordingError(path, f"columns[{i}].dtype = {dt.str!r} ({n}): "
                                               f"allowed {want.str!r}, the dtype of {struct}.{n}")
            return


def check_header(path: Path, header: dict[str, Any]) -> list[Column]:
    """The columns (name, dtype) of header.json (its format already checked):
    columns, sample_rate_hz and params."""
    raw_cols = header.get("columns")
    if not isinstance(raw_cols, list) or not raw_cols:
        raise RecordingError(path, f"columns = {docfile.show(raw_cols)}: allowed a non-empty "
                                   "list of {name, dtype, unit}")
    cols = [_column(path, i, c) for i, c in enumerate(raw_cols)]
    names = [n for n, _ in cols]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise RecordingError(path, f"columns: {dup!r} appears twice")
    _check_telemetry(path, cols)
    rate = header.get("sample_rate_hz")
    if not docfile.is_number(rate) or rate <= 0:
        raise RecordingError(path, f"sample_rate_hz = {docfile.show(rate)}: allowed a finite "
                                   "number > 0")
    params = header.get("params", {})
    if not isinstance(params, dict):
        raise RecordingError(path, f"params = {docfile.show(params)}: allowed a table of "
                                   "name = number")
    for k, v in params.items():
        if not docfile.is_number(v):
            raise RecordingError(path, f"params.{k} = {docfile.show(v)}: allowed a finite number")
        info = P.PARAM_BY_NAME.get(k)
        if info is not None and not info.lo <= np.float32(v) <= info.hi:
            raise RecordingError(path, f"params.{k} = {docfile.show(v)}: allowed {info.lo:g} .. "
                                       f"{info.hi:g} {info.unit} (the board's range)")
    return cols


def _line(raw: bytes, row: int) -> bytes:
    """Data row ``row`` (1-based; line 0 is the column names) of data.csv."""
    return raw.split(b"\n", row + 1)[row]


def locate(path: Path, raw: bytes, cols: list[Column]) -> RecordingError:
    """The first row that is not all numbers (the fast reader refused the table)."""
    for r, line in enumerate(raw.split(b"\n")[1:-1], 1):
        cells = line.split(b",")
        if len(cells) != len(cols):
            return RecordingError(path, f"{len(cells)} fields, the header has {len(cols)}",
                                  row=r)
        for cell, (name, _) in zip(cells, cols):
            if not _is_number(cell):
                return RecordingError(path, f"{docfile.show(cell.decode('utf-8', 'replace'))}: "
                                            "not a number", row=r, column=name)
    return RecordingError(path, "not readable as a table of numbers")


def _is_number(cell: bytes) -> bool:
    """A cell numpy reads as a float (Python's float() also takes '1_000')."""
    try:
        text = cell.decode("utf-8")
        float(text)
    except (UnicodeDecodeError, ValueError):
        return False
    return "_" not in text


def check_values(path: Path, raw: bytes, by_column: np.ndarray,
                  cols: list[Column]) -> None:
    """Finite numbers, integers within their dtype, counters strictly increasing
    (``by_column``: one row per column; ``raw``: data.csv, for the messages)."""
    def refuse(i: int, j: int, problem: str) -> RecordingError:
        cell = _line(raw, i + 1).split(b",")[j].decode()
        return RecordingError(path, f"{cell!r}: {problem}", row=i + 1, column=cols[j][0])

    for j, ((name, dt), x) in enumerate(zip(cols, by_column)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise refuse(int(bad[0]), j, "not a finite number (NaN and inf are refused)")
        if dt.kind in "iu":
            lo, hi = np.iinfo(dt).min, np.iinfo(dt).max
            bad = np.flatnonzero((x != np.rint(x)) | (x < lo) | (x > hi))
            if bad.size:
                raise refuse(int(bad[0]), j, f"allowed an integer {lo}..{hi} (dtype {dt.str!r})")
        else:
            big = np.finfo(dt).max
            bad = np.flatnonzero(np.abs(x) > big)
            if bad.size:
                raise refuse(int(bad[0]), j, f"allowed |value| <= {big:g} (dtype {dt.str!r})")
        if name in COUNTERS and dt.kind in "iu" and x.size > 1:
            d = np.diff(x.astype(np.int64)) % _WRAP
            bad = np.flatnonzero((d == 0) | (d >= _WRAP // 2))
            if bad.size:
                i = int(bad[0])
                what = ("the same as the row before (a duplicated row)" if d[i] == 0 else
                        f"less than the row before ({int(x[i])}: rows out of order or "
                        "from another run)")
                raise refuse(i + 1, j, f"{what}; allowed strictly increasing, modulo 2^32 "
                                       "(the counter wraps)")


__all__ = ["COUNTERS", "Column", "RecordingError", "TELEMETRY_STRUCTS", "check_header",
           "check_values", "locate"]
