/* Seed corpus in the record format of records.h, from protocol.h's commands:
 * one input per command with a typical payload (single_*), and sequences
 * (seq_*): rig mode, set-points, limits, calibration, repeats, timeouts,
 * over-speed, streaming, bad frames, EEPROM images and faults.
 * Usage: gen_seeds DIR */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "records.h"

typedef struct {
    uint8_t b[1024];
    size_t n;
} seed;

static const char *dir;

static void put(seed *s, uint8_t v)
{
    s->b[s->n++] = v;
}

static void put16(seed *s, uint16_t v)
{
    put(s, (uint8_t)v);
    put(s, (uint8_t)(v >> 8));
}

static void putf(seed *s, float v) /* a raw float value selector */
{
    uint8_t b[4];
    int i;
    memcpy(b, &v, 4);
    put(s, VAL_RAW_SEL);
    for (i = 0; i < 4; i++) {
        put(s, b[i]);
    }
}

static void start(seed *s, uint8_t header)
{
    s->n = 0;
    put(s, header);
}

static void save(const seed *s, const char *name)
{
    char path[4096];
    FILE *f;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "wb");
    if (!f || fwrite(s->b, 1, s->n, f) != s->n || fclose(f) != 0) {
        perror(path);
        exit(1);
    }
}

/* a command's record head: type and delivery, command selector, seq */
static void cmd(seed *s, uint8_t type, uint8_t dlv, uint8_t id, uint8_t seq)
{
    size_t i;
    put(s, (uint8_t)(type | dlv << 4));
    for (i = 0; i < N_CMDS && cmd_ids[i] != id; i++) {
    }
    if (i == N_CMDS) {
        put(s, CMD_RAW_SEL);
        put(s, id);
    } else {
        put(s, (uint8_t)i);
    }
    put(s, seq);
}

static void c0(seed *s, uint8_t id, uint8_t seq) /* no payload */
{
    cmd(s, REC_FRAME, 0, id, seq);
}

static void c_mode(seed *s, uint8_t mode, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_SET_MODE, seq);
    put(s, mode);
}

static void c_duty(seed *s, int16_t d, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_SET_DUTY, seq);
    put16(s, (uint16_t)d);
}

static void c_f32(seed *s, uint8_t id, float v, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, id, seq);
    putf(s, v);
}

static void c_stream(seed *s, uint8_t on, uint16_t hz, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_STREAM, seq);
    put(s, on);
    put(s, RATE_RAW_SEL);
    put16(s, hz);
}

static void c_param(seed *s, uint8_t p, float v, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_SET_PARAM, seq);
    put(s, p);
    putf(s, v);
}

static void c_get(seed *s, uint8_t p, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_GET_PARAM, seq);
    put(s, p);
}

static void c_params2(seed *s, uint8_t p1, float v1, uint8_t p2, float v2, uint8_t seq)
{
    cmd(s, REC_FRAME, 0, FW_CMD_SET_PARAMS, seq);
    put(s, 2);
    put(s, p1);
    putf(s, v1);
    put(s, p2);
    putf(s, v2);
}

/* REC_TIME records that add up to ms */
static void time_ms(seed *s, unsigned ms)
{
    unsigned k;
    while (ms >= TIME_LONG_MS) {
        k = ms / TIME_LONG_MS > 256u - TIME_LONG_SEL ? 256u - TIME_LONG_SEL : ms / TIME_LONG_MS;
        put(s, REC_TIME);
        put(s, (uint8_t)(TIME_LONG_SEL + k - 1u));
        ms -= k * TIME_LONG_MS;
    }
    while (ms >= 64u) {
        k = ms / TIME_MID_MS > TIME_LONG_SEL - TIME_MID_SEL ? TIME_LONG_SEL - TIME_MID_SEL
                                                            : ms / TIME_MID_MS;
        put(s, REC_TIME);
        put(s, (uint8_t)(TIME_MID_SEL + k - 1u));
        ms -= k * TIME_MID_MS;
    }
    if (ms) {
        put(s, REC_TIME);
        put(s, (uint8_t)ms);
    }
}

static void sensors(seed *s, int16_t motor, int16_t rotor, uint16_t adc)
{
    put(s, REC_SENSOR);
    put(s, SENSOR_ALL);
    put16(s, (uint16_t)motor);
    put16(s, (uint16_t)rotor);
    put16(s, adc);
}

static void singles(void)
{
    static const struct {
        uint8_t id;
        const char *name;
    } plain[] = {{FW_CMD_PING, "ping"}, {FW_CMD_VERSION, "version"}, {FW_CMD_STATUS, "status"},
                 {FW_CMD_STOP, "stop"}, {FW_CMD_SAVE_PARAMS, "save_params"},
                 {FW_CMD_CAL_TARE, "cal_tare"}};
    seed s;
    char name[64];
    size_t i;
    for (i = 0; i < sizeof plain / sizeof plain[0]; i++) {
        start(&s, HDR_MCUSR(1));
        c0(&s, plain[i].id, 1);
        snprintf(name, sizeof name, "single_%s", plain[i].name);
        save(&s, name);
    }
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    save(&s, "single_set_mode");
    start(&s, HDR_MCUSR(1));
    c_duty(&s, 8000, 1);
    save(&s, "single_set_duty");
    start(&s, HDR_MCUSR(1));
    c_f32(&s, FW_CMD_SET_SPEED, 55.0f, 1);
    save(&s, "single_set_speed");
    start(&s, HDR_MCUSR(1));
    c_f32(&s, FW_CMD_SET_FORCE, 5.0f, 1);
    save(&s, "single_set_force");
    start(&s, HDR_MCUSR(1));
    c_stream(&s, 1, 100, 1);
    save(&s, "single_stream");
    start(&s, HDR_MCUSR(1));
    c_get(&s, FW_P_OVERSPEED_RPM, 1);
    save(&s, "single_get_param");
    start(&s, HDR_MCUSR(1));
    c_param(&s, FW_P_TIMEOUT_MS, 1000.0f, 1);
    save(&s, "single_set_param");
    start(&s, HDR_MCUSR(1));
    c_params2(&s, FW_P_SPEED_KP, 0.005f, FW_P_SPEED_KI, 0.03f, 1);
    save(&s, "single_set_params");
    start(&s, HDR_MCUSR(1));
    sensors(&s, 0, 0, 400);
    time_ms(&s, 20);
    c_f32(&s, FW_CMD_CAL_GAIN, 10.0f, 1);
    save(&s, "single_cal_gain");
    start(&s, HDR_MCUSR(1));
    cmd(&s, REC_FRAME, 0, FW_CMD_HIL_CONFIG, 1);
    put(&s, 0);
    put(&s, 2);
    put16(&s, 1000);
    save(&s, "single_hil_config");
    start(&s, HDR_MCUSR(1));
    cmd(&s, REC_FRAME, 0, FW_CMD_HIL_RUN, 1);
    put16(&s, 100);
    put16(&s, 0);
    save(&s, "single_hil_run");
    start(&s, HDR_MCUSR(1));
    cmd(&s, REC_FRAME, 0, FW_CMD_HIL_STATE, 1);
    put(&s, 0);
    save(&s, "single_hil_state");
    start(&s, HDR_MCUSR(1));
    cmd(&s, REC_FRAME, 0, 0x42, 1);
    put(&s, 2);
    put(&s, 0xAA);
    put(&s, 0x55);
    save(&s, "single_unknown");
}

static void sequences(void)
{
    seed s;
    int k;

    /* rig mode, brake force and speed together, stop */
    start(&s, HDR_MCUSR(1));
    sensors(&s, 0, 0, 300);
    c_mode(&s, FW_MODE_RIG, 1);
    c_f32(&s, FW_CMD_SET_FORCE, 5.0f, 2);
    c_f32(&s, FW_CMD_SET_SPEED, 55.0f, 3);
    sensors(&s, 1800, 1700, 380);
    time_ms(&s, 200);
    c0(&s, FW_CMD_STATUS, 4);
    c_f32(&s, FW_CMD_SET_FORCE, 0.0f, 5);
    c0(&s, FW_CMD_STOP, 6);
    save(&s, "seq_rig_force_speed");

    /* limits below running set-points, all-or-none sets */
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_f32(&s, FW_CMD_SET_FORCE, 20.0f, 2);
    c_param(&s, FW_P_MAX_FORCE, 10.0f, 3);
    c_f32(&s, FW_CMD_SET_SPEED, -100.0f, 4);
    c_param(&s, FW_P_OVERSPEED_RPM, 50.0f, 5);
    c_params2(&s, FW_P_MAX_FORCE, 25.0f, FW_P_OVERSPEED_RPM, 99.0f, 6);
    c_params2(&s, FW_P_MAX_FORCE, 20.0f, FW_P_OVERSPEED_RPM, 100.0f, 7);
    c_params2(&s, FW_P_SERVO_MIN_US, 900.0f, FW_P_SPEED_KP, 0.01f, 8);
    c_f32(&s, FW_CMD_SET_SPEED, 101.0f, 9);
    c0(&s, FW_CMD_STATUS, 10);
    save(&s, "seq_limits");

    /* calibration and idle-only parameters refused while busy, then idle */
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_duty(&s, 5000, 2);
    c0(&s, FW_CMD_CAL_TARE, 3);
    c_f32(&s, FW_CMD_CAL_GAIN, 10.0f, 4);
    c_param(&s, FW_P_FORCE_OFFSET, 3.0f, 5);
    c_param(&s, FW_P_SPEED_KP, 0.01f, 6);
    c0(&s, FW_CMD_SAVE_PARAMS, 7);
    c0(&s, FW_CMD_STOP, 8);
    c0(&s, FW_CMD_CAL_TARE, 9);
    save(&s, "seq_busy");

    /* tare, gain, save, reboot: the image loads */
    start(&s, HDR_MCUSR(1));
    sensors(&s, 0, 0, 100);
    time_ms(&s, 20);
    c0(&s, FW_CMD_CAL_TARE, 1);
    sensors(&s, 0, 0, 400);
    time_ms(&s, 20);
    c_f32(&s, FW_CMD_CAL_GAIN, 15.0f, 2);
    c_f32(&s, FW_CMD_CAL_GAIN, 1.0e4f, 3);
    c0(&s, FW_CMD_SAVE_PARAMS, 4);
    put(&s, REC_REBOOT);
    put(&s, 1u << 3); /* watchdog */
    c_get(&s, FW_P_FORCE_GAIN, 1);
    c0(&s, FW_CMD_VERSION, 2);
    save(&s, "seq_calibrate");

    /* repeats: answered again, not acted on twice; not after another frame
     * or after TIMEOUT_MS */
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_f32(&s, FW_CMD_SET_FORCE, 5.0f, 2);
    put(&s, REC_REPEAT);
    put(&s, REC_REPEAT | (DLV_TICK | 1u) << 4);
    c0(&s, FW_CMD_STATUS, 3);
    put(&s, REC_REPEAT);
    c_f32(&s, FW_CMD_SET_FORCE, 5.0f, 2);
    time_ms(&s, 600);
    put(&s, REC_REPEAT);
    c_params2(&s, FW_P_SPEED_KP, 0.005f, FW_P_SPEED_KI, 0.03f, 4);
    put(&s, REC_REPEAT);
    save(&s, "seq_repeat");

    /* host silence while the motor runs, then the flag cleared */
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_duty(&s, 10000, 2);
    time_ms(&s, 640);
    c0(&s, FW_CMD_STATUS, 3);
    c_param(&s, FW_P_TIMEOUT_MS, 20.0f, 4);
    c_f32(&s, FW_CMD_SET_SPEED, 30.0f, 5);
    time_ms(&s, 30);
    c0(&s, FW_CMD_PING, 6);
    save(&s, "seq_timeout");

    /* over-speed trip: latched, motion refused, re-trips while coasting */
    start(&s, HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_duty(&s, 20000, 2);
    sensors(&s, 15000, 0, 0);
    time_ms(&s, 20);
    c_duty(&s, 1000, 3);
    c0(&s, FW_CMD_STOP, 4);
    time_ms(&s, 5);
    sensors(&s, 0, -16000, 0);
    time_ms(&s, 600);
    c0(&s, FW_CMD_STOP, 5);
    sensors(&s, 0, 0, 0);
    time_ms(&s, 600);
    c0(&s, FW_CMD_STOP, 6);
    c_duty(&s, 1000, 7);
    save(&s, "seq_overspeed");

    /* telemetry at 1 kHz under a burst of commands: TX back-pressure */
    start(&s, HDR_MCUSR(1));
    c_stream(&s, 1, 1000, 1);
    c_mode(&s, FW_MODE_RIG, 2);
    c_f32(&s, FW_CMD_SET_FORCE, 8.0f, 3);
    time_ms(&s, 30);
    for (k = 0; k < 12; k++) {
        cmd(&s, REC_FRAME, DLV_BURST, FW_CMD_STATUS, (uint8_t)(10 + k));
    }
    time_ms(&s, 10);
    c_stream(&s, 0, 0, 30);
    save(&s, "seq_stream");

    /* bad frames of every kind, garbage, wrong lengths, an RX overflow */
    start(&s, HDR_MCUSR(1));
    for (k = 0; k < N_BAD; k++) {
        cmd(&s, REC_FRAME_BAD, 0, FW_CMD_SET_MODE, (uint8_t)k);
        put(&s, 1);
        put(&s, (uint8_t)k);
        put(&s, (uint8_t)(3 * k + 1));
    }
    put(&s, REC_RAW);
    put(&s, 8);
    for (k = 0; k < 8; k++) {
        put(&s, (uint8_t)(k * 77 + 1));
    }
    put(&s, REC_RAW | DLV_BURST << 4);
    put(&s, 200);
    for (k = 0; k < 200; k++) {
        put(&s, (uint8_t)(k & 1 ? 0 : k + 1));
    }
    cmd(&s, REC_FRAME_LEN, 0, FW_CMD_SET_SPEED, 20);
    put(&s, 3);
    put(&s, 1);
    put(&s, 2);
    put(&s, 3);
    cmd(&s, REC_FRAME_LEN, 0, FW_CMD_SET_PARAMS, 21);
    put(&s, 7);
    for (k = 0; k < 7; k++) {
        put(&s, 1);
    }
    c0(&s, FW_CMD_STATUS, 22);
    save(&s, "seq_bad_frames");

    /* a valid EEPROM image at boot; a stuck EEPROM byte fails the save */
    start(&s, HDR_EE_IMAGE | HDR_MCUSR(2));
    for (k = 0; k < FW_PARAM_COUNT; k++) {
        put(&s, k == FW_P_TIMEOUT_MS ? VAL_HI : VAL_TYPICAL);
    }
    c0(&s, FW_CMD_STATUS, 1);
    put(&s, REC_EEFAULT);
    put(&s, 10);
    c_param(&s, FW_P_SPEED_KP, 0.25f, 2);
    c0(&s, FW_CMD_SAVE_PARAMS, 3);
    put(&s, REC_EEFAULT);
    put(&s, 0xFF);
    c0(&s, FW_CMD_SAVE_PARAMS, 4);
    put(&s, REC_REBOOT);
    put(&s, 1u << 1);
    c_get(&s, FW_P_SPEED_KP, 1);
    save(&s, "seq_eeprom");

    /* frames in 1- and 3-byte chunks with control steps in between */
    start(&s, HDR_MCUSR(1));
    cmd(&s, REC_FRAME, DLV_TICK | 1u, FW_CMD_SET_MODE, 1);
    put(&s, FW_MODE_RIG);
    cmd(&s, REC_FRAME, DLV_TICK | 2u, FW_CMD_SET_FORCE, 2);
    putf(&s, 3.0f);
    cmd(&s, REC_FRAME, 3u, FW_CMD_STATUS, 3);
    save(&s, "seq_chunks");

    /* 49.7 days up: the ms clock wraps while the motor runs */
    start(&s, HDR_UPTIME | HDR_MCUSR(1));
    c_mode(&s, FW_MODE_RIG, 1);
    c_param(&s, FW_P_TIMEOUT_MS, 60000.0f, 2);
    c_duty(&s, 3000, 3);
    time_ms(&s, 32768);
    c0(&s, FW_CMD_PING, 4);
    time_ms(&s, 1000);
    c0(&s, FW_CMD_STATUS, 5);
    save(&s, "seq_uptime");
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s DIR\n", argv[0]);
        return 2;
    }
    dir = argv[1];
    singles();
    sequences();
    return 0;
}
