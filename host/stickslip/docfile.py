"""Reading the small documents users write (experiment, sweep and channel-map
files) and the JSON parts of recordings, so that every loader refuses the same
bad input the same way: not a regular file (a device or a pipe would be read
forever), larger than a cap, not UTF-8, not valid TOML / JSON, numbers Python
will not convert, nesting deeper than any of our formats, all as one
:class:`DocumentError` whose ``problem`` the loaders put in their own error.

Also the value tests the loaders share (:func:`is_number`, :func:`is_int`)
and :func:`show`, a repr short enough for an error message.
"""

from __future__ import annotations

import json
import math
import os
import stat
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Size cap of experiment, sweep and channel-map files (theirs are a few kB).
MAX_DOCUMENT_BYTES = 1 << 20
#: Deepest nesting any of our documents needs is 4 (a table of tables of lists);
#: deeper input is refused before a recursive consumer (repr, asdict) can fail on it.
MAX_DEPTH = 32


class DocumentError(ValueError):
    """A file that cannot be read as a document (``problem``: what is wrong,
    without the file's name, which the loader's own error carries)."""

    def __init__(self, path: Path, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class Document:
    path: Path
    raw: bytes
    data: Any


def _size(n: int) -> str:
    return f"{n / (1 << 20):g} MiB" if n >= 1 << 20 else f"{n} bytes"


def read_bytes(path: str | os.PathLike, max_bytes: int | None = MAX_DOCUMENT_BYTES) -> bytes:
    """The content of a regular file of at most ``max_bytes`` (None: no cap)."""
    p = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer before it is refused
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as e:
        raise DocumentError(p, f"cannot read the file: {e.strerror or e}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = "a directory" if stat.S_ISDIR(mode) else "a device, pipe or socket"
            raise DocumentError(p, f"not a regular file ({kind})")
        with os.fdopen(fd, "rb", closefd=False) as f:
            raw = f.read() if max_bytes is None else f.read(max_bytes + 1)
    except OSError as e:
        raise DocumentError(p, f"cannot read the file: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if max_bytes is not None and len(raw) > max_bytes:
        raise DocumentError(p, f"larger than {_size(max_bytes)}, the cap for this kind of "
                               "file")
    return raw


def _depth_ok(doc: Any) -> bool:
    """Nesting of lists and dicts within MAX_DEPTH (iterative: no recursion)."""
    todo = [(doc, 1)]
    while todo:
        v, d = todo.pop()
        if isinstance(v, (dict, list)):
            if d > MAX_DEPTH:
                return False
            todo.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return True


def parse(raw: bytes, path: Path, fmt: str) -> Any:
    """``raw`` parsed as ``fmt`` ("toml" or "json"); DocumentError on any failure."""
    kind = fmt.upper()
    try:
        text = raw.decode("utf-8")
        doc = json.loads(text) if fmt == "json" else tomllib.loads(text)
    except UnicodeDecodeError as e:
        raise DocumentError(path, f"not UTF-8 text (byte {e.start})") from None
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise DocumentError(path, f"not valid {kind}: {e}") from None
    except RecursionError:
        raise DocumentError(path, f"not readable as {kind}: nested too deeply "
                                  f"(allowed {MAX_DEPTH} levels)") from None
    except ValueError as e:
        what = (f"an integer of more than {sys.get_int_max_str_digits()} digits"
                if "integer string conversion" in str(e) else str(e))
        raise DocumentError(path, f"not readable as {kind}: {what}") from None
    except MemoryError:
        raise DocumentError(path, f"not readable as {kind}: out of memory") from None
    if not _depth_ok(doc):
        raise DocumentError(path, f"nested deeper than {MAX_DEPTH} levels")
    return doc


def read(path: str | os.PathLike, fmt: str | None = None,
         max_bytes: int | None = MAX_DOCUMENT_BYTES) -> Document:
    """A document file: TOML or JSON (``fmt``; None: JSON for a .json suffix, else TOML)."""
    p = Path(path)
    raw = read_bytes(p, max_bytes)
    fmt = fmt or ("json" if p.suffix.lower() == ".json" else "toml")
    return Document(p, raw, parse(raw, p, fmt))


def is_number(v: Any) -> bool:
    """A finite int or float (not a bool; an int too large for a float is not finite)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def show(v: Any, limit: int = 60) -> str:
    """repr(v), cut to about ``limit`` characters."""
    r = repr(v)
    return r if len(r) <= limit else f"{r[:limit]}... ({len(r)} characters)"


__all__ = ["MAX_DEPTH", "MAX_DOCUMENT_BYTES", "Document", "DocumentError", "is_int",
           "is_number", "parse", "read", "read_bytes", "show"]
