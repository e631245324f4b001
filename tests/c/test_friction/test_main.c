/* Friction laws against their formulas, and LuGre's dynamic behaviour. */
#include <math.h>
#include "sim.h"
#include "unity.h"

void setUp(void) {}
void tearDown(void) {}

/* Speeds at which every law is checked, rad/s (both directions). */
static const float speeds[] = {0.0f, 0.05f, 0.5f, 1.3f, 2.0f, 4.7f, 6.0f, 11.0f, 29.0f, 60.0f};
#define N_SPEEDS (sizeof speeds / sizeof speeds[0])

static ss_fric compile(const ss_fric_params *p)
{
    ss_fric f;
    ss_fault fault;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_fric_init(&f, p, &fault));
    return f;
}

/* Independent formula, written out here: mu_c + (mu_s - mu_c) exp(-(|w|/w_s)^delta). */
static double stribeck(const ss_fric_params *p, double w)
{
    double a = fabs(w);
    double s = (w > 0) - (w < 0);
    return s * (p->mu_c + (p->mu_s - p->mu_c) * exp(-pow(a / p->w_s, p->delta))) + p->mu_v * w;
}

static void test_coulomb_is_constant_with_static_limit(void)
{
    ss_fric_params p;
    ss_fric f;
    unsigned i;
    ss_fric_defaults(&p, SS_FRIC_COULOMB);
    p.mu_s = 0.4f;
    p.mu_c = 0.3f;
    f = compile(&p);
    TEST_ASSERT_FLOAT_WITHIN(1e-7f, 0.4f, f.mu_static);
    for (i = 1; i < N_SPEEDS; i++) {
        TEST_ASSERT_FLOAT_WITHIN(1e-7f, 0.3f, ss_fric_mu(&f, speeds[i]));
        TEST_ASSERT_FLOAT_WITHIN(1e-7f, -0.3f, ss_fric_mu(&f, -speeds[i]));
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-7f, 0.0f, ss_fric_mu(&f, 0.0f));
}

static void test_viscous_is_linear_without_static_friction(void)
{
    ss_fric_params p;
    ss_fric f;
    unsigned i;
    ss_fric_defaults(&p, SS_FRIC_VISCOUS);
    p.mu_v = 0.02f;
    f = compile(&p);
    TEST_ASSERT_FLOAT_WITHIN(1e-9f, 0.0f, f.mu_static);
    for (i = 0; i < N_SPEEDS; i++)
        TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.02f * speeds[i], ss_fric_mu(&f, speeds[i]));
}

static void check_stribeck(float delta)
{
    ss_fric_params p;
    ss_fric f;
    unsigned i;
    /* table error bound (ss_config.h): dx^2/8 max|f''| of (mu_s - mu_c) */
    float dx = (float)SS_FRIC_TABLE_SPAN / SS_FRIC_TABLE_N;
    float tol = (float)(dx * dx / 8 * (delta == 1.0f ? 1.0f : 2.0f) * 0.25f) + 1e-6f;
    ss_fric_defaults(&p, SS_FRIC_STRIBECK);
    p.delta = delta;
    p.mu_v = 0.001f;
    f = compile(&p);
    TEST_ASSERT_FLOAT_WITHIN(1e-7f, p.mu_s, f.mu_static);
    for (i = 1; i < N_SPEEDS; i++) {
        TEST_ASSERT_FLOAT_WITHIN(tol, (float)stribeck(&p, speeds[i]), ss_fric_mu(&f, speeds[i]));
        TEST_ASSERT_FLOAT_WITHIN(tol, (float)stribeck(&p, -speeds[i]), ss_fric_mu(&f, -speeds[i]));
        TEST_ASSERT_FLOAT_WITHIN(1e-6f, (float)stribeck(&p, speeds[i]),
                                 ss_fric_mu_formula(&p, speeds[i]));
    }
}

static void test_stribeck_exponential_matches_formula(void) { check_stribeck(1.0f); }
static void test_stribeck_gaussian_matches_formula(void) { check_stribeck(2.0f); }

static void test_piecewise_matches_its_points_and_interpolates(void)
{
    ss_fric_params p;
    ss_fric f;
    uint8_t i;
    ss_fric_defaults(&p, SS_FRIC_PIECEWISE);
    f = compile(&p);
    TEST_ASSERT_FLOAT_WITHIN(1e-7f, p.pw_mu[0], f.mu_static);
    for (i = 1; i < p.n_points; i++) {
        float mid = 0.5f * (p.pw_w[i - 1] + p.pw_w[i]);
        TEST_ASSERT_FLOAT_WITHIN(1e-6f, p.pw_mu[i], ss_fric_mu(&f, p.pw_w[i]));
        TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.5f * (p.pw_mu[i - 1] + p.pw_mu[i]), ss_fric_mu(&f, mid));
        TEST_ASSERT_FLOAT_WITHIN(1e-6f, -0.5f * (p.pw_mu[i - 1] + p.pw_mu[i]), ss_fric_mu(&f, -mid));
    }
    /* flat beyond the last point */
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, p.pw_mu[p.n_points - 1], ss_fric_mu(&f, 100.0f));
}

static void test_tanh_variant_is_smooth_through_zero(void)
{
    ss_fric_params p;
    ss_fric f;
    ss_fric_defaults(&p, SS_FRIC_STRIBECK);
    f = compile(&p);
    TEST_ASSERT_FLOAT_WITHIN(1e-7f, 0.0f, ss_fric_mu_tanh(&f, 0.0f, 0.01f));
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, (float)(tanh(0.5) * p.mu_s), ss_fric_mu_tanh(&f, 0.005f, 0.01f));
    TEST_ASSERT_FLOAT_WITHIN(3e-3f, (float)stribeck(&p, 3.0), ss_fric_mu_tanh(&f, 3.0f, 0.01f));
}

/* Drive the LuGre bristle state along a speed history with small Euler steps. */
static float lugre_run(const ss_fric *f, ss_real *z, float w0, float w1, float t_end, float *mu_mid)
{
    float h = 1e-5f, t = 0, mu = 0;
    ss_real dz;
    uint32_t i, n = (uint32_t)(t_end / h);
    for (i = 0; i < n; i++, t += h) {
        float w = w0 + (w1 - w0) * t / t_end;
        mu = ss_fric_lugre(f, w, *z, &dz);
        *z += h * dz;
        if (i == n / 2)
            *mu_mid = mu;
    }
    return mu;
}

static void test_lugre_hysteresis_between_acceleration_and_deceleration(void)
{
    ss_fric_params p;
    ss_fric f;
    ss_real z = 0;
    float up = 0, down = 0;
    ss_fric_defaults(&p, SS_FRIC_LUGRE);
    p.sigma0 = 200.0f; /* soft bristles make the lag visible */
    p.sigma1 = 0.0f;
    f = compile(&p);
    /* sweep 0.2 -> 3 rad/s and back in 4 ms each; compare at the midpoint 1.6 rad/s */
    lugre_run(&f, &z, 0.2f, 0.2f, 0.05f, &up);
    lugre_run(&f, &z, 0.2f, 3.0f, 0.004f, &up);
    lugre_run(&f, &z, 3.0f, 0.2f, 0.004f, &down);
    /* the bristle state lags the falling Stribeck curve: friction is higher
     * while accelerating than while decelerating through the same speed */
    TEST_ASSERT_TRUE(up - down > 0.01f);
    TEST_ASSERT_TRUE(up > (float)stribeck(&p, 1.6) && down < (float)stribeck(&p, 1.6));
}

static void test_lugre_presliding_is_elastic_below_static_limit(void)
{
    ss_fric_params p;
    ss_fric f;
    ss_real z = 0, dz;
    float mu = 0, mid;
    ss_fric_defaults(&p, SS_FRIC_LUGRE);
    p.sigma1 = 0.0f;
    f = compile(&p);
    /* a tiny creep displacement x << mu_s / sigma0: friction = sigma0 * x (a spring) */
    mu = lugre_run(&f, &z, 1e-4f, 1e-4f, 0.05f, &mid); /* 5e-6 rad of pre-sliding */
    TEST_ASSERT_FLOAT_WITHIN(0.03f * p.sigma0 * 5e-6f, p.sigma0 * 5e-6f, mu);
    TEST_ASSERT_FLOAT_WITHIN(0.03f * 5e-6f, 5e-6f, z);
    TEST_ASSERT_TRUE(mu < p.mu_s);
    /* in steady sliding it settles on the Stribeck curve */
    z = 0;
    mu = lugre_run(&f, &z, 2.0f, 2.0f, 0.05f, &mid);
    TEST_ASSERT_FLOAT_WITHIN(5e-3f, (float)stribeck(&p, 2.0), ss_fric_lugre(&f, 2.0f, z, &dz));
}

static void test_bad_friction_parameters_are_rejected(void)
{
    ss_fric_params p;
    ss_fric f;
    ss_fault fault;
    ss_fric_defaults(&p, SS_FRIC_STRIBECK);
    p.w_s = 0;
    TEST_ASSERT_EQUAL_INT(SS_E_FRICTION, ss_fric_init(&f, &p, &fault));
    TEST_ASSERT_EQUAL_INT(SS_F_FRIC_W_S, fault.field);
    ss_fric_defaults(&p, SS_FRIC_PIECEWISE);
    p.pw_w[2] = p.pw_w[1]; /* not ascending */
    TEST_ASSERT_EQUAL_INT(SS_E_FRICTION, ss_fric_init(&f, &p, &fault));
    TEST_ASSERT_EQUAL_INT(SS_F_FRIC_PW_W, fault.field);
    TEST_ASSERT_EQUAL_INT(2, fault.index);
    p.law = 9;
    TEST_ASSERT_EQUAL_INT(SS_E_ENUM, ss_fric_init(&f, &p, &fault));
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_coulomb_is_constant_with_static_limit);
    RUN_TEST(test_viscous_is_linear_without_static_friction);
    RUN_TEST(test_stribeck_exponential_matches_formula);
    RUN_TEST(test_stribeck_gaussian_matches_formula);
    RUN_TEST(test_piecewise_matches_its_points_and_interpolates);
    RUN_TEST(test_tanh_variant_is_smooth_through_zero);
    RUN_TEST(test_lugre_hysteresis_between_acceleration_and_deceleration);
    RUN_TEST(test_lugre_presliding_is_elastic_below_static_limit);
    RUN_TEST(test_bad_friction_parameters_are_rejected);
    return UNITY_END();
}
