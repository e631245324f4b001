"""What the cffi builders (``_build_sim.py``, ``_build_proto.py``) share: the C
compiler lookup and the preprocessing of a header into a cdef.

The builders are also run by path (``cffi_modules`` in setup.py, or
``python host/stickslip/_build_*.py``), outside the package: they import this
module from next to them, so it imports nothing from the package either.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess


def compiler() -> list[str]:
    """$CC, else cc / gcc / clang."""
    cc = os.environ.get("CC")
    if cc:
        return shlex.split(cc)
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return [name]
    raise RuntimeError("no C compiler found (cc, gcc or clang); set CC")


def preprocess(header: str, flags: list[str], what: str) -> str:
    """``header`` after the C preprocessor (``-E -P`` and ``flags``); ``what``
    names the header in the error raised when it is missing."""
    if not os.path.isfile(header):
        raise RuntimeError(f"{what} not found: {header}")
    cmd = [*compiler(), "-E", "-P", *flags, header]
    try:
        out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    except subprocess.CalledProcessError as exc:  # pragma: no cover - build failure
        raise RuntimeError(f"preprocessing failed: {' '.join(cmd)}\n{exc.stderr}") from exc
    return out.stdout
