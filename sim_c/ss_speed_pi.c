#include "ss_speed_pi.h"
#include <stddef.h>

#include "ss_math.h"

#define SS_RPM_PER_RADS SS_R(9.54929658551372) /* 60 / (2 pi) */

void ss_speed_pi_init(ss_speed_pi *c, ss_real kp, ss_real ki, ss_real ramp, ss_real dt,
                      uint32_t steps_per_tick, uint16_t pwm_levels)
{
    c->kp = kp;
    c->ki = ki;
    c->ramp = ramp;
    c->dt = dt;
    c->steps_per_tick = steps_per_tick;
    c->pwm_levels = pwm_levels;
    c->setpoint = c->ramp_sp = c->integ = c->duty = 0;
    c->saturated = 0;
}

static ss_real clamp(ss_real v, ss_real lo, ss_real hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

void ss_speed_pi_tick(ss_speed_pi *c, ss_model *m)
{
    ss_real step = c->ramp * c->dt, e, u, usat;
    ss_fault fault;
    c->ramp_sp += clamp(c->setpoint - c->ramp_sp, -step, step);
    e = c->ramp_sp - m->x[SS_X_W(m, 0)] * SS_RPM_PER_RADS;
    u = c->kp * e + c->integ;
    usat = clamp(u, -1, 1);
    /* anti-windup as the firmware: integrate unless saturated and e pushes further */
    if (usat == u || (u > 1 && e < 0) || (u < -1 && e > 0))
        c->integ = clamp(c->integ + c->ki * e * c->dt, -1, 1);
    c->saturated = (usat != u);
    if (c->pwm_levels) { /* motor_set rounds the magnitude; the sign is a direction pin */
        ss_real q = SS_FLOOR(SS_FABS(usat) * (ss_real)c->pwm_levels + SS_R(0.5)) /
                    (ss_real)c->pwm_levels;
        usat = (usat < 0) ? -q : q;
    }
    c->duty = usat;
    /* |usat| <= 1 and the normal force is the model's own: cannot be rejected */
    (void)ss_model_set_input(m, usat, m->normal, &fault);
    ss_model_run(m, c->steps_per_tick);
}

void ss_speed_pi_run(ss_speed_pi *c, ss_model *m, uint32_t n_ticks)
{
    while (n_ticks--)
        ss_speed_pi_tick(c, m);
}

void ss_speed_pi_record(ss_speed_pi *c, ss_model *m, uint32_t n_rec, uint32_t ticks_per_rec,
                        ss_real *xs, ss_real *duty)
{
    uint32_t r, i, nx = 2u * m->n + 4u;
    for (r = 0; r < n_rec; r++) {
        ss_speed_pi_run(c, m, ticks_per_rec);
        for (i = 0; i < nx; i++)
            xs[(size_t)r * nx + i] = m->x[i];
        duty[r] = c->duty;
    }
}
