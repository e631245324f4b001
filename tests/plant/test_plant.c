/* The virtual rig's plant: physics of each effect, and that with every effect
 * off it is exactly sim_c's rig model. Built natively with float and with
 * double ss_real (hil/plant/plant.mk); run from the repository root. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "effects_file.h"
#include "plant.h"
#include "sim.h"
#include "unity.h"

static plant g_p, g_q; /* large (sensor delay line): static */
static char g_err[512];
static char g_msg[768];

#define TWO_PI 6.28318530717958647692
#define DT 1e-4

void setUp(void) {}
void tearDown(void) {}

static void init(plant *p, const plant_config *c)
{
    int rc = plant_init(p, c, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT_MESSAGE(PLANT_OK, rc, g_err);
}

static plant_inputs inputs(double fwd, double rev, double us)
{
    plant_inputs in;
    in.duty_fwd = fwd;
    in.duty_rev = rev;
    in.enable = 1;
    in.servo_us = us;
    return in;
}

static void run(plant *p, const plant_inputs *in, double seconds)
{
    long n = (long)floor(seconds / DT + 0.5), k;
    for (k = 0; k < n; k++)
        TEST_ASSERT_EQUAL_INT(PLANT_OK, plant_step(p, DT, in));
}

static void assert_contains(const char *text, const char *sub)
{
    snprintf(g_msg, sizeof g_msg, "expected \"%s\" in \"%s\"", sub, text);
    TEST_ASSERT_TRUE_MESSAGE(strstr(text, sub) != NULL, g_msg);
}

/* ---- base model ------------------------------------------------------------ */

/* All effects off: the plant is sim_c's rig model on the same inputs, state
 * for state, and the servo map gives the documented forces. */
static void test_all_off_equals_sim_c(void)
{
    plant_config c;
    ss_model ref;
    ss_sim_settings s;
    ss_fault f;
    long k;
    uint8_t i;
    double th1_max = 0;
    plant_config_defaults(&c);
    init(&g_p, &c);
    ss_sim_defaults(&s);
    s.h = (ss_real)DT;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(&ref, &c.rig, &s, &f));
    TEST_ASSERT_DOUBLE_WITHIN(1e-12, 0.0, plant_servo_force(&c, 1000));
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, 30.0, plant_servo_force(&c, 2000));
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, 12.5, plant_servo_force(&c, 1650));
    for (k = 0; k < 120000; k++) {
        /* forward at 55 RPM-ish with 7.5 N, then reverse with more force */
        double fwd = k < 60000 ? 0.6 : 0.0, rev = k < 60000 ? 0.0 : 0.45;
        double us = k < 60000 ? 1550 : 1700;
        plant_inputs in = inputs(fwd, rev, us);
        const plant_outputs *o;
        TEST_ASSERT_EQUAL_INT(PLANT_OK, plant_step(&g_p, DT, &in));
        o = plant_out(&g_p);
        TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(&ref, (ss_real)(fwd - rev),
                                                         (ss_real)o->normal, &f));
        ss_model_step(&ref);
        if (k == 1000)
            TEST_ASSERT_DOUBLE_WITHIN(1e-9, 7.5, o->normal);
        for (i = 0; i < 2 * 3 + 4; i++)
            if (ref.x[i] != g_p.m.x[i]) {
                snprintf(g_msg, sizeof g_msg, "state %u differs at step %ld", (unsigned)i, k);
                TEST_FAIL_MESSAGE(g_msg);
            }
        TEST_ASSERT_EQUAL_INT(ref.turns, g_p.m.turns);
        if (o->theta_rotor1 > th1_max)
            th1_max = o->theta_rotor1;
    }
    /* it did move both ways (forward ~ +35 rad, then back past zero) */
    TEST_ASSERT_TRUE(th1_max > 10.0);
    TEST_ASSERT_TRUE(plant_out(&g_p)->theta_rotor1 < th1_max - 10.0);
    TEST_ASSERT_DOUBLE_WITHIN(1e-3 * fabs(plant_out(&g_p)->theta_motor) + 1e-3,
                              (double)ss_model_angle(&ref, 0), plant_out(&g_p)->theta_motor);
}

/* Encoder counts are floor(angle / 2 pi * cpr), both signs, within 1 count of
 * the model's own angle (float angles carry rounding). */
static void test_encoder_counts(void)
{
    plant_config c;
    long k;
    int64_t prev = 0;
    plant_config_defaults(&c);
    c.cpr_motor = 2048;
    c.cpr_rotor1 = 500;
    init(&g_p, &c);
    for (k = 0; k < 40000; k++) {
        plant_inputs in = inputs(k < 20000 ? 0.5 : 0.0, k < 20000 ? 0.0 : 0.7, 1400);
        const plant_outputs *o;
        double cm, cr;
        plant_step(&g_p, DT, &in);
        o = plant_out(&g_p);
        cm = floor((double)ss_model_angle(&g_p.m, 0) / TWO_PI * 2048.0);
        cr = floor((double)ss_model_angle(&g_p.m, 2) / TWO_PI * 500.0);
        TEST_ASSERT_DOUBLE_WITHIN(1.0, cm, (double)o->count_motor);
        TEST_ASSERT_DOUBLE_WITHIN(1.0, cr, (double)o->count_rotor1);
        TEST_ASSERT_EQUAL_INT(floor(o->theta_motor / TWO_PI * 2048.0), o->count_motor);
        /* one count per edge at these speeds and 10 kHz: steps of at most 1 */
        TEST_ASSERT_TRUE(o->count_motor - prev <= 1 && prev - o->count_motor <= 1);
        prev = o->count_motor;
    }
    TEST_ASSERT_TRUE(plant_out(&g_p)->count_motor < -100); /* reversed past zero */
    {
        double th = plant_out(&g_p)->theta_rotor1;
        TEST_ASSERT_EQUAL_INT(floor(th / TWO_PI * 500.0), plant_out(&g_p)->count_rotor1);
    }
}

/* ---- H-bridge -------------------------------------------------------------------- */

static void test_deadband_small_duty_no_motion(void)
{
    plant_config c;
    plant_inputs in = inputs(0.06, 0, 1000);
    plant_config_defaults(&c);
    c.fx.hbridge.enabled = 1;
    c.fx.hbridge.deadband = 0.08;
    c.fx.hbridge.v_drop = 0;
    c.fx.hbridge.r_source = 0;
    init(&g_p, &c);
    run(&g_p, &in, 1.0);
    TEST_ASSERT_EQUAL_DOUBLE(0.0, plant_out(&g_p)->theta_motor);
    TEST_ASSERT_EQUAL_DOUBLE(0.0, plant_out(&g_p)->current);
    TEST_ASSERT_EQUAL_INT(0, plant_out(&g_p)->count_motor);
    /* the same duty moves the ideal bridge's motor */
    c.fx.hbridge.enabled = 0;
    init(&g_p, &c);
    run(&g_p, &in, 1.0);
    TEST_ASSERT_TRUE(plant_out(&g_p)->theta_motor > 0.05);
    /* above the band: the band is lost from every period */
    c.fx.hbridge.enabled = 1;
    init(&g_p, &c);
    in = inputs(0.5, 0, 1000);
    run(&g_p, &in, 0.01);
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, (0.5 - 0.08) * 12.0, plant_out(&g_p)->v_motor);
}

static void test_supply_saturation(void)
{
    plant_config c;
    plant_inputs in = inputs(1.0, 0, 1000);
    const plant_outputs *o;
    double v_early, i_early;
    plant_config_defaults(&c);
    c.fx.hbridge.enabled = 1;
    c.fx.hbridge.deadband = 0;
    c.fx.hbridge.v_drop = 2.0;
    c.fx.hbridge.r_source = 0.5;
    init(&g_p, &c);
    run(&g_p, &in, 0.05); /* current high while the motor spins up */
    o = plant_out(&g_p);
    v_early = o->v_motor;
    i_early = o->current;
    TEST_ASSERT_TRUE(i_early > 1.0);
    TEST_ASSERT_DOUBLE_WITHIN(0.05, 10.0 - 0.5 * i_early, v_early); /* drop and sag */
    run(&g_p, &in, 3.0); /* near no-load speed: less current, less sag */
    TEST_ASSERT_TRUE(o->v_motor > v_early);
    TEST_ASSERT_TRUE(o->v_motor <= 10.0);
    /* the no-load speed is set by the saturated voltage, not the 12 V supply */
    TEST_ASSERT_TRUE(plant_out(&g_p)->w_motor < 10.0 / 0.7);
}

/* Brush drop: at no load the steady speed falls by about v_brush / Ke. */
static void test_brush_drop(void)
{
    plant_config c;
    plant_inputs in = inputs(0.5, 0, 1000);
    double w0, w1, b_all = 0.7 * 0.7 / 2.5 + 1e-3 + 2e-4 + 2e-4, pred;
    plant_config_defaults(&c);
    init(&g_p, &c);
    run(&g_p, &in, 4.0);
    w0 = plant_out(&g_p)->w_motor;
    c.fx.brush.enabled = 1;
    c.fx.brush.v_brush = 1.0;
    c.fx.brush.i_smooth = 0.005; /* no-load current ~0.04 A: full drop */
    init(&g_p, &c);
    run(&g_p, &in, 4.0);
    w1 = plant_out(&g_p)->w_motor;
    pred = 1.0 * 0.7 / 2.5 / b_all; /* torque lost Kt V_b / R over the total damping */
    TEST_ASSERT_DOUBLE_WITHIN(0.05 * pred, pred, w0 - w1);
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, 6.0 - 1.0, plant_out(&g_p)->v_motor);
}

/* Enable low: the bridge floats, the current dies out, the rig coasts. */
static void test_enable_off_coasts(void)
{
    plant_config c;
    plant_inputs in = inputs(0.8, 0, 1000);
    plant_config_defaults(&c);
    init(&g_p, &c);
    run(&g_p, &in, 2.0);
    in.enable = 0;
    run(&g_p, &in, 0.02);
    TEST_ASSERT_DOUBLE_WITHIN(0.01, 0.0, plant_out(&g_p)->current);
    TEST_ASSERT_TRUE(plant_out(&g_p)->w_motor > 1.0); /* still turning */
}

/* ---- servo ----------------------------------------------------------------------- */

/* A step of the pulse: the normal force follows with the configured time
 * constant (rate limit out of the way, stiff linkage). */
static void test_servo_lag_time_constant(void)
{
    plant_config c;
    plant_inputs in = inputs(0, 0, 1600);
    double n0, n1, target, t0, t_cross = -1;
    long k;
    plant_config_defaults(&c);
    c.fx.servo.enabled = 1;
    c.fx.servo.tau = 0.05;
    c.fx.servo.rate = 1e4;
    c.fx.servo.k_linkage = 1e4;
    init(&g_p, &c);
    run(&g_p, &in, 1.0);
    n0 = plant_out(&g_p)->normal;
    n1 = 10.0 * 1e4 / (10.0 + 1e4) * 3.0; /* series stiffness x 3 mm */
    TEST_ASSERT_DOUBLE_WITHIN(1e-6, 10.0 * 1e4 / (10.0 + 1e4) * 1.0, n0);
    target = n0 + (1.0 - exp(-1.0)) * (n1 - n0);
    t0 = plant_out(&g_p)->t;
    in.servo_us = 2000;
    for (k = 0; k < 5000; k++) {
        plant_step(&g_p, DT, &in);
        if (t_cross < 0 && plant_out(&g_p)->normal >= target)
            t_cross = plant_out(&g_p)->t - t0;
    }
    TEST_ASSERT_DOUBLE_WITHIN(0.02 * 0.05, 0.05, t_cross);
    TEST_ASSERT_DOUBLE_WITHIN(1e-3, n1, plant_out(&g_p)->normal);
}

/* Rate limit: the force rises no faster than rate x stiffness; compliance:
 * the real force is below the commanded one. */
static void test_servo_rate_and_compliance(void)
{
    plant_config c;
    plant_inputs in = inputs(0, 0, 1400);
    double prev, maxd = 0;
    long k;
    plant_config_defaults(&c);
    c.fx.servo.enabled = 1;
    c.fx.servo.tau = 1e-3;
    c.fx.servo.rate = 20.0; /* mm/s */
    c.fx.servo.k_linkage = 10.0;
    init(&g_p, &c);
    run(&g_p, &in, 0.5);
    prev = plant_out(&g_p)->normal;
    in.servo_us = 2000;
    for (k = 0; k < 10000; k++) {
        plant_step(&g_p, DT, &in);
        if (plant_out(&g_p)->normal - prev > maxd)
            maxd = plant_out(&g_p)->normal - prev;
        prev = plant_out(&g_p)->normal;
    }
    TEST_ASSERT_DOUBLE_WITHIN(1e-6, 20.0 * DT * 5.0, maxd); /* 20 mm/s x 5 N/mm */
    TEST_ASSERT_DOUBLE_WITHIN(1e-6, 15.0, plant_out(&g_p)->normal); /* commanded 30 N */
}

/* ---- force sensor ---------------------------------------------------------------- */

static void test_sensor_scale_lag_delay_noise(void)
{
    plant_config c;
    plant_inputs in = inputs(0, 0, 1600);
    double v0, v1, target, t0, t_cross = -1, t_first = -1, sum = 0, sum2 = 0, first[5];
    long k;
    plant_config_defaults(&c);
    init(&g_p, &c);
    run(&g_p, &in, 0.01);
    /* ideal: 10 N at 0.09765625 V/N, i.e. 200 ADC counts at 0.05 N/count */
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, 10.0 * 5.0 / 1024.0 / 0.05, plant_out(&g_p)->force_v);

    c.fx.sensor.enabled = 1;
    c.fx.sensor.tau = 0.02;
    c.fx.sensor.noise_v = 0;
    c.fx.sensor_delay.enabled = 1;
    c.fx.sensor_delay.delay = 0.01;
    init(&g_p, &c);
    run(&g_p, &in, 0.5);
    v0 = plant_out(&g_p)->force_v;
    v1 = 30.0 * c.sensor_v_per_n;
    target = v0 + (1.0 - exp(-1.0)) * (v1 - v0);
    t0 = plant_out(&g_p)->t;
    in.servo_us = 2000;
    for (k = 0; k < 3000; k++) {
        plant_step(&g_p, DT, &in);
        if (t_first < 0 && plant_out(&g_p)->force_v > v0 + 1e-6)
            t_first = plant_out(&g_p)->t - t0;
        if (t_cross < 0 && plant_out(&g_p)->force_v >= target)
            t_cross = plant_out(&g_p)->t - t0;
    }
    TEST_ASSERT_DOUBLE_WITHIN(1.5 * DT, 0.01, t_first);          /* pure delay */
    TEST_ASSERT_DOUBLE_WITHIN(0.02 * 0.02 + DT, 0.03, t_cross); /* delay + tau */

    /* noise: the configured standard deviation, reproducible by seed */
    c.fx.sensor_delay.enabled = 0;
    c.fx.sensor.noise_v = 0.01;
    c.fx.sensor.seed = 7;
    init(&g_p, &c);
    run(&g_p, &in, 0.3);
    for (k = 0; k < 20000; k++) {
        double v;
        plant_step(&g_p, DT, &in);
        v = plant_out(&g_p)->force_v;
        if (k < 5)
            first[k] = v;
        sum += v;
        sum2 += v * v;
    }
    {
        double mean = sum / 20000, sd = sqrt(sum2 / 20000 - mean * mean);
        TEST_ASSERT_DOUBLE_WITHIN(0.0005, 0.01, sd);
        TEST_ASSERT_DOUBLE_WITHIN(0.001, 30.0 * c.sensor_v_per_n, mean); /* pulse still 2000 us */
    }
    init(&g_q, &c);
    run(&g_q, &in, 0.3);
    for (k = 0; k < 5; k++) {
        plant_step(&g_q, DT, &in);
        TEST_ASSERT_EQUAL_DOUBLE(first[k], plant_out(&g_q)->force_v);
    }
    c.fx.sensor.seed = 8;
    init(&g_q, &c);
    run(&g_q, &in, 0.3);
    plant_step(&g_q, DT, &in);
    TEST_ASSERT_TRUE(plant_out(&g_q)->force_v != first[0]);
}

/* ---- run-out ---------------------------------------------------------------------- */

/* First Fourier coefficient of the pad torque over rotor-1 angle, relative to
 * its mean, while sliding steadily. */
static double runout_ratio(int enabled, double runout_mm, double mu_ripple, double *phase)
{
    plant_config c;
    plant_inputs in = inputs(0.9, 0, 1500); /* ~5 N, fast: steady sliding */
    double sa = 0, sc = 0, sm = 0, s2 = 0, th0, th_prev;
    plant_config_defaults(&c);
    c.fx.runout.enabled = enabled;
    c.fx.runout.runout_mm = runout_mm;
    c.fx.runout.mu_ripple = mu_ripple;
    c.fx.runout.phase_deg = 60.0;
    init(&g_p, &c);
    run(&g_p, &in, 5.0);
    /* integrate over rotor-1 angle, exactly 40 revolutions */
    th0 = th_prev = plant_out(&g_p)->theta_rotor1;
    while (th_prev < th0 + 40 * TWO_PI) {
        double t, th, d;
        TEST_ASSERT_EQUAL_INT(PLANT_OK, plant_step(&g_p, DT, &in));
        t = plant_pad_torque(&g_p);
        th = plant_out(&g_p)->theta_rotor1;
        if (th > th0 + 40 * TWO_PI)
            th = th0 + 40 * TWO_PI;
        d = th - th_prev;
        TEST_ASSERT_TRUE(plant_out(&g_p)->t < 60.0);
        sm += t * d;
        sc += t * cos(th) * d;
        sa += t * sin(th) * d;
        s2 += t * cos(2 * th) * d;
        th_prev = th;
    }
    TEST_ASSERT_FALSE(plant_out(&g_p)->stuck);
    *phase = atan2(sa, sc) * 180.0 / 3.14159265358979323846;
    TEST_ASSERT_TRUE(fabs(s2) < 0.5 * sqrt(sa * sa + sc * sc) + 1e-3 * fabs(sm));
    return 2.0 * sqrt(sa * sa + sc * sc) / sm;
}

static void test_runout_once_per_revolution(void)
{
    double ph, r_on = runout_ratio(1, 0.1, 0.0, &ph), r_off;
    /* 0.1 mm x 10 N/mm = 1 N on 5 N: about 20 % once per revolution */
    TEST_ASSERT_DOUBLE_WITHIN(0.05, 0.2, r_on);
    TEST_ASSERT_DOUBLE_WITHIN(15.0, 60.0, ph);
    /* mu ripple alone: 10 % */
    r_on = runout_ratio(1, 0.0, 0.1, &ph);
    TEST_ASSERT_DOUBLE_WITHIN(0.03, 0.1, r_on);
    TEST_ASSERT_DOUBLE_WITHIN(15.0, 60.0, ph);
    r_off = runout_ratio(0, 0.1, 0.1, &ph);
    TEST_ASSERT_TRUE(r_off < 0.01);
}

/* ---- LuGre ------------------------------------------------------------------------- */

/* LuGre pad: pre-sliding (rotor 1 creeps elastically under a torque below
 * break-away) where the Stribeck switch holds it exactly. */
static void test_lugre_presliding(void)
{
    plant_config c;
    plant_inputs in = inputs(0.08, 0, 2000); /* 30 N: holds 0.75 N m */
    plant_config_defaults(&c);
    init(&g_p, &c);
    run(&g_p, &in, 2.0);
    TEST_ASSERT_EQUAL_DOUBLE(0.0, plant_out(&g_p)->theta_rotor1);
    c.fx.lugre.enabled = 1;
    init(&g_p, &c);
    TEST_ASSERT_EQUAL_INT(SS_FRIC_LUGRE, g_p.m.fric.law);
    run(&g_p, &in, 2.0);
    TEST_ASSERT_TRUE(fabs(plant_out(&g_p)->theta_rotor1) > 1e-6);
    TEST_ASSERT_TRUE(fabs(plant_out(&g_p)->theta_rotor1) < 0.01); /* but no sliding */
}

/* ---- backlash ---------------------------------------------------------------------- */

static void test_backlash_gap_before_rotor2(void)
{
    plant_config c;
    plant_inputs in = inputs(0.3, 0, 1000);
    double half = 2.0 * 3.14159265358979323846 / 180.0, th_m_at_start = -1;
    long k;
    plant_config_defaults(&c);
    c.fx.backlash.enabled = 1;
    c.fx.backlash.gap_deg = 4.0;
    init(&g_p, &c);
    for (k = 0; k < 20000; k++) {
        const plant_outputs *o;
        plant_step(&g_p, DT, &in);
        o = plant_out(&g_p);
        if (th_m_at_start < 0 && o->theta_rotor2 > 1e-9)
            th_m_at_start = o->theta_motor;
        if (o->theta_motor < half - 1e-9) { /* inside the gap: rotor 2 at rest */
            TEST_ASSERT_EQUAL_DOUBLE(0.0, o->theta_rotor2);
            TEST_ASSERT_EQUAL_DOUBLE(0.0, o->w_rotor2);
        }
    }
    TEST_ASSERT_TRUE(th_m_at_start >= half);
    TEST_ASSERT_TRUE(th_m_at_start < half + 0.01);
    /* then they turn together, rattling within the play (one-sided contact,
     * lightly damped rotors): never further apart than the gap plus twist */
    TEST_ASSERT_TRUE(plant_out(&g_p)->theta_rotor2 > 5.0);
    TEST_ASSERT_TRUE(fabs(plant_out(&g_p)->theta_motor - plant_out(&g_p)->theta_rotor2) <
                     half + 0.05);
    /* without backlash rotor 2 starts almost at once */
    c.fx.backlash.enabled = 0;
    init(&g_p, &c);
    th_m_at_start = -1;
    for (k = 0; k < 20000 && th_m_at_start < 0; k++) {
        plant_step(&g_p, DT, &in);
        if (plant_out(&g_p)->theta_rotor2 > 1e-9)
            th_m_at_start = plant_out(&g_p)->theta_motor;
    }
    TEST_ASSERT_TRUE(th_m_at_start >= 0 && th_m_at_start < 0.1 * half);
}

/* Zero gap: the plant-side motor reproduces the one-chain model closely. */
static void test_backlash_zero_gap_matches_chain(void)
{
    plant_config c;
    plant_inputs in = inputs(0.6, 0, 1550);
    plant_config_defaults(&c);
    c.fx.backlash.enabled = 1;
    c.fx.backlash.gap_deg = 0.0;
    init(&g_p, &c);
    c.fx.backlash.enabled = 0;
    init(&g_q, &c);
    run(&g_p, &in, 1.0);
    run(&g_q, &in, 1.0);
    TEST_ASSERT_DOUBLE_WITHIN(0.01 * fabs(plant_out(&g_q)->theta_motor),
                              plant_out(&g_q)->theta_motor, plant_out(&g_p)->theta_motor);
    TEST_ASSERT_DOUBLE_WITHIN(0.02 * fabs(plant_out(&g_q)->theta_rotor1) + 0.01,
                              plant_out(&g_q)->theta_rotor1, plant_out(&g_p)->theta_rotor1);
}

/* ---- drift -------------------------------------------------------------------------- */

static double drift_run(double us, double *energy, double *temp)
{
    plant_config c;
    plant_inputs in = inputs(0.9, 0, us);
    plant_config_defaults(&c);
    c.fx.drift.enabled = 1;
    c.fx.drift.heat_capacity = 5.0;
    c.fx.drift.cooling = 0.0;
    c.fx.drift.mu_per_kelvin = 0.01;
    init(&g_p, &c);
    run(&g_p, &in, 10.0);
    *energy = g_p.energy;
    *temp = plant_out(&g_p)->pad_temp;
    return plant_out(&g_p)->mu_scale;
}

static void test_drift_mu_rises_with_power(void)
{
    double e_lo, t_lo, e_hi, t_hi;
    double mu_lo = drift_run(1500, &e_lo, &t_lo); /* 5 N */
    double mu_hi = drift_run(1600, &e_hi, &t_hi); /* 10 N */
    TEST_ASSERT_TRUE(e_lo > 0.5);
    TEST_ASSERT_DOUBLE_WITHIN(1e-9 * e_lo, e_lo / 5.0, t_lo); /* no cooling: T = E / C */
    TEST_ASSERT_DOUBLE_WITHIN(1e-5, 1.0 + 0.01 * t_lo, mu_lo); /* mu of the last step */
    TEST_ASSERT_TRUE(mu_lo > 1.001);
    TEST_ASSERT_TRUE(e_hi > e_lo);
    TEST_ASSERT_TRUE(mu_hi > mu_lo);
}

static void test_drift_cooling_equilibrium(void)
{
    fx_drift d;
    double t = 0;
    long k;
    d.enabled = 1;
    d.heat_capacity = 2.0;
    d.cooling = 0.5;
    d.mu_per_kelvin = 0.01;
    d.temp0 = 0;
    for (k = 0; k < 4000; k++)
        t = fx_drift_temp(&d, t, 1.0, 0.01); /* 40 s = 10 time constants */
    TEST_ASSERT_DOUBLE_WITHIN(1e-3, 2.0, t);        /* P / G */
    t = fx_drift_temp(&d, 0, 1.0, 4.0);             /* one time constant */
    TEST_ASSERT_DOUBLE_WITHIN(1e-9, 2.0 * (1 - exp(-1.0)), t);
}

/* ---- bearing losses ------------------------------------------------------------------ */

static void test_bearing_coulomb_change(void)
{
    plant_config c;
    plant_inputs in = inputs(0.5, 0, 1000);
    double w_nom, w_hi, b_all, dw_pred;
    plant_config_defaults(&c);
    init(&g_p, &c);
    run(&g_p, &in, 4.0);
    w_nom = plant_out(&g_p)->w_motor;
    c.fx.bearing.enabled = 1;
    c.fx.bearing.tc_motor = 0.2;
    c.fx.bearing.tc_rotor2 = (double)c.rig.tc_rotor2;
    c.fx.bearing.tc_rotor1 = (double)c.rig.tc_rotor1;
    init(&g_p, &c);
    run(&g_p, &in, 4.0);
    w_hi = plant_out(&g_p)->w_motor;
    b_all = 0.7 * 0.7 / 2.5 + 1e-3 + 2e-4 + 2e-4;
    dw_pred = (0.2 - 0.02) / b_all;
    TEST_ASSERT_DOUBLE_WITHIN(0.05 * dw_pred, dw_pred, w_nom - w_hi);
}

/* ---- effects file ----------------------------------------------------------------------- */

static void test_file_rejects_bad_key(void)
{
    plant_effects e, before;
    int rc;
    fx_defaults(&e);
    e.servo.tau = 0.123;
    before = e;
    rc = plant_effects_parse("[servo]\nenabled = true\ntua = 0.05\n", "fx.ini", &e, g_err,
                             sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:3:");
    assert_contains(g_err, "[servo] unknown key 'tua'");
    assert_contains(g_err, "allowed: enabled, tau, rate, k_linkage");
    TEST_ASSERT_EQUAL_MEMORY(&before, &e, sizeof e);
    rc = plant_effects_parse("[servoo]\n", "fx.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:1: unknown section [servoo]");
    rc = plant_effects_parse("[lugre]\nenabled = yes\n", "fx.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:2: [lugre] enabled = yes: allowed values are true, false");
    TEST_ASSERT_EQUAL_MEMORY(&before, &e, sizeof e);
}

static void test_file_rejects_bad_range(void)
{
    plant_effects e, before;
    int rc;
    fx_defaults(&e);
    before = e;
    rc = plant_effects_parse("; servo\n[hbridge]\nenabled = true\n\n[servo]\nenabled = true\n"
                             "tau = 5   ; too slow\n",
                             "fx.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:7: [servo] tau = 5: out of range, allowed 0.0001..2 s");
    TEST_ASSERT_EQUAL_MEMORY(&before, &e, sizeof e); /* hbridge was not applied either */
    rc = plant_effects_parse("[sensor]\nseed = 1.5\n", "fx.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:2: [sensor] seed = 1.5: out of range, allowed 0..4294967295 - (an integer)");
    rc = plant_effects_parse("[drift]\ncooling = fast\n", "fx.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:2: [drift] cooling = fast: not a number (allowed range 0..1000 W/K)");
    rc = plant_effects_parse("[drift]\ncooling = 1\ncooling = 2\n", "fx.ini", &e, g_err,
                             sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "fx.ini:3: [drift] key 'cooling' given twice");
    TEST_ASSERT_EQUAL_MEMORY(&before, &e, sizeof e);
}

static void test_file_examples(void)
{
    plant_effects e, d;
    plant_config c;
    int rc = plant_effects_load("hil/plant/examples/all_off.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT_MESSAGE(0, rc, g_err);
    fx_defaults(&d);
    TEST_ASSERT_EQUAL_MEMORY(&d, &e, sizeof e);
    rc = plant_effects_load("hil/plant/examples/worn_rig.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT_MESSAGE(0, rc, g_err);
    TEST_ASSERT_EQUAL_INT(1, e.hbridge.enabled);
    TEST_ASSERT_EQUAL_INT(1, e.servo.enabled);
    TEST_ASSERT_EQUAL_INT(1, e.runout.enabled);
    TEST_ASSERT_EQUAL_INT(1, e.backlash.enabled);
    TEST_ASSERT_EQUAL_INT(1, e.drift.enabled);
    /* it runs */
    plant_config_defaults(&c);
    c.fx = e;
    init(&g_p, &c);
    {
        plant_inputs in = inputs(0.6, 0, 1550);
        run(&g_p, &in, 2.0);
    }
    TEST_ASSERT_TRUE(plant_out(&g_p)->theta_motor > 1.0);
    rc = plant_effects_load("hil/plant/examples/none.ini", &e, g_err, sizeof g_err);
    TEST_ASSERT_EQUAL_INT(-1, rc);
    assert_contains(g_err, "hil/plant/examples/none.ini: cannot open");
    /* every effect on at its defaults is a valid, stable configuration */
    plant_config_defaults(&c);
    {
        size_t k;
        for (k = 0; k < fx_n_keys; k++)
            if (fx_keys[k].kind == FX_BOOL)
                *(int *)((char *)&c.fx + fx_keys[k].offset) = 1;
    }
    init(&g_p, &c);
    {
        plant_inputs in = inputs(0.6, 0, 1550);
        run(&g_p, &in, 2.0);
    }
    TEST_ASSERT_TRUE(isfinite(plant_out(&g_p)->theta_rotor1));
    TEST_ASSERT_TRUE(plant_out(&g_p)->theta_motor > 1.0);
}

static void test_step_checks(void)
{
    plant_config c;
    plant_inputs in = inputs(0.5, 0, 1500);
    plant_config_defaults(&c);
    init(&g_p, &c);
    TEST_ASSERT_EQUAL_INT(PLANT_E_STEP, plant_step(&g_p, 0.0, &in));
    TEST_ASSERT_EQUAL_INT(PLANT_E_STEP, plant_step(&g_p, 1.0, &in));
    TEST_ASSERT_EQUAL_INT(PLANT_OK, plant_step(&g_p, 5e-5, &in)); /* 20 kHz */
    c.fx.servo.tau = 9;
    TEST_ASSERT_EQUAL_INT(PLANT_E_CONFIG, plant_init(&g_p, &c, g_err, sizeof g_err));
    assert_contains(g_err, "[servo] tau = 9: out of range 0.0001..2 s");
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_all_off_equals_sim_c);
    RUN_TEST(test_encoder_counts);
    RUN_TEST(test_deadband_small_duty_no_motion);
    RUN_TEST(test_supply_saturation);
    RUN_TEST(test_brush_drop);
    RUN_TEST(test_enable_off_coasts);
    RUN_TEST(test_servo_lag_time_constant);
    RUN_TEST(test_servo_rate_and_compliance);
    RUN_TEST(test_sensor_scale_lag_delay_noise);
    RUN_TEST(test_runout_once_per_revolution);
    RUN_TEST(test_lugre_presliding);
    RUN_TEST(test_backlash_gap_before_rotor2);
    RUN_TEST(test_backlash_zero_gap_matches_chain);
    RUN_TEST(test_drift_mu_rises_with_power);
    RUN_TEST(test_drift_cooling_equilibrium);
    RUN_TEST(test_bearing_coulomb_change);
    RUN_TEST(test_file_rejects_bad_key);
    RUN_TEST(test_file_rejects_bad_range);
    RUN_TEST(test_file_examples);
    RUN_TEST(test_step_checks);
    return UNITY_END();
}
