#include "ss_friction.h"
#include "ss_check.h"
#include "ss_math.h"

static ss_real stribeck_formula(const ss_fric_params *p, ss_real w_abs)
{
    ss_real x = w_abs / p->w_s;
    ss_real e = (p->delta == SS_R(1.0)) ? x : SS_POW(x, p->delta);
    return p->mu_c + (p->mu_s - p->mu_c) * SS_EXP(-e);
}

int ss_fric_validate(const ss_fric_params *p, ss_fault *fault)
{
    uint8_t i;
    SS_CHECK(fault, p->law, SS_FRIC_COULOMB, SS_FRIC_ELASTOPLASTIC, SS_E_ENUM, SS_F_FRIC_LAW, 0);
    SS_CHECK(fault, p->mu_v, 0, 10, SS_E_FRICTION, SS_F_FRIC_MU_V, 0);
    switch (p->law) {
    case SS_FRIC_VISCOUS:
        break;
    case SS_FRIC_PIECEWISE:
        SS_CHECK(fault, p->n_points, 2, SS_PWL_MAX, SS_E_FRICTION, SS_F_FRIC_N_POINTS, 0);
        SS_CHECK(fault, p->pw_w[0], 0, 0, SS_E_FRICTION, SS_F_FRIC_PW_W, 0);
        for (i = 0; i < p->n_points; i++) {
            if (i > 0) /* strictly ascending speeds */
                SS_CHECK(fault, p->pw_w[i], p->pw_w[i - 1] + SS_R(1e-6), SS_R(1e4), SS_E_FRICTION,
                         SS_F_FRIC_PW_W, i);
            SS_CHECK(fault, p->pw_mu[i], 0, 2, SS_E_FRICTION, SS_F_FRIC_PW_MU, i);
        }
        break;
    default: /* Coulomb, Stribeck, LuGre, elasto-plastic */
        SS_CHECK(fault, p->mu_s, 0, 2, SS_E_FRICTION, SS_F_FRIC_MU_S, 0);
        SS_CHECK(fault, p->mu_c, (p->law == SS_FRIC_LUGRE) ? SS_R(1e-4) : 0, 2, SS_E_FRICTION,
                 SS_F_FRIC_MU_C, 0);
        if (p->law == SS_FRIC_COULOMB)
            break;
        SS_CHECK(fault, p->w_s, SS_R(1e-4), SS_R(1e3), SS_E_FRICTION, SS_F_FRIC_W_S, 0);
        SS_CHECK(fault, p->delta, SS_R(0.5), 4, SS_E_FRICTION, SS_F_FRIC_DELTA, 0);
        if (p->law == SS_FRIC_LUGRE || p->law == SS_FRIC_ELASTOPLASTIC) {
            SS_CHECK(fault, p->sigma0, SS_R(1e-3), SS_R(1e7), SS_E_FRICTION, SS_F_FRIC_SIGMA0, 0);
            SS_CHECK(fault, p->sigma1, 0, SS_R(1e4), SS_E_FRICTION, SS_F_FRIC_SIGMA1, 0);
        }
        break;
    }
    return SS_OK;
}

int ss_fric_init(ss_fric *f, const ss_fric_params *p, ss_fault *fault)
{
    uint8_t i;
    int rc = ss_fric_validate(p, fault);
    if (rc != SS_OK)
        return rc;
    f->law = p->law;
    f->n_points = p->n_points;
    f->mu_v = p->mu_v;
    f->has_mu_v = (p->mu_v != 0);
    f->mu_c = p->mu_c;
    f->sigma0 = p->sigma0;
    f->sigma1 = p->sigma1;
    switch (p->law) {
    case SS_FRIC_VISCOUS:
        f->mu_static = 0;
        f->mu_c = 0;
        break;
    case SS_FRIC_COULOMB:
        f->mu_static = p->mu_s;
        break;
    case SS_FRIC_PIECEWISE:
        for (i = 0; i < p->n_points; i++) {
            f->pw_w[i] = p->pw_w[i];
            f->pw_mu[i] = p->pw_mu[i];
            f->pw_slope[i] = (i + 1 < p->n_points)
                                 ? (p->pw_mu[i + 1] - p->pw_mu[i]) / (p->pw_w[i + 1] - p->pw_w[i])
                                 : 0;
        }
        f->mu_static = p->pw_mu[0];
        f->w_end = p->pw_w[p->n_points - 1];
        f->mu_end = p->pw_mu[p->n_points - 1];
        break;
    default: /* Stribeck, LuGre, elasto-plastic: tabulate the curve once */
        /* interval i of x = w * inv_dw is the chord a[i] + b[i] x of the curve,
         * so that a look-up costs one conversion, one multiply and one add */
        f->w_end = SS_FRIC_TABLE_SPAN * p->w_s;
        f->inv_dw = SS_FRIC_TABLE_N / f->w_end;
        {
            ss_real lo = p->mu_s, hi;
            for (i = 0; i < SS_FRIC_TABLE_N; i++) {
                hi = stribeck_formula(p, (ss_real)(i + 1) / f->inv_dw);
                f->tab_b[i] = hi - lo;
                f->tab_a[i] = lo - (ss_real)i * f->tab_b[i];
                lo = hi;
            }
            f->mu_end = lo;
        }
        f->mu_static = p->mu_s;
        break;
    }
    return SS_OK;
}

ss_real ss_fric_curve(const ss_fric *f, ss_real w_abs)
{
    switch (f->law) {
    case SS_FRIC_COULOMB:
        return f->mu_c;
    case SS_FRIC_VISCOUS:
        return 0;
    case SS_FRIC_PIECEWISE: {
        uint8_t i;
        if (w_abs >= f->w_end)
            return f->mu_end;
        for (i = 1; w_abs >= f->pw_w[i]; i++)
            ;
        return f->pw_mu[i - 1] + (w_abs - f->pw_w[i - 1]) * f->pw_slope[i - 1];
    }
    default: {
        ss_real x;
        uint8_t i;
        if (!SS_ABS_GT(f->w_end, w_abs)) /* w_abs >= w_end */
            return f->mu_end;
        x = w_abs * f->inv_dw;
        i = (uint8_t)x;
        if (i >= SS_FRIC_TABLE_N) /* x rounds up to N just below w_end */
            return f->mu_end;
        return f->tab_a[i] + f->tab_b[i] * x;
    }
    }
}

ss_real ss_fric_mu(const ss_fric *f, ss_real w)
{
    if (w > 0)
        return ss_fric_curve(f, w) + f->mu_v * w;
    if (w < 0)
        return -ss_fric_curve(f, -w) + f->mu_v * w;
    return 0;
}

ss_real ss_fric_mu_tanh(const ss_fric *f, ss_real w, ss_real eps)
{
    return SS_TANH(w / eps) * ss_fric_curve(f, SS_FABS(w)) + f->mu_v * w;
}

ss_real ss_fric_lugre(const ss_fric *f, ss_real w, ss_real z, ss_real *dz)
{
    ss_real w_abs = SS_FABS(w);
    ss_real g = ss_fric_curve(f, w_abs);
    ss_real d = w - f->sigma0 * w_abs * z / g;
    *dz = d;
    return f->sigma0 * z + f->sigma1 * d + f->mu_v * w;
}

ss_real ss_fric_elastoplastic(const ss_fric *f, ss_real w, ss_real z, ss_real *dz)
{
    ss_real limit = ss_fric_curve(f, SS_FABS(w));
    ss_real t = f->sigma0 * z;
    ss_real share = SS_FABS(t) < limit ? 1 - SS_FABS(t) / limit : 0;
    uint8_t loading = t * w > 0;
    /* sliding: at the limit and still loading in the direction of z */
    *dz = (share == 0 && loading) ? 0 : w;
    /* the damping acts on the elastic part of the motion: all of it when
     * unloading, a share that vanishes towards the limit when loading, so that
     * a slip just inside the limit (rounding at the clamp, or a limit that rises
     * as the slip slows) carries no viscous term */
    return t + f->sigma1 * (loading ? share * w : w) + f->mu_v * w;
}

ss_real ss_fric_mu_formula(const ss_fric_params *p, ss_real w)
{
    ss_real w_abs = SS_FABS(w);
    ss_real s = (w > 0) ? 1 : ((w < 0) ? -1 : 0);
    ss_real k;
    uint8_t i;
    switch (p->law) {
    case SS_FRIC_COULOMB:
        k = p->mu_c;
        break;
    case SS_FRIC_VISCOUS:
        k = 0;
        break;
    case SS_FRIC_PIECEWISE:
        k = p->pw_mu[p->n_points - 1];
        for (i = 1; i < p->n_points; i++)
            if (w_abs < p->pw_w[i]) {
                k = p->pw_mu[i - 1] + (p->pw_mu[i] - p->pw_mu[i - 1]) * (w_abs - p->pw_w[i - 1]) /
                                          (p->pw_w[i] - p->pw_w[i - 1]);
                break;
            }
        break;
    default: /* Stribeck; LuGre and elasto-plastic in steady sliding equal it */
        k = stribeck_formula(p, w_abs);
        break;
    }
    return s * k + p->mu_v * w;
}

void ss_fric_defaults(ss_fric_params *p, uint8_t law)
{
    uint8_t i;
    for (i = 0; i < SS_PWL_MAX; i++) {
        p->pw_w[i] = 0;
        p->pw_mu[i] = 0;
    }
    /* Representative dry steel-on-brake-pad values; the reference rig's own
     * friction parameters are not available (see docs/parameters.md). */
    p->law = law;
    p->mu_s = SS_R(0.5);
    p->mu_c = SS_R(0.25);
    p->w_s = SS_R(6.0);
    p->delta = SS_R(1.0);
    p->mu_v = SS_R(0.0);
    p->sigma0 = SS_R(2000.0);
    p->sigma1 = SS_R(3.0);
    /* A four-point static/dynamic table shaped like the Stribeck curve. */
    p->n_points = 4;
    p->pw_w[1] = SS_R(2.0);
    p->pw_w[2] = SS_R(6.0);
    p->pw_w[3] = SS_R(15.0);
    p->pw_mu[0] = SS_R(0.5);
    p->pw_mu[1] = SS_R(0.43);
    p->pw_mu[2] = SS_R(0.34);
    p->pw_mu[3] = SS_R(0.27);
    if (law == SS_FRIC_COULOMB)
        p->mu_s = SS_R(0.3);
}
