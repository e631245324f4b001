/* Fixed-step integrators on linear chains with exact solutions. */
#include <math.h>
#include "sim.h"
#include "unity.h"

/* One model for all tests: it takes ~800 bytes of the AVR's 2 KB of RAM. */
static ss_model g_model;

void setUp(void) {}
void tearDown(void) {}

/* One inertia on a spring to a fixed driver (speed drive at 0 rad/s):
 * phi'' = -(k/J) phi, phi(0) = phi0, w(0) = 0, w = -phi'. */
static void oscillator(ss_model *m, uint8_t integrator, float h)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    uint8_t j;
    for (j = 0; j < SS_MAX_DOF; j++)
        c.J[j] = c.k[j] = c.c[j] = c.b[j] = c.tc[j] = 0;
    c.n = 1;
    c.drive = SS_DRIVE_SPEED;
    c.J[0] = 1.0f;
    c.k[0] = 100.0f; /* omega = 10 rad/s */
    c.r_eff = 0.1f;
    c.normal_max = 0;
    c.w_max = 100;
    ss_fric_defaults(&c.fric, SS_FRIC_COULOMB);
    ss_sim_defaults(&s);
    s.h = h;
    s.integrator = integrator;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0, 0, &f));
    m->x[SS_X_PHI(m, 0)] = 0.1f;
}

/* Global error at t = 1 s against phi = 0.1 cos(10 t), w = sin(10 t). */
static double global_error(uint8_t integrator, float h)
{
    ss_model *m = &g_model;
    uint32_t n = (uint32_t)(1.0f / h + 0.5f);
    double ephi, ew;
    oscillator(m, integrator, h);
    ss_model_run(m, n);
    ephi = m->x[SS_X_PHI(m, 0)] - 0.1 * cos(10.0);
    ew = (m->x[SS_X_W(m, 0)] - sin(10.0)) / 10.0;
    return sqrt(ephi * ephi + ew * ew);
}

static double order(uint8_t integrator, float h)
{
    return log(global_error(integrator, h) / global_error(integrator, h / 2)) / log(2.0);
}

static void test_rk4_global_error_is_fourth_order(void)
{
    /* steps large enough that float round-off stays far below the error */
    double p = order(SS_INT_RK4, 0.04f);
    TEST_ASSERT_DOUBLE_WITHIN(0.3, 4.0, p);
}

static void test_symplectic_euler_global_error_is_first_order(void)
{
    double p = order(SS_INT_EULER, 0.004f);
    TEST_ASSERT_DOUBLE_WITHIN(0.15, 1.0, p);
}

/* Two free inertias (1 and 0.5 kg m^2) on one undamped spring (50 N m/rad),
 * frictionless, stepped at h; state zero. */
static void two_free_inertias(ss_model *m, float h)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    uint8_t j;
    for (j = 0; j < SS_MAX_DOF; j++)
        c.J[j] = c.k[j] = c.c[j] = c.b[j] = c.tc[j] = 0;
    c.n = 2;
    c.drive = SS_DRIVE_TORQUE;
    c.J[0] = 1.0f;
    c.J[1] = 0.5f;
    c.k[1] = 50.0f;
    c.r_eff = 0.1f;
    c.normal_max = 0;
    c.w_max = 100;
    ss_fric_defaults(&c.fric, SS_FRIC_COULOMB);
    ss_sim_defaults(&s);
    s.h = h;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
}

/* The two free inertias, given a twist and a speed. */
static void test_symplectic_euler_energy_stays_bounded_over_1e5_steps(void)
{
    ss_model *m = &g_model;
    uint32_t i;
    float e0, dev_max = 0, first = 0, last = 0;
    two_free_inertias(m, 0.01f); /* h * omega_max = 0.12 */
    m->x[SS_X_PHI(m, 1)] = 0.2f;
    m->x[SS_X_W(m, 0)] = 0.3f;
    e0 = ss_model_energy(m);
    for (i = 0; i < 100000UL; i++) {
        float dev;
        ss_model_step(m);
        dev = ss_model_energy(m) / e0 - 1.0f;
        if (fabsf(dev) > dev_max)
            dev_max = fabsf(dev);
        if (i < 1000)
            first += dev;
        if (i >= 99000UL)
            last += dev;
    }
    /* bounded oscillation of order h * omega, and no secular drift */
    TEST_ASSERT_TRUE(dev_max < 0.1f);
    TEST_ASSERT_FLOAT_WITHIN(2e-3f, first / 1000.0f, last / 1000.0f);
}

/* Two free inertias joined by a spring with free play, undamped, centred in
 * the play with a relative speed v0: they cross the play untouched, bounce
 * elastically for half a period of the reduced oscillator, cross back: the
 * rattle's period is 2 play / v0 + 2 pi / omega, and energy is kept. */
static void test_free_play_rattles_at_its_period_and_keeps_energy(void)
{
    ss_model *m = &g_model;
    ss_fault f;
    uint8_t inside = 1;
    uint32_t i, entries = 0, first = 0, last = 0;
    const float play = 0.2f, v0 = 0.5f, h = 1e-4f;
    float omega, period, e0, dev_max = 0;
    two_free_inertias(m, h);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_play(m, play, &f));
    m->x[SS_X_W(m, 0)] = v0;
    e0 = ss_model_energy(m);
    for (i = 1; i <= 200000UL; i++) {
        float dev;
        uint8_t now;
        ss_model_step(m);
        now = fabs((double)m->x[SS_X_PHI(m, 1)]) <= 0.5 * play;
        if (inside && !now && m->x[SS_X_PHI(m, 1)] > 0) { /* into contact on the + side */
            if (entries++ == 0)
                first = i;
            last = i;
        }
        inside = now;
        dev = (float)fabs((double)(ss_model_energy(m) / e0) - 1.0);
        if (dev > dev_max)
            dev_max = dev;
    }
    omega = sqrtf(50.0f * (1.0f + 1.0f / 0.5f)); /* k (1/J0 + 1/J1) */
    period = 2.0f * play / v0 + 2.0f * 3.14159265f / omega;
    TEST_ASSERT_TRUE(entries >= 10);
    TEST_ASSERT_FLOAT_WITHIN(2e-3f * period, period, (float)(last - first) * h / (entries - 1));
    TEST_ASSERT_TRUE(dev_max < 0.01f);
}

static void test_free_play_out_of_range_is_refused_and_changes_nothing(void)
{
    ss_rig_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_play(m, 0.1f, &f));
    TEST_ASSERT_EQUAL_INT(SS_E_GEOMETRY, ss_model_set_play(m, SS_PLAY_MAX * 1.01f, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_INPUT_PLAY, f.field);
    TEST_ASSERT_EQUAL_FLOAT(SS_PLAY_MAX, f.hi);
    TEST_ASSERT_EQUAL_INT(SS_E_GEOMETRY, ss_model_set_play(m, -0.01f, &f));
    TEST_ASSERT_EQUAL_FLOAT(0.05f, m->play_half);
    m->n = 1; /* a single inertia has no coupling to have play in */
    TEST_ASSERT_EQUAL_INT(SS_E_DOF, ss_model_set_play(m, 0.1f, &f));
}

static void test_rk4_and_euler_agree_on_a_damped_free_chain(void)
{
    /* both converge to the same answer: the rig, damped, motor unpowered */
    ss_rig_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    float w0_euler, w2_euler;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    s.h = 2e-4f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    m->x[SS_X_W(m, 2)] = 1.0f;
    ss_model_run(m, 2500);
    w0_euler = m->x[SS_X_W(m, 0)];
    w2_euler = m->x[SS_X_W(m, 2)];
    s.integrator = SS_INT_RK4;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    m->x[SS_X_W(m, 2)] = 1.0f;
    ss_model_run(m, 2500);
    TEST_ASSERT_FLOAT_WITHIN(0.01f, m->x[SS_X_W(m, 0)], w0_euler);
    TEST_ASSERT_FLOAT_WITHIN(0.01f, m->x[SS_X_W(m, 2)], w2_euler);
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_rk4_global_error_is_fourth_order);
    RUN_TEST(test_symplectic_euler_global_error_is_first_order);
    RUN_TEST(test_symplectic_euler_energy_stays_bounded_over_1e5_steps);
    RUN_TEST(test_rk4_and_euler_agree_on_a_damped_free_chain);
    RUN_TEST(test_free_play_rattles_at_its_period_and_keeps_energy);
    RUN_TEST(test_free_play_out_of_range_is_refused_and_changes_nothing);
    return UNITY_END();
}
