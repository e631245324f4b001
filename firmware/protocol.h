/* The wire format between the host and the board, defined once.
 *
 * The firmware compiles it; the host reads it through cffi (preprocessed with
 * -DFW_CFFI=1), so frame layouts, ids and error codes are never re-typed.
 *
 * Framing: every packet is COBS-encoded and ends with a 0x00 delimiter.
 *   packet = id (u8) | seq (u8) | payload (0..FW_MAX_PAYLOAD bytes) | crc16 (u16 LE)
 * crc16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
 * final xor) over id, seq and payload. All multi-byte fields little-endian;
 * floats are IEEE-754 binary32.
 *
 * The host initiates everything. Every command packet is answered by exactly
 * one FW_MSG_ACK or FW_MSG_NACK carrying the command's id and seq. Telemetry
 * frames are sent unsolicited once streaming is on; their own seq counts
 * telemetry frames (mod 256) and the step counter inside detects losses.
 */
#ifndef FW_PROTOCOL_H
#define FW_PROTOCOL_H

#ifndef FW_CFFI
#include <stdint.h>
#define FW_PACKED __attribute__((packed))
#else
#define FW_PACKED
#endif

enum fw_limits {
    FW_PROTOCOL_VERSION = 1,
    FW_MAX_PAYLOAD = 96,  /* bytes of payload in one packet */
    FW_MAX_PACKET = 100,  /* id + seq + payload + crc */
    FW_MAX_FRAME = 102,   /* COBS-encoded packet + delimiter */
    FW_BAUD = 1000000     /* 1 Mbaud: 0 % error at 16 MHz with U2X (UBRR0 = 1) */
};

/* Command ids, host -> board. */
enum fw_cmd {
    FW_CMD_PING = 0x01,        /* -> ACK, no payload */
    FW_CMD_VERSION = 0x02,     /* -> ACK fw_version */
    FW_CMD_SET_MODE = 0x03,    /* u8 fw_mode -> ACK u8 mode applied */
    FW_CMD_SET_DUTY = 0x04,    /* i16 duty, q15 (-32767..32767 = -1..1) -> ACK i16 applied */
    FW_CMD_SET_SPEED = 0x05,   /* f32 motor speed set-point, RPM -> ACK f32 applied */
    FW_CMD_SET_FORCE = 0x06,   /* f32 brake normal-force set-point, N -> ACK f32 applied */
    FW_CMD_STREAM = 0x07,      /* fw_stream -> ACK fw_stream applied */
    FW_CMD_GET_PARAM = 0x08,   /* u8 fw_param id -> ACK fw_param_value */
    FW_CMD_SET_PARAM = 0x09,   /* fw_param_value -> ACK fw_param_value applied */
    FW_CMD_SAVE_PARAMS = 0x0A, /* -> ACK (parameters and calibration written to EEPROM) */
    FW_CMD_CAL_TARE = 0x0B,    /* -> ACK f32 new zero offset, ADC counts */
    FW_CMD_CAL_GAIN = 0x0C,    /* f32 known load now on the sensor, N -> ACK f32 gain, N/count */
    FW_CMD_STATUS = 0x0D,      /* -> ACK fw_status */
    FW_CMD_STOP = 0x0E         /* motor off, brake released, set-points cleared -> ACK */
};

/* Message ids, board -> host. */
enum fw_msg {
    FW_MSG_ACK = 0x80,       /* u8 command id, then the command's reply payload */
    FW_MSG_NACK = 0x81,      /* fw_nack */
    FW_MSG_TELEMETRY = 0x82  /* fw_telemetry */
};

/* NACK error codes. */
enum fw_error {
    FW_E_UNKNOWN_CMD = 1, /* no such command id */
    FW_E_BAD_LENGTH = 2,  /* payload length wrong for the command */
    FW_E_RANGE = 3,       /* value out of range: fw_nack.lo .. fw_nack.hi */
    FW_E_BAD_CRC = 4,     /* CRC mismatch (reply carries id 0, seq 0: the header is not trusted) */
    FW_E_BAD_FRAME = 5,   /* COBS decoding failed or packet too long/short */
    FW_E_STATE = 6,       /* not allowed now (wrong mode, safety trip active) */
    FW_E_EEPROM = 7,      /* EEPROM write or verify failed */
    FW_E_UNKNOWN_PARAM = 8
};

enum fw_mode {
    FW_MODE_IDLE = 0, /* motor off, brake released */
    FW_MODE_RIG = 1,  /* real I/O: duty or speed PI, brake-force PI */
    FW_MODE_HIL = 2   /* the board simulates the drill string (issue 4) */
};

/* Status flags (fw_telemetry.flags, fw_status.flags). */
enum fw_flag {
    FW_F_STREAMING = 1u << 0,
    FW_F_SPEED_LOOP = 1u << 1,   /* motor under the speed PI (else open-loop duty) */
    FW_F_FORCE_LOOP = 1u << 2,   /* brake under the force PI */
    FW_F_TIMEOUT = 1u << 3,      /* host silent too long: motor off, brake released */
    FW_F_OVERSPEED = 1u << 4,    /* over-speed cutoff tripped */
    FW_F_EEPROM_DEFAULTS = 1u << 5, /* EEPROM was corrupt at boot: defaults in use */
    FW_F_OVERRUN = 1u << 6,      /* a control step overran its period since the last frame */
    FW_F_TX_DROP = 1u << 7,      /* telemetry frames dropped (TX buffer full) since the last */
    FW_F_SATURATED = 1u << 8     /* a control output is at its limit */
};

/* Reset causes (MCUSR bits, as reported). */
enum fw_reset {
    FW_RESET_POWER_ON = 1u << 0,
    FW_RESET_EXTERNAL = 1u << 1,
    FW_RESET_BROWN_OUT = 1u << 2,
    FW_RESET_WATCHDOG = 1u << 3
};

/* Parameters settable with FW_CMD_SET_PARAM and stored by FW_CMD_SAVE_PARAMS.
 * X(name, id, unit, default, min, max): one list for the firmware's table and
 * the host's names (the host compiles it through cffi). */
#define FW_PARAM_LIST(X)                                                          \
    X(SPEED_KP, 0, "duty/RPM", 0.004f, 0.0f, 1.0f)                                 \
    X(SPEED_KI, 1, "duty/(RPM s)", 0.02f, 0.0f, 10.0f)                             \
    X(SPEED_RAMP, 2, "RPM/s", 200.0f, 1.0f, 1.0e4f)                                \
    X(FORCE_KP, 3, "us/N", 5.0f, 0.0f, 200.0f)                                     \
    X(FORCE_KI, 4, "us/(N s)", 40.0f, 0.0f, 2000.0f)                               \
    X(SERVO_MIN_US, 5, "us", 1000.0f, 500.0f, 2500.0f)                             \
    X(SERVO_MAX_US, 6, "us", 2000.0f, 500.0f, 2500.0f)                             \
    X(FORCE_OFFSET, 7, "ADC counts", 0.0f, -1024.0f, 1024.0f)                      \
    X(FORCE_GAIN, 8, "N/count", 0.05f, 1.0e-5f, 10.0f)                             \
    X(CPR_MOTOR, 9, "counts/rev", 2048.0f, 4.0f, 65535.0f)                         \
    X(CPR_ROTOR, 10, "counts/rev", 2048.0f, 4.0f, 65535.0f)                        \
    X(TIMEOUT_MS, 11, "ms", 500.0f, 20.0f, 60000.0f)                               \
    X(OVERSPEED_RPM, 12, "RPM", 300.0f, 1.0f, 2000.0f)                             \
    X(MAX_FORCE, 13, "N", 30.0f, 0.0f, 200.0f)

#define FW_PARAM_ENUM(name, id, unit, def, lo, hi) FW_P_##name = id,
enum fw_param { FW_PARAM_LIST(FW_PARAM_ENUM) FW_PARAM_COUNT };
#undef FW_PARAM_ENUM

/* ---- payloads ---------------------------------------------------------- */

typedef struct FW_PACKED {
    uint8_t protocol;    /* FW_PROTOCOL_VERSION */
    uint8_t fw_major, fw_minor;
    uint8_t mode;        /* fw_mode */
    uint32_t build_id;   /* first 8 hex digits of the git commit, 0 if unknown */
    uint8_t reset_cause; /* fw_reset bits of the last reset */
    uint8_t n_params;    /* FW_PARAM_COUNT */
} fw_version;

typedef struct FW_PACKED {
    uint8_t on;         /* 0 stop, 1 start */
    uint16_t rate_hz;   /* 1..1000, a divisor of the control rate */
} fw_stream;

typedef struct FW_PACKED {
    uint8_t id;     /* fw_param */
    float value;
} fw_param_value;

typedef struct FW_PACKED {
    uint8_t cmd;    /* id of the rejected command (0 when the header was not trusted) */
    uint8_t error;  /* fw_error */
    uint8_t field;  /* parameter id or payload field index the error is about */
    float lo, hi;   /* allowed range for FW_E_RANGE, else 0 */
} fw_nack;

typedef struct FW_PACKED {
    uint16_t flags;       /* fw_flag */
    uint8_t mode;         /* fw_mode */
    uint8_t reset_cause;  /* fw_reset */
    uint32_t uptime_ms;
    uint32_t steps;       /* control steps since boot */
    uint16_t overruns;    /* control steps that overran */
    uint16_t rx_errors;   /* bad frames / CRC errors received */
    uint16_t tx_dropped;  /* telemetry frames not sent (TX buffer full) */
    uint16_t worst_step_cycles; /* longest control step, CPU cycles */
    float speed_setpoint_rpm;
    float force_setpoint_n;
} fw_status;

/* One control step's measurements. Angles are encoder counts (x4 decoding);
 * speeds come from edge timestamps. */
typedef struct FW_PACKED {
    uint32_t step;        /* control step counter */
    uint32_t t_us;        /* board time of the step, us */
    int32_t count_motor;  /* motor-side encoder, counts */
    int32_t count_rotor;  /* rotor-1 (brake-side) encoder, counts */
    float w_motor;        /* rad/s */
    float w_rotor;        /* rad/s */
    float force;          /* brake normal force, N */
    int16_t duty;         /* applied duty, q15 */
    uint16_t servo_us;    /* applied servo pulse, us */
    uint16_t flags;       /* fw_flag */
} fw_telemetry;

#endif
