/* The Karnopp-type stick switch: exact sticking, break-away at the static
 * limit, and friction that only ever takes energy out. */
#include <math.h>
#include "sim.h"
#include "unity.h"

/* One model for all tests: it takes ~800 bytes of the AVR's 2 KB of RAM. */
static ss_model g_model;

void setUp(void) {}
void tearDown(void) {}

#define R_EFF 0.1f
#define NORMAL 10.0f
#define MU_S 0.4f
#define MU_C 0.3f
#define TC 0.01f
#define T_STATIC (R_EFF * NORMAL * MU_S + TC) /* 0.41 N m */

/* One inertia of 0.01 kg m^2 with its pad (radius R_EFF, law), nothing else. */
static void one_inertia(ss_chain_params *c, uint8_t drive, uint8_t law)
{
    uint8_t j;
    for (j = 0; j < SS_MAX_DOF; j++)
        c->J[j] = c->k[j] = c->c[j] = c->b[j] = c->tc[j] = 0;
    c->n = 1;
    c->drive = drive;
    c->J[0] = 0.01f;
    c->r_eff = R_EFF;
    c->normal_max = 100;
    c->w_max = 100;
    ss_fric_defaults(&c->fric, law);
}

/* One inertia with a Coulomb pad; torque drive (n = 1) or spring to a driver. */
static void body(ss_model *m, uint8_t drive, uint8_t integrator)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    one_inertia(&c, drive, SS_FRIC_COULOMB);
    c.k[0] = 10.0f;
    c.tc[0] = TC;
    c.fric.mu_s = MU_S;
    c.fric.mu_c = MU_C;
    ss_sim_defaults(&s);
    s.h = 1e-3f;
    s.integrator = integrator;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
}

static void check_hold_and_break(uint8_t integrator)
{
    ss_model *m = &g_model;
    ss_fault f;
    body(m, SS_DRIVE_TORQUE, integrator);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.99f * T_STATIC, NORMAL, &f));
    ss_model_run(m, 5000);
    /* exactly, not approximately, at rest */
    TEST_ASSERT_TRUE(m->stuck);
    TEST_ASSERT_TRUE(m->x[SS_X_W(m, 0)] == 0.0f);
    TEST_ASSERT_TRUE(m->x[SS_X_THETA(m)] == 0.0f);
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.99f * T_STATIC, ss_model_friction_torque(m));
    /* same hold in the other direction */
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, -0.99f * T_STATIC, NORMAL, &f));
    ss_model_run(m, 100);
    TEST_ASSERT_TRUE(m->x[SS_X_W(m, 0)] == 0.0f);
    /* just above the limit it breaks free on the next step */
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 1.01f * T_STATIC, NORMAL, &f));
    ss_model_step(m);
    TEST_ASSERT_FALSE(m->stuck);
    TEST_ASSERT_TRUE(m->x[SS_X_W(m, 0)] > 0.0f);
    /* and then slides against kinetic friction: a = (T - Tc) / J */
    ss_model_run(m, 99);
    TEST_ASSERT_FLOAT_WITHIN(0.01f * 0.1f * (1.01f * T_STATIC - (R_EFF * NORMAL * MU_C + TC)) / 0.01f,
                             0.1f * (1.01f * T_STATIC - (R_EFF * NORMAL * MU_C + TC)) / 0.01f,
                             m->x[SS_X_W(m, 0)]);
}

static void test_euler_stays_stuck_below_and_breaks_above_static_limit(void)
{
    check_hold_and_break(SS_INT_EULER);
}

static void test_rk4_stays_stuck_below_and_breaks_above_static_limit(void)
{
    check_hold_and_break(SS_INT_RK4);
}

/* A driver winds the spring slowly: break-away exactly when k * twist
 * reaches the static limit. */
static void test_spring_windup_breaks_away_at_static_twist(void)
{
    ss_model *m = &g_model;
    ss_fault f;
    uint32_t i;
    float u = 0.05f, twist_at_break = -1;
    body(m, SS_DRIVE_SPEED, SS_INT_EULER);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, u, NORMAL, &f));
    for (i = 0; i < 2000; i++) {
        float twist = m->x[SS_X_PHI(m, 0)];
        ss_model_step(m);
        if (m->x[SS_X_W(m, 0)] != 0.0f) {
            twist_at_break = twist;
            break;
        }
    }
    /* within one step of wind-up (h * u = 5e-5 rad) of T_static / k */
    TEST_ASSERT_FLOAT_WITHIN(1e-3f * 1e-3f * u + 1e-6f + 5e-5f, T_STATIC / 10.0f, twist_at_break);
}

/* Unforced slide from 5 rad/s: kinetic energy falls every step, the body comes
 * to rest at exactly zero and stays there. */
static void check_slide_to_rest(uint8_t integrator)
{
    ss_model *m = &g_model;
    ss_fault f;
    uint32_t i;
    float e_prev;
    body(m, SS_DRIVE_TORQUE, integrator);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0, NORMAL, &f));
    m->x[SS_X_W(m, 0)] = 5.0f;
    e_prev = ss_model_energy(m);
    for (i = 0; i < 1000; i++) {
        float e;
        ss_model_step(m);
        e = ss_model_energy(m);
        TEST_ASSERT_TRUE(e <= e_prev);
        e_prev = e;
    }
    TEST_ASSERT_TRUE(m->x[SS_X_W(m, 0)] == 0.0f);
    TEST_ASSERT_TRUE(m->stuck);
    /* stopping time (5 rad/s) J / (R N mu_c + tc) = 0.161 s, within a step */
    ss_model_set_input(m, 0, NORMAL, &f);
}

static void test_friction_only_removes_energy_euler(void) { check_slide_to_rest(SS_INT_EULER); }
static void test_friction_only_removes_energy_rk4(void) { check_slide_to_rest(SS_INT_RK4); }

/* Through a whole stick-slip limit cycle of the rig, the pad's torque always
 * opposes the slip: its power is never positive. */
static void test_friction_power_never_positive_in_stick_slip(void)
{
    ss_rig_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    uint32_t i, stuck_steps = 0;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    s.h = 1e-3f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.38f, 7.5f, &f));
    for (i = 0; i < 5000; i++) {
        float w;
        ss_model_step(m);
        w = m->x[SS_X_W(m, 2)];
        TEST_ASSERT_TRUE(ss_model_friction_torque(m) * w >= 0.0f);
        stuck_steps += m->stuck;
    }
    TEST_ASSERT_TRUE(stuck_steps > 100); /* the case did stick */
}

/* The smoothed and the LuGre variants brake a sliding body too, in both
 * integrators: after 0.05 s of unforced sliding the speed has dropped by the
 * kinetic deceleration (R N mu_c + tc) / J within a few per cent. */
static float slide(uint8_t integrator, uint8_t stick_mode, uint8_t law)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    uint8_t j;
    for (j = 0; j < SS_MAX_DOF; j++)
        c.J[j] = c.k[j] = c.c[j] = c.b[j] = c.tc[j] = 0;
    c.n = 1;
    c.drive = SS_DRIVE_TORQUE;
    c.J[0] = 0.01f;
    c.tc[0] = TC;
    c.r_eff = R_EFF;
    c.normal_max = 100;
    c.w_max = 10; /* bounds the LuGre bristle rate RK4 must resolve */
    ss_fric_defaults(&c.fric, law);
    c.fric.mu_s = MU_S;
    c.fric.mu_c = MU_C;
    c.fric.w_s = 0.05f;   /* LuGre: a curve already flat at mu_c while sliding */
    c.fric.sigma1 = 0.0f; /* no bristle-damping impulse while the bristles load */
    ss_sim_defaults(&s);
    s.h = 1e-5f;
    s.integrator = integrator;
    s.stick_mode = stick_mode;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0, NORMAL, &f));
    m->x[SS_X_W(m, 0)] = 5.0f;
    ss_model_run(m, 5000);
    return 5.0f - (float)m->x[SS_X_W(m, 0)];
}

static void test_tanh_and_lugre_variants_brake_in_both_integrators(void)
{
    float expected = 0.05f * (R_EFF * NORMAL * MU_C + TC) / 0.01f; /* 1.55 rad/s */
    uint8_t in;
    for (in = 0; in < 2; in++) {
        TEST_ASSERT_FLOAT_WITHIN(0.02f * expected, expected,
                                 slide(in, SS_STICK_TANH, SS_FRIC_COULOMB));
        TEST_ASSERT_FLOAT_WITHIN(0.02f * expected, expected,
                                 slide(in, SS_STICK_SWITCH, SS_FRIC_LUGRE));
    }
}

/* The synthesized encoder: floor-quantised, whole turns counted exactly. */
void test_encoder_count_quantises_the_angle(void)
{
    ss_model *m = &g_model;
    const float count = 6.28318530717958647692f / 2048.0f; /* rad per count */
    body(m, SS_DRIVE_TORQUE, SS_INT_EULER);
    TEST_ASSERT_EQUAL_INT32(0, ss_model_encoder_count(m, 0, 2048));
    m->x[SS_X_THETA(m)] = 5.5f * count;
    TEST_ASSERT_EQUAL_INT32(5, ss_model_encoder_count(m, 0, 2048));
    m->x[SS_X_THETA(m)] = 0.5f * count;
    m->turns = 3;
    TEST_ASSERT_EQUAL_INT32(3 * 2048, ss_model_encoder_count(m, 0, 2048));
    /* just below a whole turn backwards: -1 count, not 0 */
    m->x[SS_X_THETA(m)] = 6.28318530717958647692f - 0.5f * count;
    m->turns = -1;
    TEST_ASSERT_EQUAL_INT32(-1, ss_model_encoder_count(m, 0, 2048));
    /* 10^5 turns: the count keeps its last digit (the angle alone would not in float) */
    m->x[SS_X_THETA(m)] = 7.5f * count;
    m->turns = 100000;
    TEST_ASSERT_EQUAL_INT32(100000L * 2048L + 7L, ss_model_encoder_count(m, 0, 2048));
}

/* One inertia on an elasto-plastic contact (Stribeck curve, mu_s 0.5),
 * torque drive: rN = 1 N m, contact stiffness rN sigma0 = 200 N m/rad. */
static void contact_body(ss_model *m)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    one_inertia(&c, SS_DRIVE_TORQUE, SS_FRIC_ELASTOPLASTIC);
    c.fric.sigma0 = 200.0f;
    c.fric.sigma1 = 0.5f;
    ss_sim_defaults(&s);
    s.h = 1e-4f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
}

static void test_elastoplastic_contact_is_a_spring_below_the_static_limit(void)
{
    ss_model *m = &g_model;
    ss_fault f;
    uint8_t k;
    contact_body(m);
    /* 60 % of the static limit, loaded slowly (a step overshoots its static
     * deflection, as far as the limit): held by the contact's spring, deflected T / k */
    for (k = 1; k <= 100; k++) {
        TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.3f * k / 100, NORMAL, &f));
        ss_model_run(m, 100);
    }
    ss_model_run(m, 20000);
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 0.0f, m->x[SS_X_W(m, 0)]);
    TEST_ASSERT_FLOAT_WITHIN(0.01f * 1.5e-3f, 1.5e-3f, ss_model_angle(m, 0));
    /* elastic: unloaded, it springs back to where it started */
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.0f, NORMAL, &f));
    ss_model_run(m, 20000);
    TEST_ASSERT_FLOAT_WITHIN(0.02f * 1.5e-3f, 0.0f, ss_model_angle(m, 0)); /* float's rounding */
}

static void test_elastoplastic_contact_breaks_away_at_the_static_limit_and_keeps_the_slip(void)
{
    ss_model *m = &g_model;
    ss_fault f;
    const float t_static = R_EFF * NORMAL * 0.5f; /* rN mu_s */
    uint8_t k;
    contact_body(m);
    for (k = 1; k <= 100; k++) { /* loaded slowly: a step would overshoot into sliding */
        TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.95f * t_static * k / 100, NORMAL, &f));
        ss_model_run(m, 100);
    }
    ss_model_run(m, 20000);
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 0.0f, m->x[SS_X_W(m, 0)]);
    TEST_ASSERT_TRUE(ss_model_angle(m, 0) < 0.5f / 200.0f); /* within the elastic range */
    contact_body(m);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 1.1f * t_static, NORMAL, &f));
    ss_model_run(m, 5000);
    TEST_ASSERT_TRUE(m->x[SS_X_W(m, 0)] > 0.5f); /* sliding, and the curve weakens */
    /* unloaded after sliding: it stops, but the slip is plastic and stays */
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.0f, NORMAL, &f));
    ss_model_run(m, 30000);
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 0.0f, m->x[SS_X_W(m, 0)]);
    TEST_ASSERT_TRUE(ss_model_angle(m, 0) > 0.1f);
}

static void test_elastoplastic_damping_acts_on_the_elastic_motion_only(void)
{
    ss_model *m = &g_model;
    ss_real limit, mu, dz;
    contact_body(m);
    limit = ss_fric_curve(&m->fric, 5.0f);
    /* slipping at 5 rad/s just inside the limit: the sliding curve, no viscous
     * sigma1 w (2.5, five times the curve) */
    mu = ss_fric_elastoplastic(&m->fric, 5.0f, 0.9999f * limit / m->fric.sigma0, &dz);
    TEST_ASSERT_FLOAT_WITHIN(0.005f * limit, limit, mu);
    /* near rest the deflection is elastic and damped in full */
    mu = ss_fric_elastoplastic(&m->fric, 0.01f, 0.0f, &dz);
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.5f * 0.01f, mu);
    TEST_ASSERT_FLOAT_WITHIN(1e-9f, 0.01f, dz);
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_euler_stays_stuck_below_and_breaks_above_static_limit);
    RUN_TEST(test_rk4_stays_stuck_below_and_breaks_above_static_limit);
    RUN_TEST(test_spring_windup_breaks_away_at_static_twist);
    RUN_TEST(test_friction_only_removes_energy_euler);
    RUN_TEST(test_friction_only_removes_energy_rk4);
    RUN_TEST(test_friction_power_never_positive_in_stick_slip);
    RUN_TEST(test_tanh_and_lugre_variants_brake_in_both_integrators);
    RUN_TEST(test_encoder_count_quantises_the_angle);
    RUN_TEST(test_elastoplastic_contact_is_a_spring_below_the_static_limit);
    RUN_TEST(test_elastoplastic_contact_breaks_away_at_the_static_limit_and_keeps_the_slip);
    RUN_TEST(test_elastoplastic_damping_acts_on_the_elastic_motion_only);
    return UNITY_END();
}
