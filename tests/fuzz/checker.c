/* Reference model of the rig image's protocol and safety rules, written from
 * firmware/protocol.h and firmware/README.md. It takes the firmware's state
 * before each frame and control step (snapshots of g, g_param and the
 * hardware layer), predicts the reply and the state after, and compares. */
#include "checker.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr/io.h>
#include <avr/wdt.h>

#include "config.h"
#include "hal.h"
#include "params.h"
#include "protocol.h"
#include "state.h"
#include "wire.h"

#define RPM_TO_RADS (6.2831853f / 60.0f)
#define N_TX 4                /* frames kept per frame or step; one is the most allowed */
#define RX_KEEP 512           /* received frame bytes kept; longer frames are too long anyway */
#define LOG_FRAMES 12         /* the last frames in and out, printed on a failure */
#define EE_IMAGE_N (6 + 4 * FW_PARAM_COUNT) /* magic, version, count, values, crc */

/* ---- the parameter table of protocol.h ---- */

static const struct {
    const char *name;
    float def, lo, hi;
    uint8_t idle;
} par[FW_PARAM_COUNT] = {
#define ROW(name, id, unit, d, l, h, w) {#name, d, l, h, w == FW_PW_IDLE},
    FW_PARAM_LIST(ROW)
#undef ROW
};

static void range_in(const float *t, int id, float *lo, float *hi)
{
    *lo = par[id].lo;
    *hi = par[id].hi;
    if (id == FW_P_SERVO_MIN_US) {
        *hi = t[FW_P_SERVO_MAX_US];
    } else if (id == FW_P_SERVO_MAX_US) {
        *lo = t[FW_P_SERVO_MIN_US];
    }
}

static int in_range(float v, float lo, float hi)
{
    return v >= lo && v <= hi;
}

static int valid_in(const float *t, int id)
{
    float lo, hi;
    range_in(t, id, &lo, &hi);
    return in_range(t[id], lo, hi);
}

static int same_f(float a, float b)
{
    return memcmp(&a, &b, sizeof a) == 0;
}

/* ---- what the checker compares ---- */

typedef struct {
    uint8_t mode, speed_loop, force_loop, streaming, saturated;
    uint16_t flags, since_frame, stream_hz, stream_div;
    float speed_sp, force_sp;
    int16_t duty_cmd, duty, hw_duty;
    uint16_t servo_us, hw_servo;
    float param[FW_PARAM_COUNT];
    float w[ENC_N], force;
    int32_t count[ENC_N];
    uint32_t steps;
    uint16_t overruns, rx_errors, repeats, tx_dropped, worst, rx_overflows;
} snap;

static void take(snap *s)
{
    memset(s, 0, sizeof *s);
    s->mode = g.mode;
    s->speed_loop = g.speed_loop;
    s->force_loop = g.force_loop;
    s->streaming = g.streaming;
    s->saturated = g.saturated;
    s->flags = g.flags;
    s->since_frame = g.since_frame;
    s->stream_hz = g.stream_hz;
    s->stream_div = g.stream_div;
    s->speed_sp = g.speed_sp;
    s->force_sp = g.force_sp;
    s->duty_cmd = g.duty_cmd;
    s->duty = g.duty;
    s->hw_duty = hal.motor_applied;
    s->servo_us = g.servo_us;
    s->hw_servo = hal.servo_us;
    memcpy(s->param, g_param, sizeof s->param);
    memcpy(s->w, g.w, sizeof s->w);
    s->force = g.force;
    memcpy(s->count, g.count, sizeof s->count);
    s->steps = g.steps;
    s->overruns = g.overruns;
    s->rx_errors = g.rx_errors;
    s->repeats = g.repeats;
    s->tx_dropped = g.tx_dropped;
    s->worst = g.worst_step_cycles;
    s->rx_overflows = hal.rx_overflows;
}

static int busy(const snap *s)
{
    return s->duty != 0 || s->duty_cmd != 0 || s->speed_loop || s->force_loop;
}

/* reported flags: latched | since the last frame | live */
static uint16_t flags_of(const snap *s, uint16_t since)
{
    uint16_t f = (uint16_t)(s->flags | since);
    if (s->streaming) f |= FW_F_STREAMING;
    if (s->speed_loop) f |= FW_F_SPEED_LOOP;
    if (s->force_loop) f |= FW_F_FORCE_LOOP;
    if (s->saturated) f |= FW_F_SATURATED;
    return f;
}

/* ---- the model's own state ---- */

typedef struct {
    uint8_t raw[FW_MAX_FRAME + 8];
    size_t n;
    uint8_t pkt[FW_MAX_PACKET];
    int len; /* packet length */
} frame_t;

typedef struct {
    uint8_t used, out;
    size_t n;
    uint8_t b[32];
} log_entry;

static struct {
    uint8_t armed, in_poll, in_step;
    uint8_t reset_cause;
    uint32_t now;
    uint32_t alive_ms; /* last valid command with a known id */
    struct {
        uint8_t valid, kept; /* kept: its reply is answered again to a repeat */
        uint8_t id, seq;
        uint16_t crc;
        uint32_t at;
        frame_t reply;
    } last;
    uint16_t rx_errors, repeats;
    uint16_t adc[16];
    uint8_t adc_pos;
    uint16_t stream_cnt;
    uint8_t tlm_seq;
    /* the frame coming in, and the complete one whose reply is awaited */
    uint8_t rx[RX_KEEP];
    size_t rx_n;
    uint8_t pending;
    uint8_t in[RX_KEEP];
    size_t in_n;
    snap pre;
    uint8_t ee_pre[EE_IMAGE_N]; /* the EEPROM image's bytes before */
    uint32_t ee_writes_pre;
    /* frames queued since the last frame or step began */
    frame_t tx[N_TX];
    int n_tx;
    snap step_pre;
    uint8_t room_pre;
    /* for the failure report */
    log_entry log[LOG_FRAMES];
    int log_at;
} m;

/* kept as bytes, printed by chk_fail */
static void log_bytes(uint8_t out, const uint8_t *b, size_t n)
{
    log_entry *e = &m.log[m.log_at++ % LOG_FRAMES];
    e->used = 1;
    e->out = out;
    e->n = n;
    memcpy(e->b, b, n < sizeof e->b ? n : sizeof e->b);
}

void chk_fail(const char *fmt, ...)
{
    va_list ap;
    int i;
    fprintf(stderr, "\n==== fuzz checker: ");
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, "\n     board time %u ms; the last frames (in: to the board, without "
            "delimiters; out: from it):\n", m.now);
    for (i = 0; i < LOG_FRAMES; i++) {
        const log_entry *e = &m.log[(m.log_at + i) % LOG_FRAMES];
        size_t k;
        if (!e->used) {
            continue;
        }
        fprintf(stderr, "     %s %3zu:", e->out ? "out" : "in ", e->n);
        for (k = 0; k < e->n && k < sizeof e->b; k++) {
            fprintf(stderr, " %02x", e->b[k]);
        }
        fprintf(stderr, "%s\n", e->n > sizeof e->b ? " ..." : "");
    }
    fprintf(stderr, "     mode %u flags %#x duty_cmd %d duty %d speed_loop %u (%g RPM) force_loop %u "
            "(%g N) servo %u us\n", g.mode, g.flags, g.duty_cmd, g.duty, g.speed_loop,
            (double)g.speed_sp, g.force_loop, (double)g.force_sp, g.servo_us);
    abort();
}

/* bytes as hex, cut to what fits in out */
static const char *hex(char *out, size_t cap, const uint8_t *b, size_t n)
{
    static const char digits[] = "0123456789abcdef";
    size_t i, at = 0;
    for (i = 0; i < n && at + 4 <= cap; i++) {
        out[at++] = digits[b[i] >> 4];
        out[at++] = digits[b[i] & 15u];
        out[at++] = ' ';
    }
    out[at ? at - 1 : 0] = 0;
    return out;
}

static const char *cmd_name(uint8_t id)
{
    static const char *names[] = {
        "unknown command", "PING", "VERSION", "SET_MODE", "SET_DUTY", "SET_SPEED", "SET_FORCE",
        "STREAM", "GET_PARAM", "SET_PARAM", "SAVE_PARAMS", "CAL_TARE", "CAL_GAIN", "STATUS",
        "STOP", "HIL_CONFIG", "HIL_RUN", "HIL_STATE", "SET_PARAMS"};
    return id < sizeof names / sizeof names[0] ? names[id] : "unknown command";
}

static int known(uint8_t id)
{
    return id >= FW_CMD_PING && id <= FW_CMD_SET_PARAMS;
}

static int read_only(uint8_t id)
{
    return id == FW_CMD_PING || id == FW_CMD_VERSION || id == FW_CMD_STATUS ||
           id == FW_CMD_GET_PARAM || id == FW_CMD_HIL_STATE;
}

/* Parses a whole frame as sent: 0x00, COBS without zeros, 0x00, a packet
 * of 4..FW_MAX_PACKET bytes with a good CRC. */
static void parse_out(const uint8_t *f, size_t n, frame_t *out)
{
    uint16_t crc;
    if (n < 3 || n > sizeof out->raw || f[0] != 0 || f[n - 1] != 0 || memchr(f + 1, 0, n - 2)) {
        chk_fail("sent frame of %zu bytes not delimited by 0x00 at both ends (or 0x00 inside)", n);
    }
    memcpy(out->raw, f, n);
    out->n = n;
    out->len = wire_cobs_decode(f + 1, n - 2, out->pkt, sizeof out->pkt);
    if (out->len < 4) {
        chk_fail("sent frame of %zu bytes: bad COBS or shorter than id+seq+crc", n);
    }
    crc = wire_crc16(out->pkt, (size_t)out->len - 2);
    if (out->pkt[out->len - 2] != (uint8_t)crc || out->pkt[out->len - 1] != (uint8_t)(crc >> 8)) {
        chk_fail("sent frame (id %#x): bad CRC", out->pkt[0]);
    }
}

/* ---- expectations ---- */

enum { LOHI_ANY, LOHI_EXACT, LOHI_NEAR };

typedef struct {
    const char *what;  /* the command, for the messages */
    uint8_t ack;       /* 1: an ACK is right, 0: a NACK is */
    uint8_t err, field, lohi;
    float lo, hi;
    uint8_t pl[64];    /* ACK payload */
    size_t pl_n;
    snap post;         /* the state after an ACK (after a NACK: unchanged) */
    uint8_t writes_ee; /* SAVE_PARAMS: the EEPROM image is written */
} expect;

static void nack(expect *e, uint8_t err, uint8_t field)
{
    e->ack = 0;
    e->err = err;
    e->field = field;
    e->lohi = LOHI_ANY;
}

static void nack_range(expect *e, uint8_t err, uint8_t field, float lo, float hi, uint8_t how)
{
    nack(e, err, field);
    e->lo = lo;
    e->hi = hi;
    e->lohi = how;
}

static void ack(expect *e, const void *p, size_t n)
{
    e->ack = 1;
    if (n) {
        memcpy(e->pl + 1, p, n);
    }
    e->pl_n = n + 1;
}

static float f32_at(const uint8_t *p)
{
    float v;
    memcpy(&v, p, 4);
    return v;
}

static float adc_mean(void)
{
    unsigned sum = 0, i;
    for (i = 0; i < 16; i++) {
        sum += m.adc[i];
    }
    return (float)sum / 16.0f;
}

/* The brake released: the servo pulse is SERVO_MIN_US to the nearest us. */
static void released(const char *what, snap *s, const snap *got)
{
    if (!(fabsf((float)got->servo_us - s->param[FW_P_SERVO_MIN_US]) <= 0.5f)) {
        chk_fail("%s: servo at %u us, the brake is not released (SERVO_MIN_US %g)", what,
                 got->servo_us, (double)s->param[FW_P_SERVO_MIN_US]);
    }
    s->servo_us = got->servo_us;
    s->hw_servo = got->servo_us;
}

/* Motor off, brake released, loops and set-points cleared. */
static void all_off(const char *what, snap *s, const snap *got)
{
    s->duty_cmd = 0;
    s->duty = 0;
    s->hw_duty = 0;
    s->speed_loop = 0;
    s->force_loop = 0;
    s->speed_sp = 0.0f;
    s->force_sp = 0.0f;
    released(what, s, got);
}

/* SET_PARAMS / SET_PARAM: all checked in the set as it would be after, each
 * entry in turn (range, limit under a running loop, idle-only), then all or
 * none. An id given twice: its last value counts. */
static void model_set_params(expect *e, const snap *pre, uint8_t cmd, const uint8_t *pl, size_t n)
{
    float cand[FW_PARAM_COUNT];
    size_t k = n / 5, i;
    if (n % 5 || k == 0 || k > FW_PARAM_COUNT) {
        nack(e, FW_E_BAD_LENGTH, 0);
        return;
    }
    memcpy(cand, pre->param, sizeof cand);
    for (i = 0; i < k; i++) {
        uint8_t id = pl[5 * i];
        if (id >= FW_PARAM_COUNT) {
            nack(e, FW_E_UNKNOWN_PARAM, id);
            return;
        }
        cand[id] = f32_at(pl + 5 * i + 1);
    }
    for (i = 0; i < k; i++) {
        uint8_t id = pl[5 * i];
        float lo, hi, floor = 0.0f;
        range_in(cand, id, &lo, &hi);
        if (id == FW_P_MAX_FORCE && pre->force_loop) {
            floor = pre->force_sp;
        } else if (id == FW_P_OVERSPEED_RPM && pre->speed_loop) {
            floor = fabsf(pre->speed_sp);
        }
        if (!in_range(cand[id], lo, hi)) {
            nack_range(e, FW_E_RANGE, id, lo, hi, LOHI_EXACT);
            return;
        }
        if (cand[id] < floor) {
            nack_range(e, FW_E_LIMIT, id, floor, hi, LOHI_EXACT);
            return;
        }
        if (par[id].idle && cand[id] != pre->param[id] && busy(pre)) {
            nack(e, FW_E_STATE, id);
            return;
        }
    }
    memcpy(e->post.param, cand, sizeof cand);
    if (cmd == FW_CMD_SET_PARAM) { /* the pair as applied */
        ack(e, pl, 1);
        memcpy(e->pl + 2, &cand[pl[0]], 4);
        e->pl_n = 6;
    } else {
        uint8_t kk = (uint8_t)k;
        ack(e, &kk, 1);
    }
}

/* The EEPROM image SAVE_PARAMS writes (firmware/README.md). */
static void ee_image(const float *param, uint8_t *im)
{
    uint16_t crc;
    im[0] = 0x53;
    im[1] = 0x53;
    im[2] = FW_PROTOCOL_VERSION;
    im[3] = FW_PARAM_COUNT;
    memcpy(im + 4, param, 4 * FW_PARAM_COUNT);
    crc = wire_crc16(im, 4 + 4 * FW_PARAM_COUNT);
    im[4 + 4 * FW_PARAM_COUNT] = (uint8_t)crc;
    im[5 + 4 * FW_PARAM_COUNT] = (uint8_t)(crc >> 8);
}

/* The reply and the state after a (non-repeated) valid command; got (the
 * state after) and the reply r for what the model leaves open: the quantised
 * duty, the gain's rounding, the servo's release pulse, and which answer at
 * a float boundary. */
static void model_command(expect *e, const snap *pre, const snap *got, const frame_t *r,
                          uint8_t id, const uint8_t *pl, size_t n)
{
    /* payload lengths by id (SET_PARAMS: model_set_params) */
    static const uint8_t want[FW_CMD_SET_PARAMS] = {
        [FW_CMD_SET_MODE] = 1, [FW_CMD_SET_DUTY] = 2, [FW_CMD_SET_SPEED] = 4,
        [FW_CMD_SET_FORCE] = 4, [FW_CMD_STREAM] = sizeof(fw_stream), [FW_CMD_GET_PARAM] = 1,
        [FW_CMD_SET_PARAM] = sizeof(fw_param_value), [FW_CMD_CAL_GAIN] = 4,
        [FW_CMD_HIL_CONFIG] = sizeof(fw_hil_config), [FW_CMD_HIL_RUN] = 4, [FW_CMD_HIL_STATE] = 1};
    e->post = *pre;
    e->pl[0] = id;
    e->pl_n = 1;
    if (!known(id)) {
        nack(e, FW_E_UNKNOWN_CMD, 0);
        return;
    }
    if (id == FW_CMD_SET_PARAMS) {
        model_set_params(e, pre, id, pl, n);
        return;
    }
    if (n != want[id]) {
        nack(e, FW_E_BAD_LENGTH, 0);
        return;
    }
    switch (id) {
    case FW_CMD_PING:
        ack(e, NULL, 0);
        break;
    case FW_CMD_VERSION: {
        fw_version v;
        v.protocol = FW_PROTOCOL_VERSION;
        v.fw_major = FW_VERSION_MAJOR;
        v.fw_minor = FW_VERSION_MINOR;
        v.mode = pre->mode;
        v.build_id = FW_BUILD_ID;
        v.reset_cause = m.reset_cause;
        v.n_params = FW_PARAM_COUNT;
        v.image = FW_IMAGE_RIG;
        ack(e, &v, sizeof v);
        break;
    }
    case FW_CMD_SET_MODE:
        if (pl[0] > FW_MODE_HIL) {
            nack_range(e, FW_E_RANGE, 0, 0.0f, FW_MODE_HIL, LOHI_EXACT);
        } else if (pl[0] == FW_MODE_HIL) {
            nack(e, FW_E_STATE, 0); /* the other image's mode */
        } else {
            if (pl[0] == FW_MODE_IDLE) {
                all_off(e->what, &e->post, got);
                e->post.flags &= (uint16_t)~FW_F_OVERSPEED;
            }
            e->post.flags &= (uint16_t)~FW_F_TIMEOUT;
            e->post.mode = pl[0];
            ack(e, pl, 1);
        }
        break;
    case FW_CMD_SET_DUTY: {
        int16_t d;
        memcpy(&d, pl, 2);
        if (d < -32767) {
            nack_range(e, FW_E_RANGE, 0, -32767.0f, 32767.0f, LOHI_EXACT);
        } else if (pre->mode != FW_MODE_RIG || (pre->flags & FW_F_OVERSPEED)) {
            nack(e, FW_E_STATE, 0);
        } else {
            /* the duty after the H-bridge's 8-bit quantisation */
            if (hal.motor_cmd != d || got->duty != got->hw_duty || abs(got->duty - d) > 65 ||
                (d > 0 && got->duty < 0) || (d < 0 && got->duty > 0)) {
                chk_fail("SET_DUTY %d: H-bridge given %d, applied %d, duty reported %d", d,
                         hal.motor_cmd, got->hw_duty, got->duty);
            }
            e->post.speed_loop = 0;
            e->post.speed_sp = 0.0f;
            e->post.duty_cmd = d;
            e->post.duty = got->duty;
            e->post.hw_duty = got->duty;
            e->post.flags &= (uint16_t)~FW_F_TIMEOUT;
            ack(e, &got->duty, 2);
        }
        break;
    }
    case FW_CMD_SET_SPEED: case FW_CMD_SET_FORCE: {
        float v = f32_at(pl);
        int speed = id == FW_CMD_SET_SPEED;
        float hi = speed ? pre->param[FW_P_OVERSPEED_RPM] : pre->param[FW_P_MAX_FORCE];
        float lo = speed ? -hi : 0.0f;
        if (!in_range(v, lo, hi)) {
            nack_range(e, FW_E_RANGE, 0, lo, hi, LOHI_EXACT);
        } else if (pre->mode != FW_MODE_RIG || (pre->flags & FW_F_OVERSPEED)) {
            nack(e, FW_E_STATE, 0);
        } else {
            if (speed) {
                e->post.speed_loop = 1;
                e->post.speed_sp = v;
            } else {
                e->post.force_loop = v > 0.0f; /* 0 releases the brake */
                e->post.force_sp = v;
            }
            e->post.flags &= (uint16_t)~FW_F_TIMEOUT;
            ack(e, &v, 4);
        }
        break;
    }
    case FW_CMD_STREAM: {
        fw_stream s;
        memcpy(&s, pl, sizeof s);
        if (s.on > 1) {
            nack_range(e, FW_E_RANGE, 0, 0.0f, 1.0f, LOHI_EXACT);
        } else if (s.on && (s.rate_hz < 1 || s.rate_hz > 1000 || 1000 % s.rate_hz)) {
            nack_range(e, FW_E_RANGE, 1, 1.0f, 1000.0f, LOHI_EXACT);
        } else {
            e->post.streaming = s.on;
            if (s.on) {
                e->post.stream_hz = s.rate_hz;
                e->post.stream_div = (uint16_t)(1000 / s.rate_hz);
            } else {
                s.rate_hz = 0;
            }
            ack(e, &s, sizeof s);
        }
        break;
    }
    case FW_CMD_GET_PARAM:
        if (pl[0] >= FW_PARAM_COUNT) {
            nack(e, FW_E_UNKNOWN_PARAM, pl[0]);
        } else {
            ack(e, pl, 1);
            memcpy(e->pl + 2, &pre->param[pl[0]], 4);
            e->pl_n = 6;
        }
        break;
    case FW_CMD_SET_PARAM:
        model_set_params(e, pre, id, pl, n);
        break;
    case FW_CMD_SAVE_PARAMS: {
        uint8_t im[EE_IMAGE_N];
        int stuck = hal.eeprom_stuck;
        if (busy(pre)) {
            nack(e, FW_E_STATE, 0);
            break;
        }
        ee_image(pre->param, im);
        e->writes_ee = 1;
        if (stuck >= 0 && stuck < EE_IMAGE_N && m.ee_pre[stuck] != im[stuck]) {
            nack(e, FW_E_EEPROM, 0); /* the read-back differs */
            im[stuck] = m.ee_pre[stuck];
        } else {
            e->post.flags &= (uint16_t)~FW_F_EEPROM_DEFAULTS;
            ack(e, NULL, 0);
        }
        if (memcmp(hal_eeprom, im, sizeof im) != 0) {
            chk_fail("SAVE_PARAMS: the EEPROM holds another image than the parameters'");
        }
        break;
    }
    case FW_CMD_CAL_TARE: {
        float mean = adc_mean();
        if (busy(pre)) {
            nack(e, FW_E_STATE, 0);
        } else if (!in_range(mean, par[FW_P_FORCE_OFFSET].lo, par[FW_P_FORCE_OFFSET].hi)) {
            nack_range(e, FW_E_RANGE, FW_P_FORCE_OFFSET, par[FW_P_FORCE_OFFSET].lo,
                       par[FW_P_FORCE_OFFSET].hi, LOHI_EXACT);
        } else {
            e->post.param[FW_P_FORCE_OFFSET] = mean;
            ack(e, &mean, 4);
        }
        break;
    }
    case FW_CMD_CAL_GAIN: {
        /* gain = load / (mean - offset), in range; the NACK gives the loads
         * that give a gain in range. At the boundaries (float rounding of
         * load / d against lo * d .. hi * d) both answers are right, but a
         * gain stored must be in range (checked by the invariants). */
        float load = f32_at(pl), d = adc_mean() - pre->param[FW_P_FORCE_OFFSET];
        float lo = par[FW_P_FORCE_GAIN].lo, hi = par[FW_P_FORCE_GAIN].hi, q;
        if (busy(pre)) {
            nack(e, FW_E_STATE, 0);
            break;
        }
        if (!(d >= 1.0f)) {
            nack(e, FW_E_STATE, 0); /* no load seen above the tare */
            break;
        }
        q = load / d;
        nack_range(e, FW_E_RANGE, 0, lo * d, hi * d, LOHI_NEAR);
        if (in_range(q, lo * (1.0f + 1e-6f), hi * (1.0f - 1e-6f))) {
            e->ack = 1;
        } else if (in_range(q, lo * (1.0f - 1e-6f), hi * (1.0f + 1e-6f))) {
            e->ack = r->pkt[0] == FW_MSG_ACK; /* either */
        }
        if (e->ack) {
            float gain = got->param[FW_P_FORCE_GAIN];
            if (!(fabsf(gain - q) <= 1e-6f * q)) {
                chk_fail("CAL_GAIN %g N at %g counts above the tare: gain %g, expected %g",
                         (double)load, (double)d, (double)gain, (double)q);
            }
            e->post.param[FW_P_FORCE_GAIN] = gain;
            ack(e, &gain, 4);
        }
        break;
    }
    case FW_CMD_STATUS: {
        fw_status s;
        s.flags = flags_of(pre, pre->since_frame);
        s.mode = pre->mode;
        s.reset_cause = m.reset_cause;
        s.uptime_ms = m.now;
        s.steps = pre->steps;
        s.overruns = pre->overruns;
        s.rx_errors = m.rx_errors;
        s.tx_dropped = pre->tx_dropped;
        s.worst_step_cycles = pre->worst;
        s.speed_setpoint_rpm = pre->speed_sp;
        s.force_setpoint_n = pre->force_sp;
        s.rx_overflows = pre->rx_overflows;
        s.repeats = m.repeats;
        ack(e, &s, sizeof s);
        break;
    }
    case FW_CMD_STOP:
        all_off(e->what, &e->post, got);
        e->post.flags &= (uint16_t)~(FW_F_OVERSPEED | FW_F_TIMEOUT);
        ack(e, NULL, 0);
        break;
    default: /* HIL_CONFIG, HIL_RUN, HIL_STATE: HIL image only */
        nack(e, FW_E_STATE, 0);
        break;
    }
}

/* ---- comparisons ---- */

#define CMP_FIELD(f)                                                                        \
    if (exp->f != got->f) {                                                                 \
        chk_fail("%s: " #f " is %ld, expected %ld", what, (long)got->f, (long)exp->f);      \
    }
#define CMP_FLOAT(f)                                                                        \
    if (!same_f(exp->f, got->f)) {                                                          \
        chk_fail("%s: " #f " is %g, expected %g", what, (double)got->f, (double)exp->f);    \
    }

static void cmp_state(const char *what, const snap *exp, const snap *got)
{
    int i;
    if (memcmp(exp, got, sizeof *exp) == 0) { /* snapshots are zero-padded */
        return;
    }
    CMP_FIELD(mode) CMP_FIELD(flags) CMP_FIELD(since_frame) CMP_FIELD(speed_loop)
    CMP_FIELD(force_loop) CMP_FLOAT(speed_sp) CMP_FLOAT(force_sp) CMP_FIELD(duty_cmd)
    CMP_FIELD(duty) CMP_FIELD(hw_duty) CMP_FIELD(servo_us) CMP_FIELD(hw_servo)
    CMP_FIELD(streaming) CMP_FIELD(stream_hz) CMP_FIELD(stream_div) CMP_FIELD(saturated)
    CMP_FIELD(steps) CMP_FIELD(overruns) CMP_FIELD(tx_dropped) CMP_FIELD(rx_overflows)
    CMP_FLOAT(force)
    for (i = 0; i < ENC_N; i++) {
        CMP_FLOAT(w[i]) CMP_FIELD(count[i])
    }
    for (i = 0; i < FW_PARAM_COUNT; i++) {
        if (!same_f(exp->param[i], got->param[i])) {
            chk_fail("%s: parameter %s is %g, expected %g", what, par[i].name,
                     (double)got->param[i], (double)exp->param[i]);
        }
    }
}

/* The rules that hold after every frame and every control step. */
static void invariants(const char *what, const snap *s)
{
    static float checked[FW_PARAM_COUNT]; /* the last table found in range */
    static int have_checked;
    int i;
    if (!have_checked || memcmp(checked, s->param, sizeof checked) != 0) {
        for (i = 0; i < FW_PARAM_COUNT; i++) {
            if (!valid_in(s->param, i)) {
                float lo, hi;
                range_in(s->param, i, &lo, &hi);
                chk_fail("%s: parameter %s = %.9g outside %.9g..%.9g", what, par[i].name,
                         (double)s->param[i], (double)lo, (double)hi);
            }
        }
        memcpy(checked, s->param, sizeof checked);
        have_checked = 1;
    }
    if (s->mode != FW_MODE_IDLE && s->mode != FW_MODE_RIG) {
        chk_fail("%s: mode %u in the rig image", what, s->mode);
    }
    if (s->force_loop && !(s->force_sp > 0.0f && s->force_sp <= s->param[FW_P_MAX_FORCE])) {
        chk_fail("%s: force loop at %g N, MAX_FORCE %g", what, (double)s->force_sp,
                 (double)s->param[FW_P_MAX_FORCE]);
    }
    if (s->speed_loop && !(fabsf(s->speed_sp) <= s->param[FW_P_OVERSPEED_RPM])) {
        chk_fail("%s: speed loop at %g RPM, OVERSPEED_RPM %g", what, (double)s->speed_sp,
                 (double)s->param[FW_P_OVERSPEED_RPM]);
    }
    if (s->mode == FW_MODE_IDLE && (busy(s) || s->hw_duty != 0 || s->speed_sp != 0.0f ||
                                    s->force_sp != 0.0f)) {
        chk_fail("%s: mode idle with the motor or a loop on", what);
    }
    if ((s->flags & (FW_F_OVERSPEED | FW_F_TIMEOUT)) && (busy(s) || s->hw_duty != 0)) {
        chk_fail("%s: %s trip latched and the motor or a loop on", what,
                 (s->flags & FW_F_OVERSPEED) ? "over-speed" : "timeout");
    }
    if (s->duty != s->hw_duty || s->servo_us != s->hw_servo) {
        chk_fail("%s: duty %d / servo %u us reported, the hardware has %d / %u", what, s->duty,
                 s->servo_us, s->hw_duty, s->hw_servo);
    }
    if (s->streaming && (s->stream_hz < 1 || s->stream_hz > 1000 || 1000 % s->stream_hz ||
                         s->stream_div != 1000 / s->stream_hz)) {
        chk_fail("%s: streaming at %u Hz, every %u steps", what, s->stream_hz, s->stream_div);
    }
}

static void check_nack_payload(const expect *e, const frame_t *r)
{
    const uint8_t *p = r->pkt + 2;
    float lo, hi;
    if (r->len != 2 + (int)sizeof(fw_nack) + 2) {
        chk_fail("%s: NACK of %d bytes", e->what, r->len - 4);
    }
    if (p[1] != e->err || p[2] != e->field) {
        chk_fail("%s: NACK error %u field %u, expected error %u field %u", e->what, p[1], p[2],
                 e->err, e->field);
    }
    lo = f32_at(p + 3);
    hi = f32_at(p + 7);
    if ((e->lohi == LOHI_EXACT && (!same_f(lo, e->lo) || !same_f(hi, e->hi))) ||
        (e->lohi == LOHI_NEAR &&
         !(fabsf(lo - e->lo) <= 1e-6f * fabsf(e->lo) && fabsf(hi - e->hi) <= 1e-6f * fabsf(e->hi)))) {
        chk_fail("%s: NACK range %g..%g, expected %g..%g", e->what, (double)lo, (double)hi,
                 (double)e->lo, (double)e->hi);
    }
}

/* ---- frames in ---- */

static void finish_frame(void)
{
    snap got;
    frame_t *r = &m.tx[0];
    uint8_t pkt[RX_KEEP];
    int len = -1;
    const char *what = "bad frame";
    m.pending = 0;
    take(&got);
    if (m.in_n <= RX_KEEP) {
        len = wire_cobs_decode(m.in, m.in_n, pkt, sizeof pkt);
    }
    if (len >= 4) {
        what = cmd_name(pkt[0]);
    }
    if (m.n_tx != 1) {
        chk_fail("%s: %d replies, exactly one expected", what, m.n_tx);
    }
    if (r->pkt[0] != FW_MSG_ACK && r->pkt[0] != FW_MSG_NACK) {
        chk_fail("%s: answered by message %#x", what, r->pkt[0]);
    }
    if (len < 4 || len > FW_MAX_PACKET ||
        wire_crc16(pkt, (size_t)len - 2) != (uint16_t)(pkt[len - 2] | pkt[len - 1] << 8)) {
        /* bad COBS, too short or long, bad CRC: NACK id 0 seq 0, counted */
        expect e = {.what = what};
        nack(&e, (len < 4 || len > FW_MAX_PACKET) ? FW_E_BAD_FRAME : FW_E_BAD_CRC, 0);
        if (r->pkt[0] != FW_MSG_NACK || r->pkt[1] != 0 || r->pkt[2] != 0) {
            chk_fail("%s: answered by %#x seq %u cmd %u, expected a NACK seq 0 cmd 0", what,
                     r->pkt[0], r->pkt[1], r->pkt[2]);
        }
        check_nack_payload(&e, r);
        m.rx_errors++;
        if (got.rx_errors != m.rx_errors) {
            chk_fail("%s: rx_errors %u, expected %u", what, got.rx_errors, m.rx_errors);
        }
        cmp_state(what, &m.pre, &got);
        invariants(what, &got);
        return;
    }
    {
        uint8_t id = pkt[0], seq = pkt[1];
        uint16_t crc = (uint16_t)(pkt[len - 2] | pkt[len - 1] << 8);
        const snap *pre = &m.pre;
        expect e;
        if (r->len < 5 || r->pkt[1] != seq || r->pkt[2] != id) {
            chk_fail("%s: answered with seq %u cmd %u", what, r->pkt[1], r->len < 5 ? 0 : r->pkt[2]);
        }
        if (got.rx_errors != m.rx_errors) {
            chk_fail("%s: rx_errors %u, expected %u (a valid frame)", what, got.rx_errors,
                     m.rx_errors);
        }
        if (m.last.valid && m.last.kept && m.last.id == id && m.last.seq == seq &&
            m.last.crc == crc && (uint32_t)(m.now - m.last.at) <= (uint32_t)pre->param[FW_P_TIMEOUT_MS]) {
            /* a repeat: the kept reply again, nothing done again */
            m.repeats++;
            if (r->n != m.last.reply.n || memcmp(r->raw, m.last.reply.raw, r->n) != 0) {
                chk_fail("%s: repeated within TIMEOUT_MS, answered differently", what);
            }
            if (got.repeats != m.repeats) {
                chk_fail("%s: repeat, repeats %u, expected %u", what, got.repeats, m.repeats);
            }
            if (hal.eeprom_writes != m.ee_writes_pre) {
                chk_fail("%s: repeat, the EEPROM was written again", what);
            }
            cmp_state(what, pre, &got);
            invariants(what, &got);
            if (known(id)) {
                m.alive_ms = m.now;
            }
            return;
        }
        if (got.repeats != m.repeats) {
            if (!m.last.valid || m.last.id != id || m.last.seq != seq || m.last.crc != crc) {
                chk_fail("%s: counted as a repeat, but the last valid frame was another", what);
            } else if (!m.last.kept) {
                chk_fail("%s: counted as a repeat of a read-only command", what);
            }
            chk_fail("%s: counted as a repeat %u ms after the frame it repeats (TIMEOUT_MS %g)",
                     what, m.now - m.last.at, (double)pre->param[FW_P_TIMEOUT_MS]);
        }
        memset(&e, 0, sizeof e);
        e.what = what;
        model_command(&e, pre, &got, r, id, pkt + 2, (size_t)len - 4);
        if (r->pkt[0] == FW_MSG_ACK && busy(pre)) { /* the safety rules, named */
            int i;
            if (id == FW_CMD_CAL_TARE || id == FW_CMD_CAL_GAIN) {
                chk_fail("%s: ACKed while the motor or a loop is active", what);
            }
            for (i = 0; i < FW_PARAM_COUNT; i++) {
                if (par[i].idle && got.param[i] != pre->param[i]) {
                    chk_fail("%s: idle-only parameter %s changed while the motor or a loop is "
                             "active", what, par[i].name);
                }
            }
        }
        if (!e.writes_ee && hal.eeprom_writes != m.ee_writes_pre) {
            chk_fail("%s: the EEPROM was written", what);
        }
        if (!e.ack) {
            if (r->pkt[0] != FW_MSG_NACK) {
                chk_fail("%s: ACKed, expected NACK error %u field %u", what, e.err, e.field);
            }
            check_nack_payload(&e, r);
            cmp_state(what, pre, &got);
        } else {
            if (r->pkt[0] != FW_MSG_ACK) {
                chk_fail("%s: NACKed (error %u field %u), expected an ACK", what,
                         r->len >= 7 ? r->pkt[3] : 0, r->len >= 7 ? r->pkt[4] : 0);
            }
            if ((size_t)r->len != e.pl_n + 4 || memcmp(r->pkt + 2, e.pl, e.pl_n) != 0) {
                char got_hex[3 * 40], exp_hex[3 * 40];
                chk_fail("%s: ACK payload %s, expected %s", what,
                         hex(got_hex, sizeof got_hex, r->pkt + 2, (size_t)r->len - 4),
                         hex(exp_hex, sizeof exp_hex, e.pl, e.pl_n));
            }
            cmp_state(what, &e.post, &got);
            if (id == FW_CMD_STREAM && pkt[2]) {
                m.stream_cnt = 0;
            }
        }
        invariants(what, &got);
        if (known(id)) {
            m.alive_ms = m.now;
        }
        m.last.valid = 1;
        m.last.kept = known(id) && !read_only(id);
        m.last.id = id;
        m.last.seq = seq;
        m.last.crc = crc;
        m.last.at = m.now;
        m.last.reply = *r;
    }
}

void chk_rx(uint8_t c)
{
    if (!m.armed) {
        return;
    }
    if (c != 0) {
        if (m.rx_n < RX_KEEP) {
            m.rx[m.rx_n] = c;
        }
        m.rx_n++;
        return;
    }
    if (m.rx_n == 0) {
        return; /* delimiters only */
    }
    if (m.pending) {
        finish_frame();
    }
    /* the firmware handles this frame right after reading its delimiter */
    m.pending = 1;
    m.in_n = m.rx_n;
    memcpy(m.in, m.rx, m.rx_n < RX_KEEP ? m.rx_n : RX_KEEP);
    m.rx_n = 0;
    log_bytes(0, m.in, m.in_n);
    take(&m.pre);
    memcpy(m.ee_pre, hal_eeprom, sizeof m.ee_pre);
    m.ee_writes_pre = hal.eeprom_writes;
    m.n_tx = 0;
}

/* a telemetry frame's length and seq (its CRC: parse_out) */
static void telemetry_framing(const frame_t *f)
{
    if (f->len != 2 + (int)sizeof(fw_telemetry) + 2) {
        chk_fail("telemetry of %d bytes", f->len - 4);
    }
    if (f->pkt[1] != m.tlm_seq) {
        chk_fail("telemetry seq %u, expected %u", f->pkt[1], m.tlm_seq);
    }
    m.tlm_seq++;
}

void chk_tx(const uint8_t *f, size_t n)
{
    frame_t fr;
    if (!m.armed) {
        return;
    }
    parse_out(f, n, &fr);
    log_bytes(1, f, n);
    if (m.in_poll && fr.pkt[0] == FW_MSG_TELEMETRY) {
        telemetry_framing(&fr); /* allowed between a command and its reply */
        return;
    }
    if (m.in_poll && !m.pending) {
        chk_fail("a frame (id %#x) sent while no command was being answered", fr.pkt[0]);
    }
    if (m.in_step && fr.pkt[0] != FW_MSG_TELEMETRY) {
        chk_fail("message %#x sent by a control step", fr.pkt[0]);
    }
    if (!m.in_poll && !m.in_step) {
        chk_fail("message %#x sent outside frame handling and control steps", fr.pkt[0]);
    }
    if (m.n_tx == N_TX) {
        chk_fail("more than %d frames sent for one command or step", N_TX);
    }
    m.tx[m.n_tx++] = fr;
}

void chk_adc(uint16_t v)
{
    m.adc[m.adc_pos] = v;
    m.adc_pos = (uint8_t)((m.adc_pos + 1u) % 16u);
}

void chk_poll_begin(uint32_t now_ms)
{
    m.in_poll = 1;
    m.now = now_ms;
    m.n_tx = 0;
}

void chk_poll_end(void)
{
    if (m.armed && m.pending) {
        finish_frame();
    }
    m.in_poll = 0;
}

/* ---- control steps ---- */

void chk_step_begin(uint32_t now_ms)
{
    m.in_step = 1;
    m.now = now_ms;
    m.n_tx = 0;
    take(&m.step_pre);
    m.room_pre = hal_tx_room();
}

static void check_telemetry(const snap *got, const frame_t *f)
{
    fw_telemetry t;
    int i;
    telemetry_framing(f);
    memcpy(&t, f->pkt + 2, sizeof t);
    if (t.step != got->steps || t.t_us != m.now * 1000u || t.duty != got->duty ||
        t.servo_us != got->servo_us || t.flags != flags_of(got, m.step_pre.since_frame) ||
        !same_f(t.force, got->force) || !same_f(t.w_motor, got->w[ENC_MOTOR]) ||
        !same_f(t.w_rotor, got->w[ENC_ROTOR])) {
        chk_fail("telemetry of step %u differs from the state (flags %#x, expected %#x)", t.step,
                 t.flags, flags_of(got, m.step_pre.since_frame));
    }
    for (i = 0; i < ENC_N; i++) {
        int32_t c = i ? t.count_rotor : t.count_motor;
        if (c != hal.enc[i].count) {
            chk_fail("telemetry: encoder %d at %d counts, the shaft at %d", i, c, hal.enc[i].count);
        }
    }
}

void chk_step_end(void)
{
    snap got, exp;
    const snap *pre = &m.step_pre;
    const char *what = "control step";
    float lim = pre->param[FW_P_OVERSPEED_RPM] * RPM_TO_RADS, w, want;
    uint16_t tripped;
    int active = busy(pre), silent, due = 0;
    m.in_step = 0;
    if (!m.armed) {
        return;
    }
    take(&got);
    exp = *pre;
    exp.saturated = got.saturated;
    exp.force = got.force;
    memcpy(exp.w, got.w, sizeof exp.w);
    memcpy(exp.count, got.count, sizeof exp.count);

    /* force from the latest ADC sample: (raw - FORCE_OFFSET) * FORCE_GAIN */
    want = ((float)m.adc[(m.adc_pos + 15u) % 16u] - pre->param[FW_P_FORCE_OFFSET]) *
           pre->param[FW_P_FORCE_GAIN];
    if (!(fabsf(got.force - want) <= 1e-5f * fabsf(want) + 1e-6f)) {
        chk_fail("control step: force %g N from the ADC, expected %g", (double)got.force,
                 (double)want);
    }

    /* over-speed: |motor| or |rotor 1| above OVERSPEED_RPM trips (latched) */
    w = fmaxf(fabsf(got.w[ENC_MOTOR]), fabsf(got.w[ENC_ROTOR]));
    if (w > lim * (1.0f + 1e-5f) && !(got.flags & FW_F_OVERSPEED)) {
        chk_fail("control step: speed %g rad/s above OVERSPEED_RPM (%g rad/s), no trip", (double)w,
                 (double)lim);
    }
    if ((got.flags & ~pre->flags & FW_F_OVERSPEED) && !(w >= lim * (1.0f - 1e-5f))) {
        chk_fail("control step: over-speed trip at %g rad/s, below the limit %g rad/s", (double)w,
                 (double)lim);
    }
    /* host timeout: active, no valid command for longer than TIMEOUT_MS */
    silent = (uint32_t)(m.now - m.alive_ms) > (uint32_t)pre->param[FW_P_TIMEOUT_MS];
    if (active && silent && !(got.flags & (FW_F_TIMEOUT | FW_F_OVERSPEED))) {
        chk_fail("control step: host silent for %u ms (TIMEOUT_MS %g) with the motor or a loop "
                 "active, no timeout", m.now - m.alive_ms, (double)pre->param[FW_P_TIMEOUT_MS]);
    }
    if ((got.flags & ~pre->flags & FW_F_TIMEOUT) && !(active && silent)) {
        chk_fail("control step: timeout trip after %u ms of silence (TIMEOUT_MS %g, %s)",
                 m.now - m.alive_ms, (double)pre->param[FW_P_TIMEOUT_MS],
                 active ? "active" : "nothing active");
    }
    tripped = (uint16_t)(got.flags & ~pre->flags & (FW_F_OVERSPEED | FW_F_TIMEOUT));
    exp.flags = (uint16_t)(pre->flags | tripped);

    if (tripped) {
        all_off(what, &exp, &got);
    } else if (!(got.flags & FW_F_OVERSPEED)) {
        /* outputs: open-loop duty or the speed PI; the brake PI or released */
        if (pre->mode == FW_MODE_RIG && pre->speed_loop) {
            exp.duty = exp.hw_duty = got.duty;
        } else {
            int16_t d = pre->mode == FW_MODE_RIG ? pre->duty_cmd : 0;
            if (hal.motor_cmd != d) {
                chk_fail("control step: H-bridge given %d, the duty is %d", hal.motor_cmd, d);
            }
            exp.duty = exp.hw_duty = got.hw_duty;
        }
        if (pre->mode == FW_MODE_RIG && pre->force_loop) {
            if (!((float)got.servo_us >= pre->param[FW_P_SERVO_MIN_US] - 0.5f &&
                  (float)got.servo_us <= pre->param[FW_P_SERVO_MAX_US] + 0.5f)) {
                chk_fail("control step: force loop drives the servo to %u us, outside %g..%g",
                         got.servo_us, (double)pre->param[FW_P_SERVO_MIN_US],
                         (double)pre->param[FW_P_SERVO_MAX_US]);
            }
            exp.servo_us = exp.hw_servo = got.servo_us;
        } else {
            released(what, &exp, &got);
        }
        if (got.saturated && !(pre->mode == FW_MODE_RIG && (pre->speed_loop || pre->force_loop))) {
            chk_fail("control step: saturated with no loop running");
        }
    }

    /* telemetry: every stream_div steps one frame, or dropped and counted
     * when the TX ring lacks the reply reserve */
    if (pre->streaming && ++m.stream_cnt >= pre->stream_div) {
        m.stream_cnt = 0;
        due = 1;
    }
    if (m.n_tx > (due ? 1 : 0)) {
        chk_fail("control step: %d telemetry frames, %d due", m.n_tx, due);
    }
    if (due && m.n_tx == 1) {
        if (m.room_pre < sizeof(fw_telemetry) + 7u + TX_REPLY_RESERVE) {
            chk_fail("telemetry sent with %u bytes free: the reply reserve is gone", m.room_pre);
        }
        check_telemetry(&got, &m.tx[0]);
        exp.since_frame = 0;
    } else if (due) {
        if (m.room_pre >= sizeof(fw_telemetry) + 7u + TX_REPLY_RESERVE) {
            chk_fail("telemetry dropped with %u bytes free", m.room_pre);
        }
        exp.tx_dropped++;
        exp.since_frame |= FW_F_TX_DROP;
    }
    cmp_state(what, &exp, &got);
    invariants(what, &got);
}

/* ---- boot ---- */

void chk_boot(uint8_t mcusr)
{
    snap got, exp;
    const uint8_t *ee = hal_eeprom;
    float v[FW_PARAM_COUNT];
    int ok, i;
    memset(&m, 0, sizeof m);
    m.armed = 1;
    m.now = hal.ms;
    m.alive_ms = hal.ms;
    m.reset_cause = (uint8_t)(((mcusr & (1u << PORF)) ? FW_RESET_POWER_ON : 0) |
                              ((mcusr & (1u << EXTRF)) ? FW_RESET_EXTERNAL : 0) |
                              ((mcusr & (1u << BORF)) ? FW_RESET_BROWN_OUT : 0) |
                              ((mcusr & (1u << WDRF)) ? FW_RESET_WATCHDOG : 0));
    /* the EEPROM image is taken when magic, version, count, CRC and every
     * value (SERVO_MIN_US <= SERVO_MAX_US included) are right */
    memcpy(v, ee + 4, sizeof v);
    ok = ee[0] == 0x53 && ee[1] == 0x53 && ee[2] == FW_PROTOCOL_VERSION &&
         ee[3] == FW_PARAM_COUNT &&
         wire_crc16(ee, EE_IMAGE_N - 2) == (uint16_t)(ee[EE_IMAGE_N - 2] | ee[EE_IMAGE_N - 1] << 8);
    for (i = 0; ok && i < FW_PARAM_COUNT; i++) {
        ok = valid_in(v, i);
    }
    take(&got);
    memset(&exp, 0, sizeof exp);
    for (i = 0; i < FW_PARAM_COUNT; i++) {
        exp.param[i] = ok ? v[i] : par[i].def;
    }
    exp.flags = ok ? 0 : FW_F_EEPROM_DEFAULTS;
    exp.stream_div = 1;
    all_off("boot", &exp, &got);
    memcpy(exp.w, got.w, sizeof exp.w);
    memcpy(exp.count, got.count, sizeof exp.count);
    cmp_state("boot", &exp, &got);
    if (g.reset_cause != m.reset_cause || MCUSR != 0 || hal.wdt_period != WDTO_120MS) {
        chk_fail("boot: reset cause %#x (MCUSR was %#x, now %#x), watchdog %u", g.reset_cause,
                 mcusr, MCUSR, hal.wdt_period);
    }
    invariants("boot", &got);
}

void chk_disarm(void)
{
    m.armed = 0;
}

void chk_end(void)
{
    if (m.armed && m.pending) {
        finish_frame();
    }
    m.armed = 0;
}
