/* The firmware's motor speed PI on the rig model (ss_speed_pi): its law tick by
 * tick, the ramp limit, anti-windup, PWM quantisation, and that it holds the
 * motor at the set-point through the model. */
#include <math.h>
#include "sim.h"
#include "unity.h"

/* One model for all tests: it takes ~800 bytes of the AVR's 2 KB of RAM. */
static ss_model g_model;

void setUp(void) {}
void tearDown(void) {}

/* firmware/protocol.h defaults: SPEED_KP, SPEED_KI, SPEED_RAMP; 1 kHz control */
#define KP 0.004f
#define KI 0.02f
#define RAMP 200.0f
#define DT 1e-3f
#define RPM_PER_RADS 9.5492966f

static ss_model *rig(ss_real normal)
{
    ss_rig_params p;
    ss_sim_settings s;
    ss_fault f;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    s.h = 5e-4f; /* two model steps per control period */
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(&g_model, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(&g_model, 0, normal, &f));
    return &g_model;
}

static void test_first_ticks_follow_the_law(void)
{
    ss_model *m = rig(0);
    ss_speed_pi c;
    ss_real integ = 0, ramp_sp = 0;
    int k;
    ss_speed_pi_init(&c, KP, KI, RAMP, DT, 2, 0);
    c.setpoint = 55;
    for (k = 0; k < 50; k++) {
        ss_real w = m->x[SS_X_W(m, 0)], e, u;
        ramp_sp += RAMP * DT;
        e = ramp_sp - w * RPM_PER_RADS;
        u = KP * e + integ;
        integ += KI * e * DT;
        ss_speed_pi_tick(&c, m);
        TEST_ASSERT_FLOAT_WITHIN(1e-5f, ramp_sp, c.ramp_sp);
        TEST_ASSERT_FLOAT_WITHIN(1e-7f, u, c.duty);
        TEST_ASSERT_FLOAT_WITHIN(1e-8f, integ, c.integ);
        TEST_ASSERT_FLOAT_WITHIN(1e-7f, u, m->u); /* the model runs on that duty */
    }
    TEST_ASSERT_EQUAL_UINT32(100, m->steps);
}

static void test_holds_the_set_point_through_the_model(void)
{
    ss_model *m = rig(3.0f);
    ss_speed_pi c;
    ss_speed_pi_init(&c, KP, KI, RAMP, DT, 2, 255);
    c.setpoint = 55;
    ss_speed_pi_run(&c, m, 8000);
    /* a 1/255 duty step is ~0.6 RPM of no-load speed: within 1 RPM */
    TEST_ASSERT_FLOAT_WITHIN(1.0f, 55.0f, m->x[SS_X_W(m, 0)] * RPM_PER_RADS);
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 55.0f, c.ramp_sp);
    TEST_ASSERT_FALSE(c.saturated);
    /* quantised to the 8-bit PWM */
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 0.0f, c.duty * 255.0f - floorf(c.duty * 255.0f + 0.5f));
    TEST_ASSERT_TRUE(c.duty > 0.2f && c.duty < 0.8f);
}

static void test_ramp_limits_the_set_point_rate(void)
{
    ss_model *m = rig(0);
    ss_speed_pi c;
    ss_speed_pi_init(&c, KP, KI, 50.0f, DT, 2, 0);
    c.setpoint = 100;
    ss_speed_pi_run(&c, m, 1000); /* 1 s at 50 RPM/s */
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 50.0f, c.ramp_sp);
    c.setpoint = 40;              /* down again: at most 50 RPM/s */
    ss_speed_pi_run(&c, m, 100);
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 45.0f, c.ramp_sp);
}

static void test_integral_frozen_while_saturated(void)
{
    ss_model *m = rig(0);
    ss_speed_pi c;
    ss_real frozen;
    ss_speed_pi_init(&c, KP, KI, 1e4f, DT, 2, 0);
    c.setpoint = 1000; /* far above the 12 V no-load speed (~164 RPM) */
    ss_speed_pi_run(&c, m, 60); /* ramped set-point 600 RPM */
    TEST_ASSERT_TRUE(c.saturated);
    TEST_ASSERT_EQUAL_FLOAT(1.0f, c.duty);
    frozen = c.integ;
    ss_speed_pi_run(&c, m, 3000);
    TEST_ASSERT_EQUAL_FLOAT(frozen, c.integ); /* no windup during 3 s saturated */
    TEST_ASSERT_TRUE(frozen > 0.0f && frozen < 0.1f); /* integrated before saturating */
    /* a reachable set-point: out of saturation as soon as the ramped set-point
     * (10 RPM per tick) is back near the speed, not after unwinding an integral */
    c.setpoint = 60;
    ss_speed_pi_run(&c, m, 100);
    TEST_ASSERT_FALSE(c.saturated);
    TEST_ASSERT_TRUE(c.duty < 1.0f);
}

static void test_record_keeps_state_and_duty(void)
{
    static ss_real xs[4 * 10];
    ss_real duty[4];
    ss_model *m = rig(0);
    ss_speed_pi c;
    uint8_t i;
    ss_speed_pi_init(&c, KP, KI, RAMP, DT, 2, 255);
    c.setpoint = 30;
    ss_speed_pi_record(&c, m, 4, 25, xs, duty);
    TEST_ASSERT_EQUAL_UINT32(200, m->steps);
    for (i = 0; i < 10; i++)
        TEST_ASSERT_EQUAL_FLOAT(m->x[i], xs[3 * 10 + i]);
    TEST_ASSERT_EQUAL_FLOAT(c.duty, duty[3]);
    TEST_ASSERT_TRUE(duty[0] > 0 && duty[3] > duty[0]);
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_first_ticks_follow_the_law);
    RUN_TEST(test_holds_the_set_point_through_the_model);
    RUN_TEST(test_ramp_limits_the_set_point_rate);
    RUN_TEST(test_integral_frozen_while_saturated);
    RUN_TEST(test_record_keeps_state_and_duty);
    return UNITY_END();
}
