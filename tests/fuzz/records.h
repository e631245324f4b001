/* The fuzz input format (harness.c reads it, gen_seeds.c writes it, mutator.c
 * cuts it at record boundaries). Every byte string is a valid input: a field
 * cut off by the end reads as 0.
 *
 *   input  = header record*
 *   header = H [eeprom]      H bits 0-1: EEPROM at power-on (HDR_EE_*),
 *                            bit 2: the board has been up for 49.7 days (ms clock
 *                            near its wrap), bit 3: the encoders near their 32-bit
 *                            wrap, bits 4-7: MCUSR (PORF, EXTRF, BORF, WDRF)
 *     HDR_EE_IMAGE:   a valid image of FW_PARAM_COUNT values (value selectors)
 *     HDR_EE_FLIPPED: the same, then position and xor mask of one corrupt byte
 *     HDR_EE_RAW:     EE_RAW_BYTES raw bytes
 *   record = T body          T bits 0-3: type (REC_*), bits 4-7: delivery (DLV_*)
 *
 * Frames are built valid (COBS, CRC) from a command selector, seq and a
 * payload made of selectors, so that most inputs reach the command handler:
 *   command selector C: C < CMD_RAW_SEL: the C % N_CMDS'th of cmd_ids[]; else
 *                       the id is the next byte (unknown ids, 0, replies)
 *   value selector V (floats): V < VAL_RAW_SEL: an interesting value (VAL_*,
 *                       some of them from the state now: ranges, limits,
 *                       set-points); else 4 raw bytes (LE float) follow */
#ifndef FUZZ_RECORDS_H
#define FUZZ_RECORDS_H
#include "protocol.h"

enum hdr_eeprom { HDR_EE_BLANK = 0, HDR_EE_IMAGE = 1, HDR_EE_FLIPPED = 2, HDR_EE_RAW = 3 };
#define HDR_UPTIME 0x04u
#define HDR_ENC_WRAP 0x08u
#define HDR_MCUSR(bits) ((uint8_t)((bits) << 4))
#define EE_RAW_BYTES 64

enum rec_type {
    REC_FRAME = 0,      /* 0..6: C, seq, payload for the command */
    REC_FRAME_LEN = 7,  /* C, seq, n % 97, n raw payload bytes (lengths of any kind) */
    REC_FRAME_BAD = 8,  /* as REC_FRAME, then corruption K (BAD_*) and a position byte */
    REC_RAW = 9,        /* n, n raw bytes */
    REC_REPEAT = 10,    /* the last frame built, byte for byte */
    REC_TIME = 11,      /* 11, 12: D (TIME_*) */
    REC_SENSOR = 13,    /* S & 3: SENSOR_*, then i16 LE speeds (counts/s) / u16 ADC */
    REC_REBOOT = 14,    /* M: MCUSR bits (watchdog or external reset), EEPROM kept */
    REC_EEFAULT = 15    /* A: A < EE_IMAGE_BYTES: writes to that EEPROM byte do not take;
                           else the EEPROM is healthy again */
};
#define REC_TYPE(t) ((t) & 0x0Fu)
#define REC_DLV(t) ((t) >> 4)

/* Delivery of a record's bytes: in chunks, the foreground running after
 * each; or all at once with no foreground at all until the next record (a
 * burst that can overflow the 128-byte RX ring). */
#define DLV_CHUNK(d) ((d) & 3u) /* chunk sizes dlv_chunk[]: whole, 1, 3, 17 bytes */
#define DLV_TICK 0x4u           /* a control tick between chunks */
#define DLV_BURST 0x8u

enum bad_kind { BAD_FLIP = 0, BAD_CRC = 1, BAD_TRUNCATE = 2, BAD_ZERO = 3, BAD_OVERLONG = 4,
                BAD_NO_LEAD = 5, N_BAD = 6 };

/* REC_TIME's D: below TIME_MID_SEL D % 64 ms; below TIME_LONG_SEL
 * (D - TIME_MID_SEL + 1) * TIME_MID_MS ms; else a long silence with the
 * shafts brought to rest: (D - TIME_LONG_SEL + 1) * TIME_LONG_MS ms (the host
 * timeout at its longest, the 16-bit ms stamps' wrap). Every ms is a tick of main.c's
 * loop; when a control step could change nothing but the counters
 * (harness.c: quiescent) the tick leaves it out, so that long silences cost
 * little. */
#define TIME_MID_SEL 0xC0u
#define TIME_LONG_SEL 0xFCu
#define TIME_MID_MS 10u
#define TIME_LONG_MS 16384u

enum sensor_kind { SENSOR_MOTOR = 0, SENSOR_ROTOR = 1, SENSOR_ADC = 2, SENSOR_ALL = 3 };

#define CMD_RAW_SEL 0xF0u
#define VAL_RAW_SEL 0xE0u
/* value selectors (harness.c: pick_value) */
enum val_sel {
    VAL_ZERO, VAL_NEG_ZERO, VAL_ONE, VAL_MINUS_ONE, VAL_NAN, VAL_INF, VAL_NEG_INF, VAL_DENORMAL,
    VAL_MAX, VAL_HALF,
    VAL_LO, VAL_HI, VAL_TYPICAL, VAL_BELOW_LO, VAL_ABOVE_HI, VAL_MID, VAL_CUR, VAL_BELOW_CUR,
    VAL_ABOVE_CUR,                  /* of the field's range now */
    VAL_OVERSPEED, VAL_NEG_OVERSPEED, VAL_MAX_FORCE, VAL_FORCE_SP, VAL_ABS_SPEED_SP,
    VAL_FIVE, VAL_55, VAL_NEG_55, VAL_HUNDRED,
    N_VAL
};
#define EE_IMAGE_BYTES 62 /* magic, version, count, values, crc (firmware/params.c) */

/* small-integer selectors */
#define MODE_RAW_SEL 0xC0u  /* below: % 3 */
#define PARAM_RAW_SEL 0xF0u /* below: % (FW_PARAM_COUNT + 1) */
#define ON_RAW_SEL 0xE0u    /* below: & 1 */
#define RATE_RAW_SEL 0xE0u  /* below: the divisors of 1000, stream_rates[] */

static const uint8_t cmd_ids[] = {
    FW_CMD_PING, FW_CMD_VERSION, FW_CMD_SET_MODE, FW_CMD_SET_DUTY, FW_CMD_SET_SPEED,
    FW_CMD_SET_FORCE, FW_CMD_STREAM, FW_CMD_GET_PARAM, FW_CMD_SET_PARAM, FW_CMD_SAVE_PARAMS,
    FW_CMD_CAL_TARE, FW_CMD_CAL_GAIN, FW_CMD_STATUS, FW_CMD_STOP, FW_CMD_HIL_CONFIG,
    FW_CMD_HIL_RUN, FW_CMD_HIL_STATE, FW_CMD_SET_PARAMS};
#define N_CMDS (sizeof cmd_ids)

static const uint16_t stream_rates[16] = {1, 2, 4, 5, 8, 10, 20, 25, 40, 50, 100, 125, 200, 250,
                                          500, 1000};
#endif
