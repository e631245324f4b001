"""cffi (API mode) builder of ``stickslip._plant``: the virtual rig's plant
(``hil/plant``: sim_c's rig model in double plus the real-world effects), the
same C code the simulated board puts behind the Uno's pins.

The cdef is ``hil/plant/plant.h`` and ``effects_file.h`` after the C
preprocessor, with the system headers replaced by empty ones (cffi knows
<stdint.h> and <stddef.h> types natively). A small host-side helper runs many
plant steps per Python call.
"""

from __future__ import annotations

import glob
import os
import sys
import tempfile

from cffi import FFI

if __package__:
    from . import _build_common
else:  # run by path (cffi_modules): no package
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import _build_common

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
SIM_C = os.path.join(ROOT, "sim_c")
PLANT = os.path.join(ROOT, "hil", "plant")
PLANT_SOURCES = [os.path.join(PLANT, f) for f in ("plant.c", "effects.c", "effects_file.c")]

HELPER_CDEF = """
#define PLANT_HOST_COLS ...
int plant_host_run(plant *p, double dt, uint32_t sub, uint32_t n, const double *duty,
                   const double *servo_us, double *out, int64_t *counts);
"""

# One row per sample, after its `sub` steps; the column order is the Python
# wrapper's (virtual_rig.COLUMNS).
HELPER_SRC = r"""
#define PLANT_HOST_COLS 12
int plant_host_run(plant *p, double dt, uint32_t sub, uint32_t n, const double *duty,
                   const double *servo_us, double *out, int64_t *counts)
{
    uint32_t k, s;
    for (k = 0; k < n; k++) {
        plant_inputs in;
        const plant_outputs *o;
        double *row = out + (size_t)k * PLANT_HOST_COLS;
        in.duty_fwd = duty[k] > 0.0 ? duty[k] : 0.0;
        in.duty_rev = duty[k] < 0.0 ? -duty[k] : 0.0;
        in.enable = 1;
        in.servo_us = servo_us[k];
        for (s = 0; s < sub; s++) {
            int rc = plant_step(p, dt, &in);
            if (rc != PLANT_OK) return rc;
        }
        o = plant_out(p);
        row[0] = o->t; row[1] = o->theta_motor; row[2] = o->theta_rotor2;
        row[3] = o->theta_rotor1; row[4] = o->w_motor; row[5] = o->w_rotor2;
        row[6] = o->w_rotor1; row[7] = o->current; row[8] = o->normal;
        row[9] = o->force_v; row[10] = o->mu_scale; row[11] = (double)o->stuck;
        counts[2 * (size_t)k] = o->count_motor;
        counts[2 * (size_t)k + 1] = o->count_rotor1;
    }
    return PLANT_OK;
}
"""


def preprocessed_header() -> str:
    """plant.h + effects_file.h through the preprocessor, system headers empty."""
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("stddef.h", "stdint.h", "math.h", "string.h"):
            open(os.path.join(tmp, name), "w").close()
        wrapper = os.path.join(tmp, "plant_cdef.h")
        with open(wrapper, "w") as f:
            f.write('#include "plant.h"\n#include "effects_file.h"\n')
        flags = ["-nostdinc", f"-I{tmp}", f"-I{PLANT}", f"-I{SIM_C}", "-DSS_REAL_DOUBLE=1",
                 "-DSS_NO_SYSTEM_HEADERS=1"]
        return _build_common.preprocess(wrapper, flags, "plant header")


def ffi_plant() -> FFI:
    """Builder of stickslip._plant (named in setup.py cffi_modules)."""
    ffi = FFI()
    ffi.cdef(preprocessed_header())
    ffi.cdef(HELPER_CDEF)
    sim_sources = sorted(glob.glob(os.path.join(SIM_C, "*.c")))
    # one translation unit, as the sim_c modules: no object file shared with them
    lines = ["#define SS_REAL_DOUBLE 1", '#include "plant.h"', '#include "effects_file.h"']
    lines += [f'#include "{os.path.basename(f)}"' for f in [*sim_sources, *PLANT_SOURCES]]
    lines.append(HELPER_SRC)
    ffi.set_source(
        "stickslip._plant",
        "\n".join(lines),
        include_dirs=[SIM_C, PLANT],
        depends=[*sim_sources, *PLANT_SOURCES, *glob.glob(os.path.join(PLANT, "*.h")),
                 *glob.glob(os.path.join(SIM_C, "*.h"))],
        extra_compile_args=["-std=c99", "-O2"],
        libraries=["m"],
    )
    return ffi


if __name__ == "__main__":
    out = ffi_plant().compile(tmpdir=os.path.join(HERE, "..", "build", "cffi_plant"), verbose=False)
    print(out)
