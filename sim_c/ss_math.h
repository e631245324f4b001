/* Internal: math functions for the chosen scalar type. Not part of the API. */
#ifndef SS_MATH_H
#define SS_MATH_H

#include <math.h>
#include "ss_config.h"

#if defined(SS_REAL_DOUBLE) && SS_REAL_DOUBLE
#define SS_EXP(x) exp(x)
#define SS_POW(x, y) pow((x), (y))
#define SS_SQRT(x) sqrt(x)
#define SS_FABS(x) fabs(x)
#define SS_TANH(x) tanh(x)
#define SS_FLOOR(x) floor(x)
#define SS_R(x) (x)
#else
#define SS_EXP(x) expf(x)
#define SS_POW(x, y) powf((x), (y))
#define SS_SQRT(x) sqrtf(x)
#define SS_FABS(x) fabsf(x)
#define SS_TANH(x) tanhf(x)
#define SS_FLOOR(x) floorf(x)
#define SS_R(x) ((float)(x))
#endif

#define SS_TWO_PI SS_R(6.28318530717958647692)

/* Sign and magnitude tests. avr-libc's float comparison is a call of about 70
 * cycles; on the float bit pattern the same answer costs a few. Identical to
 * the plain comparisons for every non-NaN value, -0 included. */
#if defined(SS_REAL_DOUBLE) && SS_REAL_DOUBLE
#define SS_POS(x) ((x) > 0)
#define SS_NEG(x) ((x) < 0)
#define SS_ABS_GT(x, y) (fabs(x) > (y))
#else
#include <string.h>
static inline uint32_t ss_bits(float x)
{
    uint32_t u;
    memcpy(&u, &x, sizeof u);
    return u;
}
#define SS_POS(x) (ss_bits(x) - 1u < 0x7fffffffu)      /* 0 < x: sign clear, not +0 */
#define SS_NEG(x) (ss_bits(x) > 0x80000000u)           /* x < 0: sign set, not -0 */
#define SS_ABS_GT(x, y) ((ss_bits(x) & 0x7fffffffu) > ss_bits(y)) /* |x| > y, y >= 0 */
#endif

#endif
