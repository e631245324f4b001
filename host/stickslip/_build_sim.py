"""cffi (API mode) builder of the two extension modules of the C model.

* ``stickslip._sim_float``  -- ss_real = float, bit-comparable with the board;
* ``stickslip._sim_double`` -- ss_real = double (``-DSS_REAL_DOUBLE=1``).

Each module compiles every ``sim_c/*.c`` (the directory ``host/../sim_c``). The
cdef is not hand-written: it is the output of the C preprocessor run on
``sim_c/sim.h`` with ``-DSS_NO_SYSTEM_HEADERS=1`` (cffi knows the <stdint.h>
types natively), so structs, enums and prototypes are read from the header.
Macros vanish in preprocessing; sizes are available through ``enum ss_limits``.

The sources are compiled as one translation unit per module (a generated
``#include`` of each ``sim_c/*.c``), so that the float and the double build never
share object files in the build directory. ``-ffp-contract=off`` keeps the
host from fusing multiply-adds, which the board (avr-gcc) never does.

Used by ``setup.py`` (``cffi_modules``) at ``pip install [-e] host``; run it
directly (``python host/stickslip/_build_sim.py``) to build both modules in
place for development.
"""

from __future__ import annotations

import glob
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
SIM_C = os.path.normpath(os.path.join(HERE, "..", "..", "sim_c"))

# Host-side helpers compiled into the extension only (sim_c is not changed): run
# the model in chunks of `every` steps and copy the state after each chunk, so
# that Model.run() records without a Python call per step; the same with inputs
# that change every chunk and optional friction factors (Model.run_inputs and
# Model.run_modified, for fitting recordings and the diagnosis' candidates).
FRIC_MOD_STRUCT = """typedef struct {
    double pos_amp, pos_phase; /* normal x (1 + pos_amp cos(theta_last - pos_phase)) */
    double pos_add;            /* + pos_add cos(theta_last - pos_phase), N */
    double pos_add_c2, pos_add_s2; /* + pos_add_c2 cos 2 theta + pos_add_s2 sin 2 theta, N */
    double pos_c2, pos_s2, pos_c3, pos_s3; /* friction x (1 + c2 cos 2 theta + s2 sin 2 theta
                                              + c3 cos 3 theta + s3 sin 3 theta): a warped
                                              disc is not once per revolution */
    double dir_asym;           /* normal x (1 + dir_asym sign(w_last)) */
    double drift_rate;         /* normal x (1 + drift_rate t), t: s since the run's start */
    double drift_step, drift_tau; /* + drift_step exp(-t / drift_tau): a start that settles */
    double mem_tau;            /* friction memory: mu follows its sliding curve of a
                                  lagged slip speed (time constant, s; 0: off) */
} ss_host_fric_mod;
"""

HOST_HELPER_CDEF = """
const char *ss_host_source_hash(void);
void ss_host_record(ss_model *m, uint32_t n_rec, uint32_t every, ss_real *xs,
                    uint8_t *stuck, ss_real *t_fric, int32_t *turns, uint32_t *steps);
""" + FRIC_MOD_STRUCT + """int32_t ss_host_run_modified(ss_model *m, uint32_t n, uint32_t every, const double *u,
                             const double *normal, const ss_host_fric_mod *fx, double dt_sample,
                             const uint32_t *reset_k, const double *reset_x, uint32_t n_reset,
                             uint32_t sensed, const double *r_scale, double *w,
                             uint8_t *stuck, double *theta, double *twist);
"""

HOST_HELPER_SRC = """
const char *ss_host_source_hash(void) { return SS_HOST_SOURCE_HASH; }

void ss_host_record(ss_model *m, uint32_t n_rec, uint32_t every, ss_real *xs,
                    uint8_t *stuck, ss_real *t_fric, int32_t *turns, uint32_t *steps)
{
    uint32_t r, i, nx = 2u * m->n + 4u;
    for (r = 0; r < n_rec; r++) {
        ss_model_run(m, every);
        for (i = 0; i < nx; i++)
            xs[(size_t)r * nx + i] = m->x[i];
        stuck[r] = m->stuck;
        t_fric[r] = ss_model_friction_torque(m);
        turns[r] = m->turns;
        steps[r] = m->steps;
    }
}

""" + FRIC_MOD_STRUCT + """
/* Inputs held per sample (u[k], normal[k]) for `every` steps each, the normal
 * force of each sample scaled by state-dependent factors computed from the
 * state at the sample's start (all zero: the inputs as given):
 * a host-side way to try friction effects the chain does not have (the
 * diagnosis' candidates), at the sample rate. Also returns the last
 * inertia's unwrapped angle and every spring's twist (twist: n x m->n).
 * r_scale (NULL: none): the armature resistance of each sample as a factor
 * of the model's (a winding that warms).
 * Resets (multiple shooting): before sample reset_k[i] (ascending) the state
 * takes reset_x[4 i ..]: the first and the sensed inertia's speed, the twist
 * between them (the spring into the sensed inertia takes up the difference to
 * the others' twists) and the sensed inertia's unwrapped angle; a NaN keeps
 * that state. The sensed inertia (1..n-1) is where the second encoder sits:
 * the last, or one before it when the friction acts on a body beyond a
 * compliance (a brake disc on a compliant hub). The inertias beyond it keep
 * their speeds relative to it and their springs' twists. */
static void reset_state(ss_model *m, const double *r, uint32_t s)
{
    uint32_t j, last = m->n - 1u;
    double beyond = 0.0;
    for (j = s + 1u; j <= last; j++)
        beyond += (double)m->x[SS_X_PHI(m, j)];
    if (r[0] == r[0])
        m->x[SS_X_W(m, 0)] = (ss_real)r[0];
    if (r[1] == r[1]) {
        double dw = r[1] - (double)m->x[SS_X_W(m, s)];
        for (j = s; j <= last; j++)
            m->x[SS_X_W(m, j)] += (ss_real)dw;
    }
    if (r[2] == r[2]) {
        double rest = 0.0;
        for (j = 1; j < s; j++)
            rest += (double)m->x[SS_X_PHI(m, j)];
        m->x[SS_X_PHI(m, s)] = (ss_real)(r[2] - rest);
    }
    if (r[3] == r[3]) {
        double th = r[3] - beyond;
        double turns = floor(th / 6.283185307179586);
        m->turns = (int32_t)turns;
        m->x[SS_X_THETA(m)] = (ss_real)(th - 6.283185307179586 * turns);
    }
}

int32_t ss_host_run_modified(ss_model *m, uint32_t n, uint32_t every, const double *u,
                             const double *normal, const ss_host_fric_mod *fx, double dt_sample,
                             const uint32_t *reset_k, const double *reset_x, uint32_t n_reset,
                             uint32_t sensed, const double *r_scale, double *w,
                             uint8_t *stuck, double *theta, double *twist)
{
    uint32_t k, j, last = m->n - 1u, next_reset = 0;
    int32_t bad = -1;
    ss_real r0 = m->motor_R;
    double w_mem = fabs((double)m->x[m->n + last]);
    double a_mem = fx->mem_tau > 0.0 ? exp(-dt_sample / fx->mem_tau) : 0.0;
    /* the angle's harmonics only when a factor uses them (a fit evaluates this
     * loop thousands of times; the trigonometry is most of its cost), from one
     * sine and cosine by the multiple-angle identities */
    int once = fx->pos_amp != 0.0 || fx->pos_add != 0.0;
    int harm = fx->pos_c2 != 0.0 || fx->pos_s2 != 0.0 || fx->pos_c3 != 0.0 ||
               fx->pos_s3 != 0.0 || fx->pos_add_c2 != 0.0 || fx->pos_add_s2 != 0.0;
    double cp = cos(fx->pos_phase), sp = sin(fx->pos_phase);
    /* exp(-t / drift_tau) kept as a running product */
    double settle = 1.0;
    double a_settle = fx->drift_tau > 0.0 ? exp(-dt_sample / fx->drift_tau) : 0.0;
    double step = fx->drift_tau > 0.0 ? fx->drift_step : 0.0;
    for (k = 0; k < n; k++) {
        double wl, c = 0.0, c2 = 0.0, s2 = 0.0, c3 = 0.0, s3 = 0.0;
        while (next_reset < n_reset && reset_k[next_reset] <= k) {
            if (reset_k[next_reset] == k)
                reset_state(m, reset_x + 4u * next_reset, sensed);
            next_reset++;
        }
        wl = (double)m->x[m->n + last];
        if (once || harm) {
            double th = (double)m->x[2u * m->n + 3u];  /* within a turn: the same sines */
            double c1 = cos(th), s1 = sin(th);
            c = c1 * cp + s1 * sp;                     /* cos(th - pos_phase) */
            c2 = 2.0 * c1 * c1 - 1.0;
            s2 = 2.0 * s1 * c1;
            c3 = c1 * (4.0 * c1 * c1 - 3.0);
            s3 = s1 * (3.0 - 4.0 * s1 * s1);
        }
        double t = (double)k * dt_sample;
        double f = 1.0 + fx->pos_amp * c + fx->drift_rate * t
                   + fx->pos_c2 * c2 + fx->pos_s2 * s2 + fx->pos_c3 * c3 + fx->pos_s3 * s3
                   + step * settle;
        double nk;
        settle *= a_settle;
        if (wl > 0.0) f += fx->dir_asym;
        else if (wl < 0.0) f -= fx->dir_asym;
        w_mem = a_mem * w_mem + (1.0 - a_mem) * fabs(wl);
        if (fx->mem_tau > 0.0 && !m->stuck) {
            double now = (double)ss_fric_curve(&m->fric, (ss_real)fabs(wl));
            if (now > 0.0) f *= (double)ss_fric_curve(&m->fric, (ss_real)w_mem) / now;
        }
        nk = (normal[k] + (normal[k] > 0.0 ? fx->pos_add * c + fx->pos_add_c2 * c2
                                             + fx->pos_add_s2 * s2 : 0.0))
             * (f > 0.0 ? f : 0.0);
        /* a factor may push a valid force past the model's range: the physical
         * limit; a force out of range as given is refused below, not clamped */
        if (normal[k] < 0.0 || normal[k] > (double)m->normal_max || normal[k] != normal[k])
            nk = normal[k];
        else if (nk < 0.0)
            nk = 0.0;
        else if (nk > (double)m->normal_max)
            nk = (double)m->normal_max;
        if (ss_model_set_input(m, (ss_real)u[k], (ss_real)nk, 0) != 0) {
            bad = (int32_t)k;
            break;
        }
        if (r_scale != 0) {          /* the armature's resistance of this sample */
            m->motor_R = r0 * (ss_real)r_scale[k];
            ss_model_force_step(m, m->h);
        }
        ss_model_run(m, every);
        for (j = 0; j < m->n; j++) {
            w[(size_t)k * m->n + j] = (double)m->x[m->n + j];
            twist[(size_t)k * m->n + j] = (double)m->x[j];
        }
        stuck[k] = m->stuck;
        theta[k] = (double)m->x[2u * m->n + 3u] + 6.283185307179586 * (double)m->turns;
    }
    if (r_scale != 0) {
        m->motor_R = r0;
        ss_model_force_step(m, m->h);
    }
    return bad;
}
"""

PRECISIONS = ("float", "double")


def _defines(precision: str) -> list[str]:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, not {precision!r}")
    return ["-DSS_REAL_DOUBLE=1"] if precision == "double" else []


def preprocessed_header(precision: str) -> str:
    """sim_c/sim.h after the C preprocessor: the cdef of the binding."""
    header = os.path.join(SIM_C, "sim.h")
    flags = ["-DSS_NO_SYSTEM_HEADERS=1", *_defines(precision)]
    return _build_common.preprocess(header, flags, "C model header")


def sim_sources() -> list[str]:
    """All C sources of the model, sorted (every sim_c/*.c)."""
    files = sorted(glob.glob(os.path.join(SIM_C, "*.c")))
    if not files:
        raise RuntimeError(f"no C sources in {SIM_C}")
    return files


def source_hash(sim_c: str = SIM_C) -> str:
    """sha256 of every sim_c/*.c and *.h (names and contents): compiled into the
    modules so that a build older than the sources can be detected."""
    h = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(sim_c, "*.[ch]"))):
        h.update(os.path.basename(path).encode() + b"\0")
        with open(path, "rb") as f:
            h.update(f.read() + b"\0")
    return h.hexdigest()


def make_ffi(precision: str) -> FFI:
    ffi = FFI()
    ffi.cdef(preprocessed_header(precision))
    ffi.cdef(HOST_HELPER_CDEF)
    lines = []
    if precision == "double":
        lines.append("#define SS_REAL_DOUBLE 1")
    lines.append(f'#define SS_HOST_SOURCE_HASH "{source_hash()}"')
    lines.append('#include "sim.h"')
    # one translation unit: quoted includes inside each file resolve in sim_c/
    lines += [f'#include "{os.path.basename(src)}"' for src in sim_sources()]
    lines.append(HOST_HELPER_SRC)
    ffi.set_source(
        f"stickslip._sim_{precision}",
        "\n".join(lines),
        include_dirs=[SIM_C],
        depends=[*sim_sources(), *glob.glob(os.path.join(SIM_C, "*.h"))],
        extra_compile_args=["-std=c99", "-O2", "-ffp-contract=off"],
        libraries=["m"],
    )
    return ffi


def ffi_float() -> FFI:
    """Builder of stickslip._sim_float (named in setup.py cffi_modules)."""
    return make_ffi("float")


def ffi_double() -> FFI:
    """Builder of stickslip._sim_double (named in setup.py cffi_modules)."""
    return make_ffi("double")


def build_inplace(tmpdir: str | None = None) -> list[str]:
    """Compile both modules into the package directory (development helper)."""
    tmp = tmpdir or os.path.join(HERE, "..", "build", "cffi")
    outs = []
    for builder in (ffi_float, ffi_double):
        so = builder().compile(tmpdir=tmp, verbose=False)
        dest = os.path.join(HERE, os.path.basename(so))
        shutil.copy2(so, dest)
        outs.append(dest)
    return outs


if __name__ == "__main__":
    for path in build_inplace():
        print(path)
    sys.exit(0)
