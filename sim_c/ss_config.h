/* Compile-time options of the torsion/friction model (sim_c).
 *
 * ss_real is the one scalar type of the model. The board uses float (avr-gcc
 * has no other); the host builds the same sources twice, with float (to be
 * bit-comparable with the board) and with SS_REAL_DOUBLE=1.
 */
#ifndef SS_CONFIG_H
#define SS_CONFIG_H

#ifndef SS_NO_SYSTEM_HEADERS /* the host's cffi parser reads these headers without libc */
#include <stdint.h>
#endif

#if defined(SS_REAL_DOUBLE) && SS_REAL_DOUBLE
typedef double ss_real;
#else
typedef float ss_real;
#endif

/* Largest number of inertias in one chain. Every array of the model is this
 * long, so it sets the RAM the model takes (about 40 bytes per DOF on AVR). */
#ifndef SS_MAX_DOF
#ifdef __AVR__
#define SS_MAX_DOF 8
#else
#define SS_MAX_DOF 64
#endif
#endif

/* Intervals of the tabulated Stribeck curve and the speed range it covers in
 * units of the Stribeck speed. Beyond the range the curve is flat at the exact
 * value of its end point. The chord error is below dx^2/8 * max|f''|
 * (dx = SPAN/N in units of w_s): 0.8 % of (mu_s - mu_c) for the exponential
 * law, 1.6 % for the Gaussian. */
#ifndef SS_FRIC_TABLE_N
#define SS_FRIC_TABLE_N 32
#endif
#define SS_FRIC_TABLE_SPAN 8

/* Points of a piecewise-linear friction curve. */
#define SS_PWL_MAX 8

/* Sizes the host reads through the binding (macros vanish in preprocessing). */
enum ss_limits {
    SS_LIMIT_MAX_DOF = SS_MAX_DOF,
    SS_LIMIT_TABLE_N = SS_FRIC_TABLE_N,
    SS_LIMIT_PWL_MAX = SS_PWL_MAX,
    SS_LIMIT_NX = 2 * SS_MAX_DOF + 4
};

#endif
