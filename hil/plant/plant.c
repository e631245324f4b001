/* The virtual rig: sim_c's rig model with the effects of effects.c around it.
 *
 * Without backlash the whole rig is one sim_c chain (motor, rotor 2, rotor 1)
 * and the effects only act on its inputs (motor voltage, normal force, the
 * friction scale r_eff * N) and on its outputs (sensors). With backlash the
 * coupling between the motor and shaft 1 becomes a dead zone, which sim_c's
 * linear springs cannot express: the motor inertia and its electrics are then
 * integrated here (same semi-implicit Euler as sim_c: twist from the old
 * speeds, speeds from the new twist, current implicit in the new speed) and
 * the sim_c chain is rotor 2 + rotor 1, driven by the coupling torque
 * (SS_DRIVE_TORQUE on rotor 2). */
#include "plant.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define PL_TWO_PI 6.28318530717958647692
#define PL_DEG (3.14159265358979323846 / 180.0)

static void set_err(char *err, size_t n, const char *msg)
{
    if (err && n)
        snprintf(err, n, "%s", msg);
}

void plant_config_defaults(plant_config *c)
{
    memset(c, 0, sizeof *c);
    ss_rig_defaults(&c->rig);
    c->rig.normal_max = (ss_real)40.0; /* headroom above the 30 N at 2000 us */
    c->dt = 1e-4;
    c->cpr_motor = 2048;
    c->cpr_rotor1 = 2048;
    c->servo_us_released = 1000;
    c->servo_us_full = 2000;
    c->pad_travel_mm = 5.0;
    c->pad_contact_mm = 2.0;
    c->pad_k = 10.0;
    c->sensor_v_per_n = (5.0 / 1024.0) / 0.05; /* firmware FORCE_GAIN 0.05 N/count */
    c->sensor_offset_v = 0.0;
    c->sensor_v_min = 0.0;
    c->sensor_v_max = 5.0;
    fx_defaults(&c->fx);
}

#define CHECK(cond, ...)                                  \
    do {                                                  \
        if (!(cond)) {                                    \
            if (err && err_len)                           \
                snprintf(err, err_len, __VA_ARGS__);      \
            return PLANT_E_CONFIG;                        \
        }                                                 \
    } while (0)

static int check_config(const plant_config *c, char *err, size_t err_len)
{
    CHECK(c->dt > 0 && c->dt <= 1e-2, "plant: dt = %g s out of range (0, 0.01]", c->dt);
    CHECK(c->cpr_motor >= 4 && c->cpr_motor <= 1000000, "plant: cpr_motor = %u out of range 4..1000000",
          (unsigned)c->cpr_motor);
    CHECK(c->cpr_rotor1 >= 4 && c->cpr_rotor1 <= 1000000,
          "plant: cpr_rotor1 = %u out of range 4..1000000", (unsigned)c->cpr_rotor1);
    CHECK(c->servo_us_released >= 400 && c->servo_us_released <= 2600 &&
              c->servo_us_full >= 400 && c->servo_us_full <= 2600 &&
              fabs(c->servo_us_full - c->servo_us_released) >= 100,
          "plant: servo_us_released/full = %g/%g us: each in 400..2600, at least 100 apart",
          c->servo_us_released, c->servo_us_full);
    CHECK(c->pad_travel_mm > 0 && c->pad_travel_mm <= 100, "plant: pad_travel_mm = %g out of range (0, 100]",
          c->pad_travel_mm);
    CHECK(c->pad_contact_mm >= 0 && c->pad_contact_mm <= c->pad_travel_mm,
          "plant: pad_contact_mm = %g out of range 0..pad_travel_mm", c->pad_contact_mm);
    CHECK(c->pad_k > 0 && c->pad_k <= 1e4, "plant: pad_k = %g N/mm out of range (0, 1e4]", c->pad_k);
    CHECK(c->sensor_v_per_n > 0 && c->sensor_v_per_n <= 10, "plant: sensor_v_per_n = %g out of range (0, 10]",
          c->sensor_v_per_n);
    CHECK(c->sensor_v_max > c->sensor_v_min, "plant: sensor_v_max must exceed sensor_v_min");
    CHECK(c->sensor_offset_v >= c->sensor_v_min && c->sensor_offset_v <= c->sensor_v_max,
          "plant: sensor_offset_v = %g V out of the rails %g..%g", c->sensor_offset_v,
          c->sensor_v_min, c->sensor_v_max);
    if (fx_validate(&c->fx, err, err_len) != 0)
        return PLANT_E_CONFIG;
    return PLANT_OK;
}

static int model_fault(const ss_fault *f, char *err, size_t err_len)
{
    if (err && err_len)
        snprintf(err, err_len,
                 "plant: sim_c rejected the rig (ss_err %d, field %u[%u], allowed %g..%g)",
                 (int)f->code, (unsigned)f->field, (unsigned)f->index, (double)f->lo,
                 (double)f->hi);
    return PLANT_E_MODEL;
}

/* Coefficients that depend on the step. */
static int set_step(plant *p, double dt)
{
    const plant_effects *fx = &p->cfg.fx;
    uint32_t nd = 0;
    if (!(dt > 0) || dt > p->h_max)
        return PLANT_E_STEP;
    if (fx->sensor_delay.enabled) {
        double d = floor(fx->sensor_delay.delay / dt + 0.5);
        if (d >= PLANT_DELAY_MAX)
            return PLANT_E_STEP;
        nd = (uint32_t)d;
    }
    p->dt = dt;
    p->delay_n = nd;
    ss_model_force_step(&p->m, (ss_real)dt);
    p->servo_a = fx->servo.enabled ? fx_lag_factor(dt, fx->servo.tau) : 1.0;
    p->sens_a = fx->sensor.enabled ? fx_lag_factor(dt, fx->sensor.tau) : 1.0;
    if (p->split) {
        p->m_cur_a = 1.0 / (1.0 + dt * p->m_R / p->m_L);
        p->m_cur_b = dt / p->m_L * p->m_cur_a;
    }
    return PLANT_OK;
}

int plant_init(plant *p, const plant_config *c, char *err, size_t err_len)
{
    ss_rig_params rig;
    ss_sim_settings s;
    ss_chain_params full;
    ss_fault f;
    int rc = check_config(c, err, err_len);
    if (rc != PLANT_OK)
        return rc;
    set_err(err, err_len, "");
    memset(p, 0, sizeof *p);
    p->cfg = *c;
    rig = c->rig;
    if (c->fx.bearing.enabled) {
        rig.tc_motor = (ss_real)c->fx.bearing.tc_motor;
        rig.tc_rotor2 = (ss_real)c->fx.bearing.tc_rotor2;
        rig.tc_rotor1 = (ss_real)c->fx.bearing.tc_rotor1;
    }
    if (c->fx.lugre.enabled) {
        rig.fric.law = SS_FRIC_LUGRE;
        rig.fric.sigma0 = (ss_real)c->fx.lugre.sigma0;
        rig.fric.sigma1 = (ss_real)c->fx.lugre.sigma1;
    }
    ss_sim_defaults(&s);
    s.h = (ss_real)c->dt;
    rc = ss_rig_chain(&rig, &full, &f);
    if (rc != SS_OK)
        return model_fault(&f, err, err_len);
    p->h_max = (double)ss_chain_max_stable_step(&full, &s);
    p->split = c->fx.backlash.enabled;
    if (!p->split) {
        rc = ss_model_init(&p->m, &full, &s, &f);
    } else {
        /* rotor 2 + rotor 1 behind a torque drive; the motor lives here */
        ss_chain_params r = full;
        uint8_t j;
        r.n = 2;
        r.drive = SS_DRIVE_TORQUE;
        for (j = 0; j < 2; j++) {
            r.J[j] = full.J[j + 1];
            r.b[j] = full.b[j + 1];
            r.tc[j] = full.tc[j + 1];
        }
        r.k[0] = r.c[0] = 0;
        r.k[1] = full.k[2];
        r.c[1] = full.c[2];
        r.J[2] = r.b[2] = r.tc[2] = r.k[2] = r.c[2] = 0;
        rc = ss_model_init(&p->m, &r, &s, &f);
        p->m_inv_J = 1.0 / (double)rig.J_motor;
        p->m_b = (double)rig.b_motor;
        p->m_tc = (double)rig.tc_motor;
        p->m_k = (double)rig.k_shaft1;
        p->m_c = (double)rig.c_shaft1;
        p->m_half_gap = 0.5 * c->fx.backlash.gap_deg * PL_DEG;
        p->m_w_eps = (double)s.w_eps;
        p->m_R = (double)rig.motor_R;
        p->m_L = (double)rig.motor_L;
        p->m_Ke = (double)rig.motor_Ke;
        p->m_Kt = (double)rig.motor_Kt;
    }
    if (rc != SS_OK) {
        if (rc == SS_E_STEP && err && err_len) {
            snprintf(err, err_len, "plant: dt = %g s above the stable step %g s of this rig",
                     c->dt, p->h_max);
            return PLANT_E_MODEL;
        }
        return model_fault(&f, err, err_len);
    }
    p->dt = -1;
    if (set_step(p, c->dt) != PLANT_OK) {
        set_err(err, err_len, "plant: sensor delay longer than PLANT_DELAY_MAX steps of dt");
        return PLANT_E_CONFIG;
    }
    p->servo_cmd_us = c->servo_us_released;
    p->servo_x = 0;
    p->k_series = fx_series_k(c->pad_k, &c->fx.servo);
    fx_rng_seed(&p->rng, (uint64_t)c->fx.sensor.seed);
    p->temp = c->fx.drift.enabled ? c->fx.drift.temp0 : 0;
    p->out.mu_scale = 1;
    p->out.pad_temp = p->temp;
    p->out.force_v = c->sensor_offset_v;
    return PLANT_OK;
}

double plant_servo_force(const plant_config *c, double us)
{
    double x = (us - c->servo_us_released) / (c->servo_us_full - c->servo_us_released);
    double pen;
    if (x < 0)
        x = 0;
    if (x > 1)
        x = 1;
    pen = x * c->pad_travel_mm - c->pad_contact_mm;
    return pen > 0 ? c->pad_k * pen : 0;
}

static double clamp01(double v)
{
    return !(v > 0) ? 0 : (v > 1 ? 1 : v); /* NaN reads as 0 */
}

/* Absolute angles from sim_c's wrapped last angle, its turns and the twists. */
static void angles(const plant *p, double *th1, double *th2, double *thm)
{
    const ss_model *m = &p->m;
    double t1 = PL_TWO_PI * (double)m->turns + (double)m->x[SS_X_THETA(m)];
    *th1 = t1;
    if (!p->split) {
        *th2 = t1 + (double)m->x[2];
        *thm = *th2 + (double)m->x[1];
    } else {
        *th2 = t1 + (double)m->x[1];
        *thm = *th2 + p->m_phi;
    }
}

double plant_pad_torque(const plant *p)
{
    const ss_model *m = &p->m;
    double t = (double)ss_model_friction_torque(m);
    if (m->stick_mode == SS_STICK_SWITCH && m->slip_dir != 0)
        t -= (double)m->slip_dir * (double)m->tc[m->n - 1]; /* bearing part of the kinetic torque */
    return t;
}

int plant_step(plant *p, double dt, const plant_inputs *in)
{
    const plant_config *c = &p->cfg;
    const plant_effects *fx = &c->fx;
    ss_model *m = &p->m;
    ss_fault f;
    double th1, th2, thm, duty, u, i, w_m, v_s = (double)c->rig.v_supply;
    double x_cmd, pen, normal, scale = 1.0, fs, v;
    if (dt != p->dt && set_step(p, dt) != PLANT_OK)
        return PLANT_E_STEP;

    /* H-bridge: duty of the supply on the motor terminals */
    i = p->split ? p->m_i : (double)m->x[SS_X_I(m)];
    w_m = p->split ? p->m_w : (double)m->x[SS_X_W(m, 0)];
    if (in->enable) {
        duty = clamp01(in->duty_fwd) - clamp01(in->duty_rev);
        u = fx_bridge_u(&fx->hbridge, &fx->brush, duty, v_s, i);
    } else {
        /* outputs off: no current is driven, the terminals float at the
         * back-EMF (clamped by the freewheel diodes to the supply), so the
         * current decays with L/R */
        u = p->m_Ke > 0 ? p->m_Ke * w_m / v_s : (double)m->motor_Ke * w_m / v_s;
        if (u > 1)
            u = 1;
        if (u < -1)
            u = -1;
    }

    /* servo arm and pad contact */
    if (in->servo_us > 0)
        p->servo_cmd_us = in->servo_us;
    x_cmd = (p->servo_cmd_us - c->servo_us_released) / (c->servo_us_full - c->servo_us_released);
    x_cmd = clamp01(x_cmd) * c->pad_travel_mm; /* servo end stops */
    if (fx->servo.enabled)
        p->servo_x = fx_servo_step(p->servo_x, x_cmd, p->servo_a, fx->servo.rate * dt);
    else
        p->servo_x = x_cmd;
    angles(p, &th1, &th2, &thm);
    pen = p->servo_x - c->pad_contact_mm;
    if (fx->runout.enabled) {
        pen += fx_runout_gap(&fx->runout, th1);
        scale *= fx_runout_mu(&fx->runout, th1);
    }
    normal = pen > 0 ? p->k_series * pen : 0;
    if (normal > (double)c->rig.normal_max)
        normal = (double)c->rig.normal_max; /* the pad mount bottoms out */
    if (fx->drift.enabled)
        scale *= fx_drift_mu(&fx->drift, p->temp);

    /* mechanics */
    if (!p->split) {
        if (ss_model_set_input(m, (ss_real)u, (ss_real)normal, &f) != SS_OK)
            return PLANT_E_STEP;
        if (scale != 1.0)
            m->rN = m->r_eff * (ss_real)(normal * scale);
        ss_model_step(m);
    } else {
        double w2 = (double)m->x[SS_X_W(m, 0)], tc, net;
        p->m_phi += dt * (p->m_w - w2);
        p->coupling = fx_backlash_torque(p->m_phi, p->m_w - w2, p->m_half_gap, p->m_k, p->m_c);
        if (ss_model_set_input(m, (ss_real)p->coupling, (ss_real)normal, &f) != SS_OK)
            return PLANT_E_STEP;
        if (scale != 1.0)
            m->rN = m->r_eff * (ss_real)(normal * scale);
        ss_model_step(m);
        tc = p->m_w > p->m_w_eps ? p->m_tc
             : p->m_w < -p->m_w_eps ? -p->m_tc
                                    : p->m_tc * p->m_w / p->m_w_eps;
        net = p->m_Kt * p->m_i - p->coupling - tc;
        p->m_w = (1.0 - dt * p->m_b * p->m_inv_J) * p->m_w + dt * p->m_inv_J * net;
        p->m_i = p->m_cur_a * p->m_i + p->m_cur_b * (u * v_s - p->m_Ke * p->m_w);
    }

    /* pad heating */
    if (fx->drift.enabled) {
        double pw = fabs(plant_pad_torque(p) * (double)m->x[SS_X_W(m, m->n - 1)]);
        p->energy += pw * dt;
        p->temp = fx_drift_temp(&fx->drift, p->temp, pw, dt);
    }

    /* force sensor: dynamics, delay, noise, amplifier rails */
    p->sens_f += p->sens_a * (normal - p->sens_f);
    fs = p->sens_f;
    if (fx->sensor_delay.enabled) {
        uint32_t h = p->delay_head;
        p->delay_buf[h] = fs;
        fs = p->delay_buf[(h + PLANT_DELAY_MAX - p->delay_n) % PLANT_DELAY_MAX];
        p->delay_head = (h + 1) % PLANT_DELAY_MAX;
    }
    v = c->sensor_offset_v + c->sensor_v_per_n * fs;
    if (fx->sensor.enabled && fx->sensor.noise_v > 0)
        v += fx->sensor.noise_v * fx_rng_gauss(&p->rng);
    if (v < c->sensor_v_min)
        v = c->sensor_v_min;
    if (v > c->sensor_v_max)
        v = c->sensor_v_max;

    /* outputs */
    angles(p, &th1, &th2, &thm);
    p->out.t += dt;
    p->out.theta_rotor1 = th1;
    p->out.theta_rotor2 = th2;
    p->out.theta_motor = thm;
    p->out.w_rotor1 = (double)m->x[SS_X_W(m, m->n - 1)];
    p->out.w_rotor2 = (double)m->x[SS_X_W(m, m->n - 2)];
    p->out.w_motor = p->split ? p->m_w : (double)m->x[SS_X_W(m, 0)];
    p->out.current = p->split ? p->m_i : (double)m->x[SS_X_I(m)];
    p->out.v_motor = u * v_s;
    p->out.normal = normal;
    p->out.mu_scale = scale;
    p->out.pad_temp = p->temp;
    p->out.force_v = v;
    p->out.count_motor = (int64_t)floor(thm / PL_TWO_PI * (double)c->cpr_motor);
    p->out.count_rotor1 = (int64_t)floor(th1 / PL_TWO_PI * (double)c->cpr_rotor1);
    p->out.stuck = m->stuck;
    return PLANT_OK;
}

const plant_outputs *plant_out(const plant *p)
{
    return &p->out;
}
