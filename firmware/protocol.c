#include <string.h>

#include <avr/wdt.h>

#include "cobs.h"
#include "config.h"
#include "crc16.h"
#include "params.h"
#include "protocol.h"
#include "protocol_io.h"
#include "safety.h"
#include "state.h"
#include "timebase.h"
#include "uart.h"
#if FW_BUILD_HIL
#include "hil.h"
#else
#include "control.h"
#include "motor.h"
#endif

static uint8_t rx_frame[FW_MAX_FRAME - 2u]; /* COBS-encoded packet, delimiters not kept */
static uint8_t rx_len;
static uint8_t rx_overlong;

/* The last valid command frame and, when that command changes state, its
 * reply: a repeat is answered with it (protocol.h, "Repeats"). Replies of the
 * read-only commands are not kept (they may be long, and repeating them is
 * harmless); every other reply fits a NACK's size. */
#define LAST_CAPTURE 1u /* last.msg while the reply to last's command is still to come */
static struct {
    uint8_t id, seq;
    uint16_t crc;
    uint16_t at_ms; /* low 16 bits of the ms clock: TIMEOUT_MS is at most 60000 */
    uint8_t msg;    /* FW_MSG_ACK / FW_MSG_NACK of the kept reply, 0: none */
    uint8_t n;
    uint8_t reply[sizeof(fw_nack)];
} last;
typedef char reply_fits_last[(1u + sizeof(fw_hil_run) <= sizeof last.reply) ? 1 : -1];

/* COBS, streaming: packets are shorter than 254 bytes, so a block ends only
 * at a zero byte, and the frame (both delimiters) is exactly n + 7 bytes long. */
#define COBS_PUT(b)                    \
    do {                               \
        uint8_t b_ = (b);              \
        if (b_ == 0) {                 \
            ring[code_at] = code;      \
            code_at = at++;            \
            code = 1;                  \
        } else {                       \
            ring[at++] = b_;           \
            code++;                    \
        }                              \
    } while (0)

uint8_t proto_queue(uint8_t id, uint8_t seq, const void *payload, uint8_t n, uint8_t reserve)
{
    uint8_t *ring = (uint8_t *)uart_tx_ring;
    const uint8_t *p = payload;
    uint8_t code_at, at, code = 1;
    uint16_t crc;
    if (uart_tx_free() < (uint16_t)n + 7u + reserve) {
        return 0;
    }
    at = uart_tx_head();
    ring[at++] = 0; /* leading delimiter: ends whatever a lost byte left unfinished */
    code_at = at++;
    crc = crc16_byte(CRC16_INIT, id);
    COBS_PUT(id);
    crc = crc16_byte(crc, seq);
    COBS_PUT(seq);
    while (n--) {
        uint8_t b = *p++;
        crc = crc16_byte(crc, b);
        COBS_PUT(b);
    }
    COBS_PUT((uint8_t)crc);
    COBS_PUT((uint8_t)(crc >> 8));
    ring[code_at] = code;
    ring[at++] = 0;
    uart_tx_commit(at);
    return 1;
}

/* Replies wait for room in the TX ring (telemetry leaves a reserve). */
static void send(uint8_t id, uint8_t seq, const void *payload, uint8_t n)
{
    while (!proto_queue(id, seq, payload, n, 0)) {
        wdt_reset();
    }
}

static uint8_t read_only(uint8_t id)
{
    return id == FW_CMD_PING || id == FW_CMD_VERSION || id == FW_CMD_STATUS ||
           id == FW_CMD_GET_PARAM || id == FW_CMD_HIL_STATE;
}

void proto_tick(uint32_t now_ms)
{
    if (last.msg > LAST_CAPTURE &&
        (uint16_t)((uint16_t)now_ms - last.at_ms) > (uint16_t)P(TIMEOUT_MS)) {
        last.msg = 0; /* too old to be repeated, and before its 16-bit time wraps */
    }
}

/* A reply; the one that answers a state-changing command is kept for its repeat. */
static void reply(uint8_t msg, uint8_t seq, const void *payload, uint8_t n)
{
    if (last.msg == LAST_CAPTURE) {
        last.msg = 0;
        if (!read_only(last.id) && n <= sizeof last.reply) {
            last.msg = msg;
            last.n = n;
            memcpy(last.reply, payload, n);
        }
    }
    send(msg, seq, payload, n);
}

void proto_ack_whole(uint8_t seq, const void *payload, uint8_t n)
{
    reply(FW_MSG_ACK, seq, payload, n);
}

/* the reply payloads of this function's callers: short ones (long replies are
 * built whole by their commands, proto_ack_whole) */
#define ACK_MAX 12u

void proto_ack(uint8_t cmd, uint8_t seq, const void *payload, uint8_t n)
{
    uint8_t buf[1 + ACK_MAX];
    buf[0] = cmd;
    if (n) {
        memcpy(buf + 1, payload, n);
    }
    reply(FW_MSG_ACK, seq, buf, (uint8_t)(n + 1u));
}

void proto_nack(uint8_t cmd, uint8_t seq, uint8_t err, uint8_t field, float lo, float hi)
{
    fw_nack m;
    m.cmd = cmd;
    m.error = err;
    m.field = field;
    m.lo = lo;
    m.hi = hi;
    reply(FW_MSG_NACK, seq, &m, sizeof m);
}

#if FW_BUILD_HIL
#define STEP_RATE_HZ hil_rate_hz()
#define BUSY() hil_running() /* EEPROM writes would stall the steps */
#else
#define STEP_RATE_HZ FW_RIG_CONTROL_HZ
#define BUSY() (g.duty != 0 || g.duty_cmd != 0 || g.speed_loop || g.force_loop)
#endif

/* expected payload length of each command, 0xFF: unknown id */
static uint8_t cmd_len(uint8_t id)
{
    switch (id) {
    case FW_CMD_PING: case FW_CMD_VERSION: case FW_CMD_SAVE_PARAMS: case FW_CMD_CAL_TARE:
    case FW_CMD_STATUS: case FW_CMD_STOP:
        return 0;
    case FW_CMD_SET_MODE: case FW_CMD_GET_PARAM: case FW_CMD_HIL_STATE:
        return 1;
    case FW_CMD_SET_DUTY:
        return 2;
    case FW_CMD_STREAM:
        return sizeof(fw_stream);
    case FW_CMD_SET_SPEED: case FW_CMD_SET_FORCE: case FW_CMD_CAL_GAIN: case FW_CMD_HIL_RUN:
        return 4;
    case FW_CMD_HIL_CONFIG:
        return sizeof(fw_hil_config);
    case FW_CMD_SET_PARAM:
        return sizeof(fw_param_value);
    case FW_CMD_SET_PARAMS:
        return 0xFE; /* a multiple of fw_param_value: set_params checks it */
    default:
        return 0xFF;
    }
}

/* The smallest value a limit may take now: a running set-point above it would
 * go on running beyond it. */
static float limit_floor(uint8_t id)
{
#if FW_BUILD_HIL
    (void)id;
#else
    if (id == FW_P_MAX_FORCE && g.force_loop) {
        return g.force_sp;
    }
    if (id == FW_P_OVERSPEED_RPM && g.speed_loop) {
        return g.speed_sp < 0.0f ? -g.speed_sp : g.speed_sp;
    }
#endif
    return 0.0f;
}

/* SET_PARAMS (and SET_PARAM: one pair): every value is checked in the set as
 * it would be after the command, and against what runs now; then all apply,
 * or none. A repeated id: its last value counts. */
static void set_params(uint8_t id, uint8_t seq, const uint8_t *pl, uint8_t n)
{
    float cand[FW_PARAM_COUNT];
    const uint8_t k = (uint8_t)(n / sizeof(fw_param_value));
    uint8_t i;
    if (k == 0 || k > FW_PARAM_COUNT || n % sizeof(fw_param_value)) {
        proto_nack(id, seq, FW_E_BAD_LENGTH, 0, (float)sizeof(fw_param_value),
                   (float)(FW_PARAM_COUNT * sizeof(fw_param_value)));
        return;
    }
    memcpy(cand, g_param, sizeof cand);
    for (i = 0; i < k; i++) {
        const uint8_t *e = pl + i * sizeof(fw_param_value);
        if (e[0] >= FW_PARAM_COUNT) {
            proto_nack(id, seq, FW_E_UNKNOWN_PARAM, e[0], 0.0f, (float)(FW_PARAM_COUNT - 1));
            return;
        }
        cand[e[0]] = proto_f32(e + 1);
    }
    for (i = 0; i < k; i++) {
        const uint8_t p = pl[i * sizeof(fw_param_value)];
        float lo, hi, floor = limit_floor(p);
        params_range_in(cand, p, &lo, &hi);
        if (!params_valid_in(cand, p)) {
            proto_nack(id, seq, FW_E_RANGE, p, lo, hi);
            return;
        }
        if (cand[p] < floor) {
            proto_nack(id, seq, FW_E_LIMIT, p, floor, hi);
            return;
        }
        if (cand[p] != g_param[p] && params_when(p) == FW_PW_IDLE && BUSY()) {
            proto_nack(id, seq, FW_E_STATE, p, 0.0f, 0.0f);
            return;
        }
    }
    memcpy(g_param, cand, sizeof cand);
    if (id == FW_CMD_SET_PARAMS) {
        proto_ack(id, seq, &k, 1);
    } else {
        fw_param_value pv;
        pv.id = pl[0];
        pv.value = g_param[pv.id];
        proto_ack(id, seq, &pv, sizeof pv);
    }
}

static void dispatch(uint8_t id, uint8_t seq, const uint8_t *pl, uint8_t n, uint32_t now_ms)
{
    uint8_t want = cmd_len(id);
    if (want == 0xFF) {
        proto_nack(id, seq, FW_E_UNKNOWN_CMD, 0, 0.0f, 0.0f);
        return;
    }
    safety_host_alive(now_ms);
    if (want == 0xFE) {
        set_params(id, seq, pl, n);
        return;
    }
    if (n != want) {
        proto_nack(id, seq, FW_E_BAD_LENGTH, 0, (float)want, (float)want);
        return;
    }
    switch (id) {
    case FW_CMD_PING:
        proto_ack(id, seq, NULL, 0);
        break;
    case FW_CMD_VERSION: {
        fw_version v;
#ifdef FW_TEST_PROTOCOL /* test build only: claims another protocol version */
        v.protocol = FW_TEST_PROTOCOL;
#else
        v.protocol = FW_PROTOCOL_VERSION;
#endif
        v.fw_major = FW_VERSION_MAJOR;
        v.fw_minor = FW_VERSION_MINOR;
        v.mode = g.mode;
        v.build_id = FW_BUILD_ID;
        v.reset_cause = g.reset_cause;
        v.n_params = FW_PARAM_COUNT;
        v.image = FW_BUILD_HIL ? FW_IMAGE_HIL : FW_IMAGE_RIG;
        proto_ack(id, seq, &v, sizeof v);
        break;
    }
    case FW_CMD_SET_MODE:
        if (pl[0] > FW_MODE_HIL) {
            proto_nack(id, seq, FW_E_RANGE, 0, 0.0f, (float)FW_MODE_HIL);
            break;
        }
        if (pl[0] == (FW_BUILD_HIL ? FW_MODE_RIG : FW_MODE_HIL)) { /* the other image's mode */
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
            break;
        }
        if (pl[0] == FW_MODE_IDLE) {
#if FW_BUILD_HIL
            hil_mode_idle();
#else
            control_all_off();
#endif
            safety_clear();
        }
        g.mode = pl[0];
        safety_clear_timeout();
        proto_ack(id, seq, &g.mode, 1);
        break;
#if FW_BUILD_HIL
    case FW_CMD_SET_DUTY: case FW_CMD_SET_SPEED: case FW_CMD_SET_FORCE:
    case FW_CMD_HIL_CONFIG: case FW_CMD_HIL_RUN: case FW_CMD_HIL_STATE:
        hil_command(id, seq, pl);
        break;
#else
    case FW_CMD_HIL_CONFIG: case FW_CMD_HIL_RUN: case FW_CMD_HIL_STATE:
        proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* HIL image only */
        break;
    case FW_CMD_SET_DUTY: {
        int16_t d;
        memcpy(&d, pl, 2);
        if (d < -32767) {
            proto_nack(id, seq, FW_E_RANGE, 0, -32767.0f, 32767.0f);
        } else if (g.mode != FW_MODE_RIG || (g.flags & FW_F_OVERSPEED)) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            g.speed_loop = 0;
            g.speed_sp = 0.0f;
            g.duty_cmd = d;
            g.duty = motor_set(d);
            safety_clear_timeout();
            proto_ack(id, seq, &g.duty, 2);
        }
        break;
    }
    case FW_CMD_SET_SPEED: {
        float v = proto_f32(pl);
        float lim = P(OVERSPEED_RPM);
        if (!proto_in_range(v, -lim, lim)) {
            proto_nack(id, seq, FW_E_RANGE, 0, -lim, lim);
        } else if (g.mode != FW_MODE_RIG || (g.flags & FW_F_OVERSPEED)) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            control_start_speed(v);
            safety_clear_timeout();
            proto_ack(id, seq, &g.speed_sp, 4);
        }
        break;
    }
    case FW_CMD_SET_FORCE: {
        float v = proto_f32(pl);
        float lim = P(MAX_FORCE);
        if (!proto_in_range(v, 0.0f, lim)) {
            proto_nack(id, seq, FW_E_RANGE, 0, 0.0f, lim);
        } else if (g.mode != FW_MODE_RIG || (g.flags & FW_F_OVERSPEED)) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f);
        } else {
            control_start_force(v);
            safety_clear_timeout();
            proto_ack(id, seq, &g.force_sp, 4);
        }
        break;
    }
#endif
    case FW_CMD_STREAM: {
        fw_stream s;
        uint16_t rate = STEP_RATE_HZ, max_hz = rate < 1000u ? rate : 1000u;
        memcpy(&s, pl, sizeof s);
        if (s.on > 1) {
            proto_nack(id, seq, FW_E_RANGE, 0, 0.0f, 1.0f);
        } else if (s.on && (s.rate_hz < 1 || s.rate_hz > max_hz || rate % s.rate_hz != 0)) {
            /* must divide the step rate (rig: 1, 2, 4, 5, 8, 10, ... 500, 1000) */
            proto_nack(id, seq, FW_E_RANGE, 1, 1.0f, (float)max_hz);
        } else {
            g.streaming = s.on;
            if (s.on) {
                g.stream_hz = s.rate_hz;
                g.stream_div = (uint16_t)(rate / s.rate_hz);
                g.stream_cnt = 0;
#if FW_BUILD_HIL
                hil_stream_restart();
#endif
            } else {
                s.rate_hz = 0;
            }
            proto_ack(id, seq, &s, sizeof s);
        }
        break;
    }
    case FW_CMD_SET_PARAM:
        set_params(id, seq, pl, n);
        break;
    case FW_CMD_GET_PARAM: {
        fw_param_value pv;
        pv.id = pl[0];
        if (pv.id >= FW_PARAM_COUNT) {
            proto_nack(id, seq, FW_E_UNKNOWN_PARAM, pv.id, 0.0f, (float)(FW_PARAM_COUNT - 1));
            break;
        }
        pv.value = g_param[pv.id];
        proto_ack(id, seq, &pv, sizeof pv);
        break;
    }
    case FW_CMD_SAVE_PARAMS:
        if (BUSY()) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* EEPROM writes stall the loop */
        } else if (params_save() != 0) {
            proto_nack(id, seq, FW_E_EEPROM, 0, 0.0f, 0.0f);
        } else {
            g.flags &= (uint16_t)~FW_F_EEPROM_DEFAULTS;
            proto_ack(id, seq, NULL, 0);
        }
        break;
#if FW_BUILD_HIL
    case FW_CMD_CAL_TARE: case FW_CMD_CAL_GAIN:
        proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* no load cell */
        break;
#else
    case FW_CMD_CAL_TARE: {
        float lo, hi;
        float m = control_adc_mean();
        if (BUSY()) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* a loaded zero would move the brake */
        } else if (params_set(FW_P_FORCE_OFFSET, m) != 0) {
            params_range(FW_P_FORCE_OFFSET, &lo, &hi);
            proto_nack(id, seq, FW_E_RANGE, FW_P_FORCE_OFFSET, lo, hi);
        } else {
            proto_ack(id, seq, &g_param[FW_P_FORCE_OFFSET], 4);
        }
        break;
    }
    case FW_CMD_CAL_GAIN: {
        float load = proto_f32(pl);
        float d = control_adc_mean() - P(FORCE_OFFSET);
        float lo, hi;
        params_range(FW_P_FORCE_GAIN, &lo, &hi);
        if (BUSY()) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* a new gain would move the brake */
        } else if (!(d >= 1.0f)) {
            proto_nack(id, seq, FW_E_STATE, 0, 0.0f, 0.0f); /* no load seen above the tare */
        } else if (params_set(FW_P_FORCE_GAIN, load / d) != 0) {
            /* the gain itself is checked: a load at the edge of lo * d .. hi * d can
             * round to a gain one ulp outside its range */
            proto_nack(id, seq, FW_E_RANGE, 0, lo * d, hi * d);
        } else {
            proto_ack(id, seq, &g_param[FW_P_FORCE_GAIN], 4);
        }
        break;
    }
#endif
    case FW_CMD_STATUS: {
        struct {
            uint8_t cmd;
            fw_status s;
        } FW_PACKED r;
        r.cmd = id;
        r.s.flags = state_flags();
        r.s.mode = g.mode;
        r.s.reset_cause = g.reset_cause;
        r.s.uptime_ms = now_ms;
        r.s.steps = g.steps;
        r.s.overruns = g.overruns;
        r.s.rx_errors = g.rx_errors;
        r.s.tx_dropped = g.tx_dropped;
        r.s.worst_step_cycles = g.worst_step_cycles;
        r.s.speed_setpoint_rpm = g.speed_sp;
        r.s.force_setpoint_n = g.force_sp;
        r.s.rx_overflows = uart_rx_overflows();
        r.s.repeats = g.repeats;
        proto_ack_whole(seq, &r, sizeof r);
        break;
    }
    case FW_CMD_STOP:
#if FW_BUILD_HIL
        hil_inputs_off();
#else
        control_all_off();
#endif
        safety_clear();
        proto_ack(id, seq, NULL, 0);
        break;
    default:
        break;
    }
}

static void handle_frame(uint32_t now_ms)
{
    uint8_t *pkt = rx_frame; /* decoded in place: 100 bytes less stack */
    int16_t n;
    uint16_t crc;
    if (last.msg == LAST_CAPTURE) {
        last.msg = 0; /* the last command sent no reply: nothing to repeat */
    }
    if (rx_overlong) {
        g.rx_errors++;
        proto_nack(0, 0, FW_E_BAD_FRAME, 0, 0.0f, 0.0f);
        return;
    }
    n = cobs_decode(rx_frame, rx_len, pkt, FW_MAX_PACKET);
    if (n < 4) {
        g.rx_errors++;
        proto_nack(0, 0, FW_E_BAD_FRAME, 0, 0.0f, 0.0f);
        return;
    }
    crc = crc16_update(CRC16_INIT, pkt, (uint8_t)(n - 2));
    if (pkt[n - 2] != (uint8_t)crc || pkt[n - 1] != (uint8_t)(crc >> 8)) {
        g.rx_errors++;
        proto_nack(0, 0, FW_E_BAD_CRC, 0, 0.0f, 0.0f);
        return;
    }
    if (last.msg > LAST_CAPTURE && pkt[0] == last.id && pkt[1] == last.seq && crc == last.crc &&
        (uint16_t)((uint16_t)now_ms - last.at_ms) <= (uint16_t)P(TIMEOUT_MS)) {
        safety_host_alive(now_ms);
        g.repeats++;
        send(last.msg, last.seq, last.reply, last.n);
        return;
    }
    last.id = pkt[0];
    last.seq = pkt[1];
    last.crc = crc;
    last.at_ms = (uint16_t)now_ms;
    /* an unknown command is not kept: its repeat must not count as the host alive */
    last.msg = cmd_len(pkt[0]) == 0xFF ? 0 : LAST_CAPTURE;
    dispatch(pkt[0], pkt[1], pkt + 2, (uint8_t)(n - 4), now_ms);
}

void proto_poll(uint32_t now_ms)
{
    uint8_t c;
    if (uart_rx_overflowed()) { /* reported in the next telemetry frame */
        g.since_frame |= FW_F_RX_OVERFLOW;
    }
    /* at most one frame per call: the control tick is checked in between */
    while (uart_getc(&c)) {
        if (c == 0) {
            uint8_t had = rx_len || rx_overlong;
            if (had) {
                handle_frame(now_ms);
            }
            rx_len = 0;
            rx_overlong = 0;
            if (had) {
                return;
            }
        } else if (rx_len < sizeof rx_frame) {
            rx_frame[rx_len++] = c;
        } else {
            rx_overlong = 1;
        }
    }
}
