/* Stick-slip where it belongs on the (speed, normal force) plane: the 2-DOF
 * drill string and the rig, one set-point on each side; and the streaming
 * metrics on signals with known answers. */
#include <math.h>
#include "sim.h"
#include "unity.h"

/* One model for all tests: it takes ~800 bytes of the AVR's 2 KB of RAM. */
static ss_model g_model;

void setUp(void) {}
void tearDown(void) {}

#define RPM 0.10471975512f /* rad/s per RPM */

typedef struct {
    float severity, stick_fraction, period_s, mean;
} result;

static result settle_and_measure(ss_model *m, float t_settle, float t_measure)
{
    ss_metrics me;
    result r;
    uint8_t last = (uint8_t)(m->n - 1);
    uint32_t i, n_measure = (uint32_t)(t_measure / m->h);
    ss_model_run(m, (uint32_t)(t_settle / m->h));
    ss_metrics_init(&me, 0.01f);
    for (i = 0; i < n_measure; i++) {
        ss_model_step(m);
        ss_metrics_add(&me, m->x[SS_X_W(m, last)]);
    }
    r.severity = ss_metrics_severity(&me);
    r.stick_fraction = ss_metrics_stick_fraction(&me);
    r.period_s = ss_metrics_period_samples(&me) * m->h;
    r.mean = ss_metrics_mean(&me);
    return r;
}

static result ds2_at(float rpm, float wob)
{
    ss_ds2_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    ss_ds2_defaults(&p);
    ss_sim_defaults(&s);
    s.h = 0.01f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_ds2_model(m, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, rpm * RPM, wob, &f));
    return settle_and_measure(m, 150.0f, 100.0f);
}

static void test_drill_string_sticks_and_slips_at_low_rpm_high_wob(void)
{
    result r = ds2_at(40.0f, 120e3f);
    TEST_ASSERT_TRUE(r.stick_fraction > 0.3f);
    TEST_ASSERT_TRUE(r.severity > 1.0f);
    TEST_ASSERT_TRUE(r.period_s > 4.0f && r.period_s < 15.0f);
    TEST_ASSERT_FLOAT_WITHIN(0.05f * 40.0f * RPM, 40.0f * RPM, r.mean); /* the PI holds the mean */
}

static void test_drill_string_rotates_steadily_at_high_rpm_low_wob(void)
{
    result r = ds2_at(120.0f, 40e3f);
    TEST_ASSERT_TRUE(r.stick_fraction == 0.0f);
    TEST_ASSERT_TRUE(r.severity < 0.01f);
    TEST_ASSERT_FLOAT_WITHIN(0.01f * 120.0f * RPM, 120.0f * RPM, r.mean);
}

static result rig_at(float duty, float normal, float t_settle)
{
    ss_rig_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    s.h = 1e-3f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, duty, normal, &f));
    return settle_and_measure(m, t_settle, 5.0f);
}

static void test_rig_sticks_and_slips_near_55_rpm_and_7_5_newton(void)
{
    result r = rig_at(0.38f, 7.5f, 10.0f);
    TEST_ASSERT_FLOAT_WITHIN(8.0f * RPM, 55.0f * RPM, r.mean);
    TEST_ASSERT_TRUE(r.stick_fraction > 0.03f);
    TEST_ASSERT_TRUE(r.severity > 0.9f);
}

static void test_rig_slides_steadily_at_high_speed_low_force(void)
{
    result r = rig_at(0.85f, 4.5f, 20.0f); /* lightly damped: slow to settle */
    TEST_ASSERT_TRUE(r.stick_fraction == 0.0f);
    TEST_ASSERT_TRUE(r.severity < 0.01f);
}

static void test_metrics_of_a_sine(void)
{
    ss_metrics me;
    uint32_t i;
    ss_metrics_init(&me, 0.01f);
    for (i = 0; i < 10000; i++) /* 2 + sin, period 250 samples */
        ss_metrics_add(&me, 2.0f + sinf(6.28318531f * (float)i / 250.0f));
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 2.0f, ss_metrics_mean(&me));
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 0.5f, ss_metrics_severity(&me));
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 1.0f, ss_metrics_amplitude(&me));
    TEST_ASSERT_FLOAT_WITHIN(0.05f, 250.0f, ss_metrics_period_samples(&me));
    TEST_ASSERT_TRUE(ss_metrics_stick_fraction(&me) == 0.0f);
}

static void test_metrics_of_a_stick_slip_like_signal(void)
{
    ss_metrics me;
    uint32_t i;
    ss_metrics_init(&me, 0.01f);
    for (i = 0; i < 20000; i++) { /* half of each 400-sample period at rest */
        float s = sinf(6.28318531f * (float)i / 400.0f);
        ss_metrics_add(&me, s > 0 ? 3.0f * s : 0.0f);
    }
    TEST_ASSERT_FLOAT_WITHIN(0.01f, 0.5f, ss_metrics_stick_fraction(&me));
    TEST_ASSERT_FLOAT_WITHIN(0.05f, 400.0f, ss_metrics_period_samples(&me));
    /* mean 3/pi: severity = 3 / (2 * 3/pi) = pi/2 */
    TEST_ASSERT_FLOAT_WITHIN(0.01f, 1.5707963f, ss_metrics_severity(&me));
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_drill_string_sticks_and_slips_at_low_rpm_high_wob);
    RUN_TEST(test_drill_string_rotates_steadily_at_high_rpm_low_wob);
    RUN_TEST(test_rig_sticks_and_slips_near_55_rpm_and_7_5_newton);
    RUN_TEST(test_rig_slides_steadily_at_high_speed_low_force);
    RUN_TEST(test_metrics_of_a_sine);
    RUN_TEST(test_metrics_of_a_stick_slip_like_signal);
    return UNITY_END();
}
