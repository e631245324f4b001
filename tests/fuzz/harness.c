/* Fuzz target: the rig image's protocol, parameter, control, safety and
 * telemetry code (the real firmware/ sources) on the host hardware layer
 * (hal.c), driven by the records of records.h and checked by checker.c. */
#include <math.h>
#include <string.h>

#include <avr/io.h>

#include "checker.h"
#include "control.h"
#include "hal.h"
#include "harness.h"
#include "params.h"
#include "protocol.h"
#include "protocol_io.h"
#include "records.h"
#include "safety.h"
#include "state.h"
#include "telemetry.h"
#include "uart.h"
#include "wire.h"

void safety_early(void); /* .init3 on the AVR (safety.c) */

typedef struct {
    const uint8_t *p;
    size_t n;
} reader;

static uint8_t rd(reader *r)
{
    if (r->n == 0) {
        return 0;
    }
    r->n--;
    return *r->p++;
}

static uint16_t rd16(reader *r)
{
    uint16_t lo = rd(r);
    return (uint16_t)(lo | (uint16_t)(rd(r) << 8));
}

static float rdf(reader *r)
{
    uint8_t b[4];
    float v;
    int i;
    for (i = 0; i < 4; i++) {
        b[i] = rd(r);
    }
    memcpy(&v, b, 4);
    return v;
}

static uint32_t last_ms;   /* main.c's loop: the ms of the last tick */
static uint8_t frame[512]; /* the last frame built (REC_REPEAT) */
static size_t frame_n;

/* ---- main.c's foreground, one piece at a time ---- */

static void poll_all(void)
{
    while (uart_rx_pending()) {
        chk_poll_begin(last_ms);
        proto_poll(last_ms);
#if FUZZ_SELFTEST_BUG == 2
        hal_selftest_restore();
#endif
        chk_poll_end();
    }
}

static uint16_t adc_steady; /* control steps since the ADC value last changed */

/* One Timer2 tick of main.c's loop: overruns, the kept reply's age, step
 * counter, control step, telemetry (the step's cycle count is left out: no
 * cycle counter). step = 0: the tick without the control step and the
 * telemetry, when they would change nothing (quiescent). */
static void board_tick(int step)
{
    uint32_t now = hal.ms;
    if ((uint32_t)(now - last_ms) > 1u) {
        uint32_t missed = now - last_ms - 1u;
        g.overruns = (uint16_t)(g.overruns + (missed > 0xFFFFu ? 0xFFFFu : missed));
        g.since_frame |= FW_F_OVERRUN;
    }
    last_ms = now;
    proto_tick(now);
    g.t_step_us = now * 1000u;
    g.steps++;
    if (!step) {
        return;
    }
    chk_step_begin(now);
    control_step(now);
    telemetry_step();
    chk_step_end();
    adc_steady = adc_steady < 0xFFFFu ? (uint16_t)(adc_steady + 1u) : adc_steady;
}

static void run_ms(uint32_t ms)
{
    while (ms--) {
        hal_tick();
        board_tick(1);
        poll_all();
    }
}

/* A control step would change nothing but the counters: nothing runs or
 * streams, the shafts stand and their speeds read 0, the last 16 ADC
 * samples are one value, the brake is released, no byte waits. */
static int quiescent(void)
{
    return !g.streaming && !g.duty_cmd && !g.duty && !g.speed_loop && !g.force_loop &&
           !g.saturated && hal.enc[ENC_MOTOR].v == 0 && hal.enc[ENC_ROTOR].v == 0 &&
           g.w[ENC_MOTOR] == 0.0f && g.w[ENC_ROTOR] == 0.0f && adc_steady >= 16 &&
           g.servo_us == control_release_us() && !uart_rx_pending();
}

/* ms of board time, as run_ms, with the control steps left out while quiescent */
static void run_long(uint32_t ms)
{
    while (ms--) {
        hal_tick();
        board_tick(!quiescent());
        poll_all();
    }
}

/* The firmware's own statics that main() does not initialise (protocol.c's
 * receive buffer and kept reply, control.c's ADC history and speed
 * estimates) keep the previous input's values: drive them to their power-on
 * values through the firmware's interfaces, unchecked, before booting. */
static void settle_statics(void)
{
    uint8_t ping[16];
    size_t n = wire_frame(FW_CMD_PING, 0, NULL, 0, ping), i;
    chk_disarm();
    hal_reset(0);
    memset(&g, 0, sizeof g);
    params_load();
    control_init();
    control_all_off();
    for (i = 0; i < n; i++) { /* ends any partial frame, then a read-only command: nothing kept */
        hal_rx_push(ping[i]);
    }
    while (uart_rx_pending()) {
        proto_poll(0);
    }
    for (i = 0; i < 16; i++) { /* ADC history: zeros */
        control_step(0);
    }
}

/* Power-on as firmware/main.c's main() (rig image), up to its loop. */
static void boot(uint32_t start_ms, uint8_t mcusr, uint8_t enc_wrap)
{
    int i;
    settle_statics();
    hal_reset(start_ms);
    for (i = 0; enc_wrap && i < ENC_N; i++) { /* the shafts have turned for long */
        hal.enc[i].count = i ? INT32_MIN + 3000 : INT32_MAX - 3000;
        hal.enc[i].pos_mc = (int64_t)hal.enc[i].count * 1000;
    }
    MCUSR = mcusr;
    safety_early();
    memset(&g, 0, sizeof g);
    g.reset_cause = safety_reset_cause();
    if (params_load()) {
        g.flags |= FW_F_EEPROM_DEFAULTS;
    }
    g.mode = FW_MODE_IDLE;
    g.stream_div = 1;
    g.servo_us = control_release_us();
    hal_servo_init(g.servo_us); /* timebase_servo_init */
    control_init();
    control_all_off();
    safety_init();
    g.last_cmd_ms = hal.ms;
    last_ms = hal.ms;
    adc_steady = 0;
    chk_boot(mcusr);
}

/* ---- building frames from selectors ---- */

typedef struct {
    float lo, hi, typical, cur;
} val_ctx;

static float pick_value(reader *r, const val_ctx *c)
{
    uint8_t v = rd(r);
    if (v >= VAL_RAW_SEL) {
        return rdf(r);
    }
    switch (v % N_VAL) {
    case VAL_ZERO: return 0.0f;
    case VAL_NEG_ZERO: return -0.0f;
    case VAL_ONE: return 1.0f;
    case VAL_MINUS_ONE: return -1.0f;
    case VAL_NAN: return NAN;
    case VAL_INF: return INFINITY;
    case VAL_NEG_INF: return -INFINITY;
    case VAL_DENORMAL: return 1.0e-40f;
    case VAL_MAX: return 3.4028235e38f;
    case VAL_HALF: return 0.5f;
    case VAL_LO: return c->lo;
    case VAL_HI: return c->hi;
    case VAL_TYPICAL: return c->typical;
    case VAL_BELOW_LO: return nextafterf(c->lo, -INFINITY);
    case VAL_ABOVE_HI: return nextafterf(c->hi, INFINITY);
    case VAL_MID: return 0.5f * (c->lo + c->hi);
    case VAL_CUR: return c->cur;
    case VAL_BELOW_CUR: return nextafterf(c->cur, -INFINITY);
    case VAL_ABOVE_CUR: return nextafterf(c->cur, INFINITY);
    case VAL_OVERSPEED: return P(OVERSPEED_RPM);
    case VAL_NEG_OVERSPEED: return -P(OVERSPEED_RPM);
    case VAL_MAX_FORCE: return P(MAX_FORCE);
    case VAL_FORCE_SP: return g.force_sp;
    case VAL_ABS_SPEED_SP: return fabsf(g.speed_sp);
    case VAL_FIVE: return 5.0f;
    case VAL_55: return 55.0f;
    case VAL_NEG_55: return -55.0f;
    default: return 100.0f;
    }
}

static uint8_t pick_param(reader *r)
{
    uint8_t b = rd(r);
    return b < PARAM_RAW_SEL ? (uint8_t)(b % (FW_PARAM_COUNT + 1)) : b;
}

static size_t put_f32(uint8_t *p, float v)
{
    memcpy(p, &v, 4);
    return 4;
}

/* one fw_param_value: the value from the parameter's range now */
static size_t put_param_value(reader *r, uint8_t *p)
{
    val_ctx c = {0.0f, 1.0f, 1.0f, 0.0f};
    p[0] = pick_param(r);
    if (p[0] < FW_PARAM_COUNT) {
        params_range(p[0], &c.lo, &c.hi);
        c.cur = g_param[p[0]];
        c.typical = 0.5f * c.cur;
    }
    return 1 + put_f32(p + 1, pick_value(r, &c));
}

static size_t build_payload(reader *r, uint8_t id, uint8_t *p)
{
    size_t n = 0, k;
    val_ctx c;
    switch (id) {
    case FW_CMD_SET_MODE: {
        uint8_t b = rd(r);
        p[0] = b < MODE_RAW_SEL ? (uint8_t)(b % 3) : b;
        return 1;
    }
    case FW_CMD_SET_DUTY: {
        uint16_t d = rd16(r);
        memcpy(p, &d, 2);
        return 2;
    }
    case FW_CMD_SET_SPEED:
        c = (val_ctx){-P(OVERSPEED_RPM), P(OVERSPEED_RPM), 55.0f, g.speed_sp};
        return put_f32(p, pick_value(r, &c));
    case FW_CMD_SET_FORCE:
        c = (val_ctx){0.0f, P(MAX_FORCE), 5.0f, g.force_sp};
        return put_f32(p, pick_value(r, &c));
    case FW_CMD_CAL_GAIN: { /* the loads that give a gain in range (firmware/README.md) */
        float d = control_adc_mean() - P(FORCE_OFFSET), lo, hi;
        params_range(FW_P_FORCE_GAIN, &lo, &hi);
        c = (val_ctx){lo * d, hi * d, P(FORCE_GAIN) * d, d};
        return put_f32(p, pick_value(r, &c));
    }
    case FW_CMD_STREAM: {
        uint8_t on = rd(r), rate = rd(r);
        uint16_t hz = rate < RATE_RAW_SEL ? stream_rates[rate % 16] : rd16(r);
        p[0] = on < ON_RAW_SEL ? (uint8_t)(on & 1u) : on;
        memcpy(p + 1, &hz, 2);
        return 3;
    }
    case FW_CMD_GET_PARAM:
        p[0] = pick_param(r);
        return 1;
    case FW_CMD_SET_PARAM:
        return put_param_value(r, p);
    case FW_CMD_SET_PARAMS:
        k = rd(r) % 16u; /* 0 and 15 entries: bad lengths */
        while (k--) {
            n += put_param_value(r, p + n);
        }
        return n;
    case FW_CMD_HIL_CONFIG: case FW_CMD_HIL_RUN:
        n = 4;
        break;
    case FW_CMD_HIL_STATE:
        n = 1;
        break;
    case FW_CMD_PING: case FW_CMD_VERSION: case FW_CMD_SAVE_PARAMS: case FW_CMD_CAL_TARE:
    case FW_CMD_STATUS: case FW_CMD_STOP:
        return 0;
    default: /* unknown ids */
        n = rd(r) % 8u;
        break;
    }
    for (k = 0; k < n; k++) {
        p[k] = rd(r);
    }
    return n;
}

static uint8_t pick_cmd(reader *r)
{
    uint8_t c = rd(r);
    return c < CMD_RAW_SEL ? cmd_ids[c % N_CMDS] : rd(r);
}

/* Corrupts the frame in `frame` (BAD_*). */
static void corrupt(uint8_t kind, uint8_t pos)
{
    size_t i;
    switch (kind % N_BAD) {
    case BAD_FLIP:
        frame[pos % frame_n] ^= (uint8_t)(1u << ((kind >> 3) & 7u));
        break;
    case BAD_TRUNCATE: /* drops bytes before the closing delimiter */
        i = 1u + pos % (frame_n - 2u);
        frame[frame_n - 1u - i] = 0;
        frame_n -= i;
        break;
    case BAD_ZERO:
        frame[1u + pos % (frame_n - 2u)] = 0;
        break;
    case BAD_OVERLONG: /* non-zero filler: an overlong frame */
        frame_n--;
        for (i = 0; i < 100u + pos % 64u; i++) {
            frame[frame_n++] = (uint8_t)(1u + (i * 37u) % 255u);
        }
        frame[frame_n++] = 0;
        break;
    case BAD_NO_LEAD: /* glued to whatever came before */
        memmove(frame, frame + 1, --frame_n);
        break;
    default: /* BAD_CRC: built in build_frame */
        break;
    }
}

static void build_frame(reader *r, uint8_t type)
{
    uint8_t payload[FW_PARAM_COUNT * 2 * 5 + 16];
    uint8_t id = pick_cmd(r), seq = rd(r);
    size_t n, k;
    if (type == REC_FRAME_LEN) {
        n = rd(r) % (FW_MAX_PAYLOAD + 1u);
        for (k = 0; k < n; k++) {
            payload[k] = rd(r);
        }
    } else {
        n = build_payload(r, id, payload);
    }
    frame_n = wire_frame(id, seq, payload, n, frame);
    if (type == REC_FRAME_BAD) {
        uint8_t kind = rd(r), pos = rd(r);
        if (kind % N_BAD == BAD_CRC) { /* a CRC byte off: re-encode with it */
            uint8_t pkt[sizeof payload + 4];
            uint16_t crc;
            pkt[0] = id;
            pkt[1] = seq;
            memcpy(pkt + 2, payload, n);
            crc = (uint16_t)(wire_crc16(pkt, n + 2) ^ (uint16_t)(pos | 1u));
            pkt[n + 2] = (uint8_t)crc;
            pkt[n + 3] = (uint8_t)(crc >> 8);
            frame[0] = 0;
            frame_n = wire_cobs_encode(pkt, n + 4, frame + 1) + 2;
            frame[frame_n - 1] = 0;
        } else {
            corrupt(kind, pos);
        }
    }
}

/* ---- records ---- */

static void deliver(const uint8_t *b, size_t n, uint8_t dlv)
{
    static const size_t chunk_sizes[4] = {(size_t)-1, 1, 3, 17};
    size_t chunk = chunk_sizes[DLV_CHUNK(dlv)];
    while (n) {
        size_t k = n < chunk ? n : chunk;
        n -= k;
        while (k--) {
            hal_rx_push(*b++);
        }
        if (dlv & DLV_BURST) {
            continue;
        }
        poll_all();
        if ((dlv & DLV_TICK) && n) {
            run_ms(1);
        }
    }
}

static void time_record(uint8_t d)
{
    if (d < TIME_MID_SEL) {
        run_ms(d % 64u);
    } else if (d < TIME_LONG_SEL) {
        run_ms((uint32_t)(d - TIME_MID_SEL + 1u) * TIME_MID_MS);
    } else {
        hal.enc[ENC_MOTOR].v = 0;
        hal.enc[ENC_ROTOR].v = 0;
        run_long((uint32_t)(d - TIME_LONG_SEL + 1u) * TIME_LONG_MS);
    }
}

static void sensor_record(reader *r, int run)
{
    uint8_t s = rd(r) & 3u;
    int16_t motor = 0, rotor = 0;
    uint16_t adc = 0;
    if (s == SENSOR_MOTOR || s == SENSOR_ALL) {
        motor = (int16_t)rd16(r);
    }
    if (s == SENSOR_ROTOR || s == SENSOR_ALL) {
        rotor = (int16_t)rd16(r);
    }
    if (s == SENSOR_ADC || s == SENSOR_ALL) {
        adc = rd16(r) & 1023u;
    }
    if (!run) {
        return;
    }
    if (s == SENSOR_MOTOR || s == SENSOR_ALL) {
        hal.enc[ENC_MOTOR].v = motor;
    }
    if (s == SENSOR_ROTOR || s == SENSOR_ALL) {
        hal.enc[ENC_ROTOR].v = rotor;
    }
    if ((s == SENSOR_ADC || s == SENSOR_ALL) && hal.adc != adc) {
        hal.adc = adc;
        adc_steady = 0;
    }
}

/* An EEPROM image (firmware/README.md: magic, protocol version, count,
 * values, CRC-16) with values from selectors in each parameter's range. */
static void eeprom_image(reader *r, uint8_t *ee)
{
    static const float lo[] = {
#define LO(name, id, unit, d, l, h, w) l,
        FW_PARAM_LIST(LO)
#undef LO
    };
    static const float hi[] = {
#define HI(name, id, unit, d, l, h, w) h,
        FW_PARAM_LIST(HI)
#undef HI
    };
    static const float def[] = {
#define DEF(name, id, unit, d, l, h, w) d,
        FW_PARAM_LIST(DEF)
#undef DEF
    };
    uint16_t crc;
    int i;
    ee[0] = 0x53;
    ee[1] = 0x53;
    ee[2] = FW_PROTOCOL_VERSION;
    ee[3] = FW_PARAM_COUNT;
    for (i = 0; i < FW_PARAM_COUNT; i++) {
        val_ctx c = {lo[i], hi[i], def[i], def[i]};
        float v = pick_value(r, &c);
        memcpy(ee + 4 + 4 * i, &v, 4);
    }
    crc = wire_crc16(ee, 4 + 4 * FW_PARAM_COUNT);
    ee[4 + 4 * FW_PARAM_COUNT] = (uint8_t)crc;
    ee[5 + 4 * FW_PARAM_COUNT] = (uint8_t)(crc >> 8);
}

/* The header into ee (the EEPROM at power-on); returns H. */
static uint8_t header(reader *r, uint8_t *ee)
{
    uint8_t h = rd(r);
    int i;
    memset(ee, 0xFF, HAL_EEPROM_SIZE);
    switch (h & 3u) {
    case HDR_EE_IMAGE:
        eeprom_image(r, ee);
        break;
    case HDR_EE_FLIPPED: {
        uint8_t pos;
        eeprom_image(r, ee);
        pos = rd(r);
        ee[pos % EE_IMAGE_BYTES] ^= (uint8_t)(rd(r) | 1u);
        break;
    }
    case HDR_EE_RAW:
        for (i = 0; i < EE_RAW_BYTES; i++) {
            ee[i] = rd(r);
        }
        break;
    default:
        break;
    }
    return h;
}

/* One record: run it, or (run = 0) only read it (mutator.c: its length). */
static void record(reader *r, int run)
{
    uint8_t t = rd(r);
    switch (REC_TYPE(t)) {
    case REC_FRAME_LEN: case REC_FRAME_BAD:
        build_frame(r, REC_TYPE(t));
        break;
    case REC_RAW: {
        size_t n = rd(r);
        n = n < r->n ? n : r->n;
        if (run) {
            deliver(r->p, n, REC_DLV(t));
        }
        r->p += n;
        r->n -= n;
        return;
    }
    case REC_REPEAT:
        break;
    case REC_TIME: case REC_TIME + 1: {
        uint8_t d = rd(r);
        if (run) {
            time_record(d);
        }
        return;
    }
    case REC_SENSOR:
        sensor_record(r, run);
        return;
    case REC_REBOOT: { /* the EEPROM and the fault stay */
        uint8_t m = rd(r);
        if (run) {
            chk_end();
            boot(0, (uint8_t)(m & 0x0Fu), 0);
        }
        return;
    }
    case REC_EEFAULT: {
        uint8_t a = rd(r);
        if (run) {
            hal.eeprom_stuck = a < EE_IMAGE_BYTES ? a : -1;
        }
        return;
    }
    default:
        build_frame(r, REC_FRAME);
        break;
    }
    if (run) { /* the frames */
        deliver(frame, frame_n, REC_DLV(t));
    }
}

size_t fuzz_header_len(const uint8_t *p, size_t n)
{
    static uint8_t scratch[HAL_EEPROM_SIZE];
    reader r = {p, n};
    header(&r, scratch);
    return n - r.n;
}

size_t fuzz_record_len(const uint8_t *p, size_t n)
{
    reader r = {p, n};
    record(&r, 0);
    return n - r.n;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    reader r = {data, size};
    uint8_t h = header(&r, hal_eeprom);
    hal.eeprom_stuck = -1;
    boot((h & HDR_UPTIME) ? 0xFFFF8000u : 0u, (uint8_t)(h >> 4), (h & HDR_ENC_WRAP) != 0);
    frame_n = 0;
    while (r.n) {
        record(&r, 1);
    }
    poll_all();
    chk_end();
    return 0;
}
