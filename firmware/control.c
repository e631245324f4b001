#include "control.h"

#include <math.h>

#include "config.h"
#include "force.h"
#include "motor.h"
#include "params.h"
#include "safety.h"
#include "state.h"
#include "timebase.h"

#define DT (1.0f / (float)FW_RIG_CONTROL_HZ)
#define RPM_PER_RADS (60.0f / 6.2831853f)
#define TICKS_PER_S 2.0e6f /* Timer1 timestamps */

typedef struct {
    int32_t c;
    uint32_t t;
    uint8_t valid;
    float w;
    float cpr; /* k is for this CPR */
    float k;   /* rad/s for one count per timestamp tick */
} speed_est;

static speed_est est[ENC_N];
static float ramp_sp; /* ramped speed set-point, RPM */
static float speed_i; /* speed PI integrator, duty */
static float force_i; /* force PI integrator, us */
static uint16_t adc_hist[16];
static uint8_t adc_pos;
static uint16_t adc_sum;

void control_init(void)
{
    uint8_t i;
    for (i = 0; i < ENC_N; i++) {
        enc_raw r;
        encoder_read(i, &r);
        est[i].c = r.count;
        est[i].valid = 0;
        est[i].w = 0.0f;
    }
}

uint16_t control_release_us(void)
{
    return (uint16_t)(P(SERVO_MIN_US) + 0.5f);
}

void control_all_off(void)
{
    g.duty_cmd = 0;
    g.speed_loop = 0;
    g.force_loop = 0;
    g.speed_sp = 0.0f;
    g.force_sp = 0.0f;
    speed_i = 0.0f;
    force_i = 0.0f;
    g.duty = motor_set(0);
    g.servo_us = control_release_us();
    servo_write(g.servo_us);
}

void control_start_speed(float rpm)
{
    if (!g.speed_loop) {
        ramp_sp = g.w[ENC_MOTOR] * RPM_PER_RADS;
        speed_i = (float)g.duty * (1.0f / 32767.0f);
        g.speed_loop = 1;
    }
    g.speed_sp = rpm;
}

void control_start_force(float n)
{
    if (!g.force_loop && n > 0.0f) {
        force_i = (float)g.servo_us - P(SERVO_MIN_US);
        g.force_loop = 1;
    }
    if (n <= 0.0f) {
        g.force_loop = 0;
    }
    g.force_sp = n;
}

float control_adc_mean(void)
{
    return (float)adc_sum * (1.0f / 16.0f);
}

static void estimate_speed(uint8_t i, uint32_t now_ts, float cpr)
{
    speed_est *s = &est[i];
    enc_raw r;
    float k;
    if (cpr != s->cpr) {
        s->cpr = cpr;
        s->k = 6.2831853f * TICKS_PER_S / cpr;
    }
    k = s->k;
    encoder_read(i, &r);
    g.count[i] = r.count;
    if (r.count != s->c) {
        if (s->valid) {
            uint32_t dt = r.t - s->t;
            if (dt) {
                /* the 32-bit counts wrap after 2^31 edges (two days at 12 kHz):
                 * their difference modulo 2^32 */
                s->w = (float)(int32_t)((uint32_t)r.count - (uint32_t)s->c) * k / (float)dt;
            }
        }
        s->c = r.count;
        s->t = r.t;
        s->valid = 1;
    } else if (s->valid) {
        /* no edge since the last one: the speed is at most one count over
         * the time since it (decays to zero while sticking) */
        uint32_t since = now_ts - s->t;
        if (since > (uint32_t)ENC_STALE_MS * 2000u) {
            s->w = 0.0f;
        } else if (since) {
            float bound = k / (float)since;
            if (s->w > bound) {
                s->w = bound;
            } else if (s->w < -bound) {
                s->w = -bound;
            }
        }
    }
    g.w[i] = s->w;
}

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static int16_t speed_pi(void)
{
    const float step = P(SPEED_RAMP) * DT;
    float e, u, usat;
    ramp_sp += clampf(g.speed_sp - ramp_sp, -step, step);
    e = ramp_sp - g.w[ENC_MOTOR] * RPM_PER_RADS;
    u = P(SPEED_KP) * e + speed_i;
    usat = clampf(u, -1.0f, 1.0f);
    /* anti-windup: integrate unless saturated and the error pushes further */
    if (usat == u || (u > 1.0f && e < 0.0f) || (u < -1.0f && e > 0.0f)) {
        speed_i = clampf(speed_i + P(SPEED_KI) * e * DT, -1.0f, 1.0f);
    }
    if (usat != u) {
        g.saturated = 1;
    }
    return (int16_t)(usat * 32767.0f);
}

static uint16_t force_pi(void)
{
    const float span = P(SERVO_MAX_US) - P(SERVO_MIN_US);
    float e = g.force_sp - g.force;
    float u = P(FORCE_KP) * e + force_i;
    float usat = clampf(u, 0.0f, span);
    if (usat == u || (u > span && e < 0.0f) || (u < 0.0f && e > 0.0f)) {
        force_i = clampf(force_i + P(FORCE_KI) * e * DT, 0.0f, span);
    }
    if (usat != u) {
        g.saturated = 1;
    }
    return (uint16_t)(P(SERVO_MIN_US) + usat + 0.5f);
}

void control_step(uint32_t now_ms)
{
    uint32_t now_ts = ts_now();
    uint16_t raw;
    int16_t duty;
    uint16_t us;

    estimate_speed(ENC_MOTOR, now_ts, P(CPR_MOTOR));
    estimate_speed(ENC_ROTOR, now_ts, P(CPR_ROTOR));

    raw = force_sample();
    g.adc_raw = raw;
    adc_sum = (uint16_t)(adc_sum - adc_hist[adc_pos] + raw);
    adc_hist[adc_pos] = raw;
    adc_pos = (uint8_t)((adc_pos + 1u) & 15u);
    g.force = ((float)raw - P(FORCE_OFFSET)) * P(FORCE_GAIN);

    g.saturated = 0;
    if (safety_check(now_ms)) {
        return; /* tripped: safety_check turned everything off */
    }
    duty = 0;
    if (g.mode == FW_MODE_RIG) {
        duty = g.speed_loop ? speed_pi() : g.duty_cmd;
    }
    g.duty = motor_set(duty);

    us = control_release_us();
    if (g.mode == FW_MODE_RIG && g.force_loop) {
        us = force_pi();
    }
    if (us != g.servo_us) {
        g.servo_us = us;
        servo_write(us);
    }
}
