/* Friction laws as pure functions of the slip speed w (rad/s) of the friction
 * body. They return a dimensionless coefficient mu; the model turns it into a
 * torque as r_eff * mu * F_normal (brake: pad radius x normal force; bit: bit
 * radius x weight on bit).
 *
 * A law is described by ss_fric_params (what a user sets) and compiled into
 * ss_fric (coefficients and tables precomputed once, so the per-step cost on
 * the AVR has no exp()).
 */
#ifndef SS_FRICTION_H
#define SS_FRICTION_H

#include "ss_config.h"
#include "ss_error.h"

typedef enum {
    SS_FRIC_COULOMB = 0,   /* mu_s at rest, mu_c sliding */
    SS_FRIC_VISCOUS = 1,   /* mu_v * w only, no static friction */
    SS_FRIC_STRIBECK = 2,  /* mu_c + (mu_s - mu_c) exp(-(|w|/w_s)^delta) */
    SS_FRIC_PIECEWISE = 3, /* linear between (pw_w[i], pw_mu[i]), flat after the last */
    SS_FRIC_LUGRE = 4,     /* LuGre bristle model with the Stribeck curve as g(w) */
    SS_FRIC_ELASTOPLASTIC = 5 /* elastic pre-sliding up to the Stribeck curve, then plastic
                                 (a reset integrator, Haessig & Friedland 1991) */
} ss_fric_law;

/* Laws with a contact (bristle) state in the model instead of the stick switch. */
#define SS_FRIC_HAS_STATE(law) ((law) >= SS_FRIC_LUGRE)

typedef struct {
    uint8_t law;               /* ss_fric_law */
    uint8_t n_points;          /* piecewise: points used, 2..SS_PWL_MAX */
    ss_real mu_s;              /* static coefficient, - */
    ss_real mu_c;              /* kinetic (Coulomb) coefficient, - */
    ss_real w_s;               /* Stribeck speed, rad/s */
    ss_real delta;             /* Stribeck exponent, - (1: exponential decay, 2: Gaussian) */
    ss_real mu_v;              /* viscous coefficient, s/rad; added to every law (LuGre's sigma2) */
    ss_real pw_w[SS_PWL_MAX];  /* piecewise: slip speeds, rad/s, pw_w[0] = 0, ascending */
    ss_real pw_mu[SS_PWL_MAX]; /* piecewise: mu at those speeds; pw_mu[0] is the static value */
    ss_real sigma0;            /* LuGre / elasto-plastic contact stiffness, 1/rad */
    ss_real sigma1;            /* LuGre / elasto-plastic contact damping, s/rad */
} ss_fric_params;

typedef struct {
    uint8_t law;
    uint8_t n_points;
    uint8_t has_mu_v;  /* mu_v != 0 */
    ss_real mu_static; /* curve value at rest: the static limit */
    ss_real mu_c;
    ss_real mu_v;
    ss_real inv_dw;    /* table: intervals per rad/s */
    ss_real w_end;     /* table or piecewise: curve is flat beyond this speed */
    ss_real mu_end;
    ss_real sigma0, sigma1;
    ss_real tab_a[SS_FRIC_TABLE_N]; /* Stribeck/LuGre: mu = tab_a[i] + tab_b[i] * w * inv_dw */
    ss_real tab_b[SS_FRIC_TABLE_N]; /* on interval i = floor(w * inv_dw) */
    ss_real pw_w[SS_PWL_MAX];
    ss_real pw_mu[SS_PWL_MAX];
    ss_real pw_slope[SS_PWL_MAX];
} ss_fric;

/* Check p: SS_OK or SS_E_FRICTION / SS_E_ENUM with the field in fault. */
int ss_fric_validate(const ss_fric_params *p, ss_fault *fault);

/* Validate p and compile it into f. On error f is untouched. */
int ss_fric_init(ss_fric *f, const ss_fric_params *p, ss_fault *fault);

/* The sliding curve mu_k(|w|) >= 0 (no sign, no viscous term). */
ss_real ss_fric_curve(const ss_fric *f, ss_real w_abs);

/* Signed sliding coefficient: sign(w) mu_k(|w|) + mu_v w. Zero at w = 0 (at
 * rest the model decides stick or break-away). Not for LuGre. */
ss_real ss_fric_mu(const ss_fric *f, ss_real w);

/* Smoothed variant: tanh(w/eps) mu_k(|w|) + mu_v w (no sticking at all). */
ss_real ss_fric_mu_tanh(const ss_fric *f, ss_real w, ss_real eps);

/* LuGre: coefficient for slip speed w and bristle deflection z (rad); writes
 * dz/dt to *dz. */
ss_real ss_fric_lugre(const ss_fric *f, ss_real w, ss_real z, ss_real *dz);

/* Elasto-plastic: coefficient for slip speed w and contact deflection z
 * (rad); writes dz/dt to *dz: w while the contact is elastic (sigma0 |z| below
 * the Stribeck curve at |w|, or w unloading it), 0 while it slides. The model
 * keeps sigma0 |z| at or below the curve. */
ss_real ss_fric_elastoplastic(const ss_fric *f, ss_real w, ss_real z, ss_real *dz);

/* The exact formula of the law (with exp/pow), for tests and reference use.
 * For LuGre it is the steady-state (z at equilibrium) value. */
ss_real ss_fric_mu_formula(const ss_fric_params *p, ss_real w);

/* Defaults: a representative brake pad (see ss_params.c for sources). */
void ss_fric_defaults(ss_fric_params *p, uint8_t law);

#endif
