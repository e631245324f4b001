"""cffi (API mode) builder of ``stickslip._proto``: the wire format of the board link.

The cdef is the output of the C preprocessor on ``firmware/protocol.h`` with
``-DFW_CFFI=1`` (no system headers, ``FW_PACKED`` empty) declared to cffi with
``packed=True``, so the payload structs have the board's packed layout and every
id, error code, flag and limit is read from the header, never re-typed.

A small C source compiled into the module expands ``FW_PARAM_LIST`` into a const
table of {id, name, unit, default, min, max, when}, so parameter names, units and ranges
also come from the header. The module carries a hash of protocol.h so that a
build older than the header is detected (:mod:`stickslip.protocol` warns).

Used by ``setup.py`` (``cffi_modules``); ``python host/stickslip/_build_proto.py``
builds it in place.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys

from cffi import FFI

if __package__:
    from . import _build_common
else:  # run by path (cffi_modules, or as a script): no package; take it from next to this file
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import _build_common

HERE = os.path.dirname(os.path.abspath(__file__))
FIRMWARE = os.path.normpath(os.path.join(HERE, "..", "..", "firmware"))
HEADER = os.path.join(FIRMWARE, "protocol.h")

PARAM_TABLE_CDEF = """
typedef struct {
    uint8_t id;
    const char *name;
    const char *unit;
    float def, lo, hi;
    uint8_t when;
} fw_host_param_info;
const fw_host_param_info *fw_host_param_table(void);
int fw_host_param_table_len(void);
const char *fw_host_header_hash(void);
int fw_host_sizeof_packed(const char *name);
#define FW_HIL_RUN_FREE ...
"""

PARAM_TABLE_SRC = r"""
typedef struct {
    uint8_t id;
    const char *name;
    const char *unit;
    float def, lo, hi;
    uint8_t when;
} fw_host_param_info;

#define FW_HOST_PARAM_ROW(name, id, unit, def, lo, hi, when) {id, #name, unit, def, lo, hi, when},
static const fw_host_param_info fw_host_params[] = { FW_PARAM_LIST(FW_HOST_PARAM_ROW) };
#undef FW_HOST_PARAM_ROW

const fw_host_param_info *fw_host_param_table(void) { return fw_host_params; }
int fw_host_param_table_len(void) { return (int)(sizeof fw_host_params / sizeof fw_host_params[0]); }
const char *fw_host_header_hash(void) { return FW_HOST_HEADER_HASH; }

/* sizeof of the payload structs as the C compiler sees them with FW_PACKED
 * (the firmware's layout): checked against cffi's packed=True layout. */
#include <string.h>
int fw_host_sizeof_packed(const char *name)
{
#define S(t) if (strcmp(name, #t) == 0) return (int)sizeof(t);
    S(fw_version) S(fw_stream) S(fw_param_value) S(fw_nack) S(fw_status) S(fw_telemetry)
    S(fw_hil_config) S(fw_hil_run) S(fw_hil_state) S(fw_hil_telemetry)
#undef S
    return -1;
}
"""


def preprocessed_header() -> str:
    """firmware/protocol.h after the C preprocessor with -DFW_CFFI=1: the cdef."""
    return _build_common.preprocess(HEADER, ["-DFW_CFFI=1"], "protocol header")


def header_hash(path: str = HEADER) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def ffi_proto() -> FFI:
    """Builder of stickslip._proto (named in setup.py cffi_modules)."""
    ffi = FFI()
    ffi.cdef(preprocessed_header(), packed=True)
    ffi.cdef(PARAM_TABLE_CDEF)
    src = "\n".join([
        f'#define FW_HOST_HEADER_HASH "{header_hash()}"',
        '#include "protocol.h"',
        PARAM_TABLE_SRC,
    ])
    ffi.set_source(
        "stickslip._proto",
        src,
        include_dirs=[FIRMWARE],
        depends=[HEADER],
        extra_compile_args=["-std=c99", "-O2", "-Wno-address-of-packed-member"],
    )
    return ffi


def build_inplace(tmpdir: str | None = None) -> str:
    tmp = tmpdir or os.path.join(HERE, "..", "build", "cffi")
    so = ffi_proto().compile(tmpdir=tmp, verbose=False)
    dest = os.path.join(HERE, os.path.basename(so))
    shutil.copy2(so, dest)
    return dest


if __name__ == "__main__":
    print(build_inplace())
    sys.exit(0)
