/* HIL image: the board steps one sim_c model against the host (protocol.h).
 * The Timer1 compare ISR only counts ticks; each step runs here, in the
 * foreground, between command frames, so commands always land on a step
 * boundary: new inputs apply from the step after `input_step` steps. */
#include "config.h"
/* the whole file: PlatformIO's uno env compiles all of firmware/ (rig image) */
#if FW_BUILD_HIL
#include "hil.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <string.h>
#include <util/atomic.h>

#include "params.h"
#include "protocol.h"
#include "protocol_io.h"
#include "safety.h"
#include "sim.h"
#include "state.h"
#include "telemetry.h"
#include "timebase.h"

#define T1_HZ 2000000UL /* Timer1 clock: 16 MHz / 8 */
#define RATE_MIN 50u
#define RATE_MAX 4000u
#define RPM_PER_RAD_S (float)(60.0 / 6.283185307179586)

static volatile uint16_t ticks; /* Timer1 compare matches while running */

/* The model and, while a configuration is built, the parameter set it comes
 * from: the set is dead once its chain exists, so it shares the model's RAM
 * (the 2 KB cannot hold the N-DOF string's arrays more often than needed). */
static union {
    ss_model m;
    union {
        ss_rig_params rig;
        ss_ds2_params ds2;
        ss_dsn_params dsn;
    } p;
} mem;

/* Per model (rig, ds2, then dsn by n_dof) the index in rates[] of the
 * smallest rate whose step ss_model_init accepts (N_RATES: none), found at
 * boot, so that HIL_CONFIG checks it without building a chain first. */
static uint8_t min_rate[SS_MAX_DOF + 1];

static struct {
    uint8_t model;    /* fw_hil_model */
    uint16_t rate_hz;
    uint16_t period;  /* Timer1 counts per step */
    uint8_t running;
    uint32_t target;  /* pause when the model's steps reach it; FW_HIL_RUN_FREE: never */
    uint16_t seen;    /* ticks taken by the foreground */
    uint32_t input_step;
    uint8_t x_off;    /* telemetry's x chunk */
} h;

ISR(TIMER1_COMPA_vect)
{
    ticks++;
}

/* Timer1 ticks and count, read together: a compare match whose ISR has not
 * run yet (flag set, count just past 0) is counted. */
static uint16_t t1_stamp(uint16_t *count)
{
    uint16_t t, k;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        t = TCNT1;
        k = ticks;
        if ((TIFR1 & (1u << OCF1A)) && t < h.period / 2u) k++;
    }
    *count = t;
    return k;
}

static void timer_stop(void)
{
    TCCR1B = (uint8_t)(1u << WGM12); /* CTC, clock stopped */
    TIFR1 = (uint8_t)(1u << OCF1A);
    h.running = 0;
}

static void timer_start(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        TCNT1 = 0;
        OCR1A = (uint16_t)(h.period - 1u);
        TIFR1 = (uint8_t)(1u << OCF1A);
        ticks = 0;
        h.seen = 0;
        TCCR1B = (uint8_t)((1u << WGM12) | (1u << CS11));
    }
    h.running = 1;
}

static uint8_t is_string(void)
{
    return h.model != FW_HIL_RIG;
}

/* The chain of a model with sim_c's defaults (FW_HIL_PERTURB: a test build
 * with the main stiffness scaled, which the host's comparison must catch).
 * Overwrites the model. */
static void chain_of(uint8_t model, uint8_t n_dof, ss_chain_params *c)
{
#ifndef FW_HIL_PERTURB
#define FW_HIL_PERTURB 1
#endif
    if (model == FW_HIL_RIG) {
        ss_rig_defaults(&mem.p.rig);
        mem.p.rig.k_shaft2 *= (float)FW_HIL_PERTURB;
        ss_rig_chain(&mem.p.rig, c, NULL);
    } else if (model == FW_HIL_DS2) {
        ss_ds2_defaults(&mem.p.ds2);
        mem.p.ds2.k *= (float)FW_HIL_PERTURB;
        ss_ds2_chain(&mem.p.ds2, c, NULL);
    } else {
        ss_dsn_defaults(&mem.p.dsn);
        mem.p.dsn.n_dof = n_dof;
        mem.p.dsn.shear_modulus *= (float)FW_HIL_PERTURB;
        ss_dsn_chain(&mem.p.dsn, c, NULL);
    }
}

static void settings_of(uint16_t rate_hz, ss_sim_settings *s)
{
    ss_sim_defaults(s);
    s->h = 1.0f / (float)rate_hz;
}

/* The step rates: the divisors of T1_HZ in 50..4000 (OCR1A = T1_HZ / rate - 1
 * fits 16 bits), ascending. A table: 32-bit divisions cost ~600 cycles each. */
static const uint16_t rates[] PROGMEM = {50,  64,  80,  100,  125,  160,  200,  250,  320,  400,
                                         500, 625, 800, 1000, 1250, 1600, 2000, 2500, 3125, 4000};
#define N_RATES (sizeof rates / sizeof rates[0])


static uint8_t table_index(uint8_t model, uint8_t n_dof)
{
    return model == FW_HIL_DSN ? n_dof : model;
}

/* The model at rest with h = 1 / rate, paused; the checks are done (the
 * defaults pass sim_c's, min_rate the step's), so ss_model_init succeeds. */
static void __attribute__((noinline)) build(uint8_t model, uint8_t n_dof, uint16_t rate_hz)
{
    ss_chain_params c;
    ss_sim_settings s;
    timer_stop();
    chain_of(model, n_dof, &c);
    settings_of(rate_hz, &s);
    ss_model_init(&mem.m, &c, &s, NULL);
    h.model = model;
    h.rate_hz = rate_hz;
    h.period = (uint16_t)(T1_HZ / rate_hz);
    h.target = 0;
    h.input_step = 0;
    h.x_off = 0;
}

/* A checked HIL_CONFIG waiting for hil_after_command. */
static struct {
    uint8_t pending, seq;
    fw_hil_config a;
} cfg;

/* HIL_CONFIG: every check before anything changes, so that a NACK leaves the
 * model as it was. The model is built and the ACK sent after the command
 * handler returns: the chain then does not sit on the protocol's stack. */
static void configure(uint8_t seq, const fw_hil_config *req)
{
    fw_hil_config a = *req;
    uint8_t i, lo;
    if (a.model > FW_HIL_DSN) {
        proto_nack(FW_CMD_HIL_CONFIG, seq, FW_E_RANGE, 0, 0.0f, (float)FW_HIL_DSN);
        return;
    }
    if (a.model == FW_HIL_DSN && (a.n_dof < 2 || a.n_dof > SS_MAX_DOF)) {
        proto_nack(FW_CMD_HIL_CONFIG, seq, FW_E_RANGE, 1, 2.0f, (float)SS_MAX_DOF);
        return;
    }
    for (i = 0; i < N_RATES && pgm_read_word(&rates[i]) != a.rate_hz; i++) {
    }
    if (i == N_RATES) {
        proto_nack(FW_CMD_HIL_CONFIG, seq, FW_E_RANGE, 2, (float)RATE_MIN, (float)RATE_MAX);
        return;
    }
    lo = min_rate[table_index(a.model, a.n_dof)];
    if (i < lo) { /* the step is above the model's stable step; lo 0: no rate passes */
        proto_nack(FW_CMD_HIL_CONFIG, seq, FW_E_RANGE, 2,
                   lo < N_RATES ? (float)pgm_read_word(&rates[lo]) : 0.0f, (float)RATE_MAX);
        return;
    }
    if (g.streaming && (g.stream_hz > a.rate_hz || a.rate_hz % g.stream_hz != 0)) {
        /* the running stream's rate must still divide the step rate */
        proto_nack(FW_CMD_HIL_CONFIG, seq, FW_E_STATE, 2, 0.0f, 0.0f);
        return;
    }
    cfg.a = a;
    cfg.seq = seq;
    cfg.pending = 1;
}

void hil_after_command(void)
{
    if (!cfg.pending) {
        return;
    }
    cfg.pending = 0;
    build(cfg.a.model, cfg.a.n_dof, cfg.a.rate_hz);
    g.stream_div = g.streaming ? (uint16_t)(cfg.a.rate_hz / g.stream_hz) : 1u;
    g.stream_cnt = 0;
    g.speed_sp = 0.0f;
    g.force_sp = 0.0f;
    cfg.a.n_dof = mem.m.n;
    proto_ack(FW_CMD_HIL_CONFIG, cfg.seq, &cfg.a, sizeof cfg.a);
}

/* Index in rates[] of the smallest rate whose step ss_model_init accepts:
 * the same test, h <= ss_chain_max_stable_step, which does not depend on h.
 * Not inlined, like build: one chain on the stack at a time. */
static uint8_t __attribute__((noinline)) slowest_rate(uint8_t model, uint8_t n_dof)
{
    ss_chain_params c;
    ss_sim_settings s;
    float h_max;
    uint8_t i;
    ss_sim_defaults(&s);
    chain_of(model, n_dof, &c);
    h_max = ss_chain_max_stable_step(&c, &s);
    for (i = 0; i < N_RATES && !(1.0f / (float)pgm_read_word(&rates[i]) <= h_max); i++) {
    }
    return i;
}

void hil_init(void)
{
    uint8_t k;
    TCCR1A = 0;
    TIMSK1 = (uint8_t)(1u << OCIE1A);
    for (k = 0; k <= SS_MAX_DOF; k++) {
        min_rate[k] = slowest_rate(k < 2 ? k : FW_HIL_DSN, k);
    }
    build(FW_HIL_RIG, 3, 1000);
}

uint16_t hil_rate_hz(void)
{
    return h.rate_hz;
}

uint8_t hil_running(void)
{
    return h.running;
}

void hil_stream_restart(void)
{
    h.x_off = 0;
}

uint8_t hil_due(void)
{
    return h.running && ticks != h.seen;
}

/* Inputs take effect now: the foreground is between steps. The values are
 * range-checked by the caller, so ss_model_set_input accepts them. */
static void apply(float u, float normal)
{
    ss_model_set_input(&mem.m, u, normal, NULL);
    h.input_step = mem.m.steps;
}

void hil_inputs_off(void)
{
    g.speed_sp = 0.0f;
    g.force_sp = 0.0f;
    apply(0.0f, 0.0f);
}

void hil_mode_idle(void)
{
    timer_stop();
    hil_inputs_off();
}

void hil_safety(uint32_t now_ms)
{
    if ((mem.m.u != 0.0f || mem.m.normal != 0.0f) && safety_host_silent(now_ms)) {
        g.flags |= FW_F_TIMEOUT;
        hil_inputs_off();
    }
}

/* What the load cell reads: whole ADC counts through FORCE_GAIN, offset 0. */
static float force_reading(void)
{
    float gain = P(FORCE_GAIN);
    float c = mem.m.normal / gain + 0.5f;
    if (c > 1023.0f) c = 1023.0f;
    return (float)(uint16_t)c * gain;
}

static void send_telemetry(uint32_t t_us, uint16_t cycles)
{
    fw_hil_telemetry t;
    uint8_t nx = (uint8_t)(2u * mem.m.n + 4u);
    t.step = mem.m.steps;
    t.t_us = t_us;
    t.count_top = ss_model_encoder_count(&mem.m, 0, (uint16_t)P(CPR_MOTOR));
    t.count_bit = ss_model_encoder_count(&mem.m, (uint8_t)(mem.m.n - 1u), (uint16_t)P(CPR_ROTOR));
    t.force = force_reading();
    t.u = mem.m.u;
    t.normal = mem.m.normal;
    t.input_step = h.input_step;
    t.step_cycles = cycles;
    t.slip_dir = mem.m.slip_dir;
    t.stuck = mem.m.stuck;
    t.x_off = h.x_off;
    t.x_count = (uint8_t)(nx - h.x_off < FW_HIL_TLM_X ? nx - h.x_off : FW_HIL_TLM_X);
    memcpy(t.x, &mem.m.x[h.x_off], t.x_count * sizeof(float));
    memset(&t.x[t.x_count], 0, (FW_HIL_TLM_X - t.x_count) * sizeof(float));
    h.x_off = (uint8_t)(h.x_off + t.x_count);
    if (h.x_off >= nx) h.x_off = 0;
    t.flags = state_flags(); /* last: sending clears the since-frame flags */
    telemetry_send(FW_MSG_HIL_TELEMETRY, &t, sizeof t);
}

void hil_step(void)
{
    uint16_t t0, t1, k1, k0 = t1_stamp(&t0), missed = (uint16_t)(k0 - h.seen - 1u);
    uint32_t t_us = us_now(), cyc;
    h.seen = k0;
    if (missed) { /* the step starts more than one period late */
        uint32_t o = (uint32_t)g.overruns + missed;
        g.overruns = (uint16_t)(o > 0xFFFFu ? 0xFFFFu : o);
        g.since_frame |= FW_F_OVERRUN;
    }
    ss_model_step(&mem.m);
    k1 = t1_stamp(&t1);
    /* Timer1 counts (8 CPU cycles each) across the period boundaries passed */
    cyc = ((uint32_t)(uint16_t)(k1 - k0) * h.period + t1 - t0) * 8u;
    if (cyc > 0xFFFFu) cyc = 0xFFFFu;
    if (cyc > g.worst_step_cycles) g.worst_step_cycles = (uint16_t)cyc;
    g.steps++;
    if (mem.m.steps == h.target) timer_stop();
    if (telemetry_due()) send_telemetry(t_us, (uint16_t)cyc);
}

static void run(uint8_t seq, uint32_t n)
{
    fw_hil_run r;
    if (g.mode != FW_MODE_HIL) {
        proto_nack(FW_CMD_HIL_RUN, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        return;
    }
    if (n != FW_HIL_RUN_FREE && n > FW_HIL_RUN_FREE - 1u - mem.m.steps) {
        /* the target step must stay below FW_HIL_RUN_FREE */
        proto_nack(FW_CMD_HIL_RUN, seq, FW_E_RANGE, 0, 0.0f,
                   (float)(FW_HIL_RUN_FREE - 1u - mem.m.steps));
        return;
    }
    if (n == 0) {
        timer_stop();
        h.target = mem.m.steps;
    } else {
        h.target = (n == FW_HIL_RUN_FREE) ? n : mem.m.steps + n;
        if (!h.running) timer_start();
    }
    r.step = mem.m.steps;
    r.target = h.target;
    proto_ack(FW_CMD_HIL_RUN, seq, &r, sizeof r);
}

/* not inlined: its 89-byte reply stays off the HIL_CONFIG path's stack */
static void __attribute__((noinline)) state(uint8_t seq, uint8_t off)
{
    struct {
        uint8_t cmd;
        fw_hil_state s;
    } FW_PACKED r;
    uint8_t nx = (uint8_t)(2u * mem.m.n + 4u);
    if (off > nx) {
        proto_nack(FW_CMD_HIL_STATE, seq, FW_E_RANGE, 0, 0.0f, (float)nx);
        return;
    }
    memset(&r, 0, sizeof r);
    r.cmd = FW_CMD_HIL_STATE;
    r.s.step = mem.m.steps;
    r.s.model = h.model;
    r.s.n = mem.m.n;
    r.s.nx = nx;
    r.s.x_off = off;
    r.s.x_count = (uint8_t)(nx - off < FW_HIL_STATE_CHUNK ? nx - off : FW_HIL_STATE_CHUNK);
    r.s.slip_dir = mem.m.slip_dir;
    r.s.stuck = mem.m.stuck;
    r.s.running = h.running;
    r.s.turns = mem.m.turns;
    r.s.u = mem.m.u;
    r.s.normal = mem.m.normal;
    memcpy(r.s.x, &mem.m.x[off], r.s.x_count * sizeof(float));
    proto_ack_whole(seq, &r, sizeof r);
}

void hil_command(uint8_t id, uint8_t seq, const uint8_t *pl)
{
    if (id == FW_CMD_HIL_CONFIG) {
        fw_hil_config c;
        memcpy(&c, pl, sizeof c);
        configure(seq, &c);
    } else if (id == FW_CMD_HIL_RUN) {
        uint32_t n;
        memcpy(&n, pl, sizeof n);
        run(seq, n);
    } else if (id == FW_CMD_HIL_STATE) {
        state(seq, pl[0]);
    } else if (id == FW_CMD_SET_DUTY) {
        int16_t d;
        memcpy(&d, pl, 2);
        if (d < -32767) {
            proto_nack(id, seq, FW_E_RANGE, 0, -32767.0f, 32767.0f);
        } else if (g.mode != FW_MODE_HIL || is_string()) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            apply((float)d / 32767.0f, mem.m.normal);
            safety_clear_timeout();
            proto_ack(id, seq, &d, 2);
        }
    } else if (id == FW_CMD_SET_SPEED) {
        float rpm = proto_f32(pl), lim = mem.m.w_max * RPM_PER_RAD_S, u;
        if (!proto_in_range(rpm, -lim, lim)) {
            proto_nack(id, seq, FW_E_RANGE, 0, -lim, lim);
        } else if (g.mode != FW_MODE_HIL || !is_string()) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            u = rpm * (float)(6.283185307179586 / 60.0);
            /* the conversion may round one ulp past the limit the range allows */
            if (u > mem.m.w_max) u = mem.m.w_max;
            if (u < -mem.m.w_max) u = -mem.m.w_max;
            apply(u, mem.m.normal);
            g.speed_sp = rpm;
            safety_clear_timeout();
            proto_ack(id, seq, &rpm, 4);
        }
    } else { /* FW_CMD_SET_FORCE */
        float n = proto_f32(pl);
        if (!proto_in_range(n, 0.0f, mem.m.normal_max)) {
            proto_nack(id, seq, FW_E_RANGE, 0, 0.0f, mem.m.normal_max);
        } else if (g.mode != FW_MODE_HIL) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            apply(mem.m.u, n);
            g.force_sp = n;
            safety_clear_timeout();
            proto_ack(id, seq, &n, 4);
        }
    }
}
#endif
