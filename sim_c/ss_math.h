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

#endif
