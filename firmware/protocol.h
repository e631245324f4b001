/* The wire format between the host and the board, defined once.
 *
 * The firmware compiles it; the host reads it through cffi (preprocessed with
 * -DFW_CFFI=1), so frame layouts, ids and error codes are never re-typed.
 *
 * Framing: every packet is COBS-encoded between two 0x00 delimiters, one
 * before it and one after it, so that a frame broken by a lost or damaged
 * byte ends at the next frame's start instead of swallowing it. Empty frames
 * (two delimiters in a row) are idle fill.
 *   frame  = 0x00 | COBS(packet) | 0x00
 *   packet = id (u8) | seq (u8) | payload (0..FW_MAX_PAYLOAD bytes) | crc16 (u16 LE)
 * crc16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
 * final xor) over id, seq and payload. All multi-byte fields little-endian;
 * floats are IEEE-754 binary32.
 *
 * The host initiates everything. Every command packet is answered by exactly
 * one FW_MSG_ACK or FW_MSG_NACK carrying the command's id and seq. Telemetry
 * frames are sent unsolicited once streaming is on; their own seq counts
 * telemetry frames (mod 256) and the step counter inside detects losses.
 *
 * Repeats: a command frame identical to the last valid one (same id, seq and
 * crc16), arriving within TIMEOUT_MS of it with no other valid frame in
 * between, is a retry of a command whose reply was lost: a command that changes
 * state is answered with the same reply again and not acted on twice
 * (fw_status.repeats counts them); read-only commands (PING, VERSION, STATUS,
 * GET_PARAM, HIL_STATE) and unknown ids are simply answered again (an unknown
 * id never counts as the host alive, repeated or not). A host that retries
 * resends the identical frame; a new command takes a new seq.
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
    FW_PROTOCOL_VERSION = 3,
    FW_MAX_PAYLOAD = 96,  /* bytes of payload in one packet */
    FW_MAX_PACKET = 100,  /* id + seq + payload + crc */
    FW_MAX_FRAME = 103,   /* delimiter + COBS-encoded packet + delimiter */
    FW_KBAUD = 1000,      /* UART rate in kbaud (1 Mbaud: 0 % error at 16 MHz with U2X);
                             kbaud keeps the constant inside a 16-bit int */
    FW_RIG_CONTROL_HZ = 1000 /* the rig image's control step rate (Timer2, pins.h): its
                                telemetry rates are the divisors of it */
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
    FW_CMD_SET_PARAM = 0x09,   /* fw_param_value -> ACK fw_param_value applied (the checks of
                                  SET_PARAMS, for one parameter) */
    FW_CMD_SAVE_PARAMS = 0x0A, /* -> ACK (parameters and calibration written to EEPROM) */
    FW_CMD_CAL_TARE = 0x0B,    /* -> ACK f32 new zero offset, ADC counts */
    FW_CMD_CAL_GAIN = 0x0C,    /* f32 known load now on the sensor, N -> ACK f32 gain, N/count */
    FW_CMD_STATUS = 0x0D,      /* -> ACK fw_status */
    FW_CMD_STOP = 0x0E,        /* motor off, brake released, set-points cleared -> ACK */
    /* HIL image only (the rig image answers FW_E_STATE): */
    FW_CMD_HIL_CONFIG = 0x0F,  /* fw_hil_config -> ACK fw_hil_config applied; model at rest, paused */
    FW_CMD_HIL_RUN = 0x10,     /* u32 steps: 0 pause, FW_HIL_RUN_FREE run on, else run that many
                                  then pause -> ACK fw_hil_run */
    FW_CMD_HIL_STATE = 0x11,   /* u8 offset into x -> ACK fw_hil_state (the state now) */
    FW_CMD_SET_PARAMS = 0x12   /* 1..FW_PARAM_COUNT fw_param_value, each id once -> ACK u8 count:
                                  all applied, or none (NACK names the first refused id) */
};

/* Message ids, board -> host. */
enum fw_msg {
    FW_MSG_ACK = 0x80,       /* u8 command id, then the command's reply payload */
    FW_MSG_NACK = 0x81,      /* fw_nack */
    FW_MSG_TELEMETRY = 0x82, /* fw_telemetry (rig image) */
    FW_MSG_HIL_TELEMETRY = 0x83 /* fw_hil_telemetry (HIL image) */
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
    FW_E_UNKNOWN_PARAM = 8,
    FW_E_LIMIT = 9        /* a limit below a running set-point (MAX_FORCE under the force
                             loop's, OVERSPEED_RPM under the speed loop's): lo .. hi is
                             the range allowed now; lower the set-point first */
};

enum fw_mode {
    FW_MODE_IDLE = 0, /* motor off, brake released */
    FW_MODE_RIG = 1,  /* real I/O: duty or speed PI, brake-force PI (rig image) */
    FW_MODE_HIL = 2   /* the board steps a sim_c model against the host (HIL image) */
};

/* Firmware images built from firmware/ (fw_version.image). Both do not fit
 * the 32 KB part together: rig I/O + sim_c measured 31 KB before any HIL code. */
enum fw_image {
    FW_IMAGE_RIG = 1, /* real I/O: H-bridge, brake servo, encoders, load cell */
    FW_IMAGE_HIL = 2  /* HIL: sim_c on its own timer, synthesized sensors */
};

/* HIL models (fw_hil_config.model). Parameters are sim_c's defaults
 * (ss_rig_defaults, ss_ds2_defaults, ss_dsn_defaults), compiled in. */
enum fw_hil_model {
    FW_HIL_RIG = 0, /* the reduced-scale rig: SET_DUTY (motor), SET_FORCE (brake normal force, N) */
    FW_HIL_DS2 = 1, /* 2-DOF drill string: SET_SPEED (surface RPM), SET_FORCE (WOB, N) */
    FW_HIL_DSN = 2  /* N-DOF drill string, n_dof inertias: SET_SPEED, SET_FORCE as DS2 */
};

enum fw_hil_limits {
    FW_HIL_STATE_CHUNK = 16, /* x values in one fw_hil_state reply */
    FW_HIL_TLM_X = 10        /* x values in one fw_hil_telemetry frame */
};
#define FW_HIL_RUN_FREE 0xFFFFFFFFUL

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
    FW_F_SATURATED = 1u << 8,    /* a control output is at its limit */
    FW_F_RX_OVERFLOW = 1u << 9   /* received bytes lost (RX buffer full) since the last frame */
};

/* Reset causes (MCUSR bits, as reported). */
enum fw_reset {
    FW_RESET_POWER_ON = 1u << 0,
    FW_RESET_EXTERNAL = 1u << 1,
    FW_RESET_BROWN_OUT = 1u << 2,
    FW_RESET_WATCHDOG = 1u << 3
};

/* When a parameter may change (FW_PARAM_LIST's last column). */
enum fw_param_when {
    FW_PW_LIVE = 0, /* any time: gains, timeouts, limits (not below a running set-point) */
    FW_PW_IDLE = 1  /* only with the motor and both loops off (HIL: paused), else FW_E_STATE:
                       what the measurements mean (calibration, encoder resolution) and the
                       servo's travel; a change under a running loop would move the rig */
};

/* Parameters settable with FW_CMD_SET_PARAM(S) and stored by FW_CMD_SAVE_PARAMS.
 * X(name, id, unit, default, min, max, when): one list for the firmware's table
 * and the host's names (the host compiles it through cffi). */
#define FW_PARAM_LIST(X)                                                          \
    X(SPEED_KP, 0, "duty/RPM", 0.004f, 0.0f, 1.0f, FW_PW_LIVE)                     \
    X(SPEED_KI, 1, "duty/(RPM s)", 0.02f, 0.0f, 10.0f, FW_PW_LIVE)                 \
    X(SPEED_RAMP, 2, "RPM/s", 200.0f, 1.0f, 1.0e4f, FW_PW_LIVE)                    \
    X(FORCE_KP, 3, "us/N", 10.0f, 0.0f, 200.0f, FW_PW_LIVE)                        \
    X(FORCE_KI, 4, "us/(N s)", 300.0f, 0.0f, 2000.0f, FW_PW_LIVE)                  \
    X(SERVO_MIN_US, 5, "us", 1000.0f, 500.0f, 2500.0f, FW_PW_IDLE)                 \
    X(SERVO_MAX_US, 6, "us", 2000.0f, 500.0f, 2500.0f, FW_PW_IDLE)                 \
    X(FORCE_OFFSET, 7, "ADC counts", 0.0f, -1024.0f, 1024.0f, FW_PW_IDLE)          \
    X(FORCE_GAIN, 8, "N/count", 0.05f, 1.0e-5f, 10.0f, FW_PW_IDLE)                 \
    X(CPR_MOTOR, 9, "counts/rev", 2048.0f, 4.0f, 65535.0f, FW_PW_IDLE)             \
    X(CPR_ROTOR, 10, "counts/rev", 2048.0f, 4.0f, 65535.0f, FW_PW_IDLE)            \
    X(TIMEOUT_MS, 11, "ms", 500.0f, 20.0f, 60000.0f, FW_PW_LIVE)                   \
    X(OVERSPEED_RPM, 12, "RPM", 300.0f, 1.0f, 2000.0f, FW_PW_LIVE)                 \
    X(MAX_FORCE, 13, "N", 30.0f, 0.0f, 200.0f, FW_PW_LIVE)

#define FW_PARAM_ENUM(name, id, unit, def, lo, hi, when) FW_P_##name = id,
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
    uint8_t image;       /* fw_image */
} fw_version;

typedef struct FW_PACKED {
    uint8_t on;         /* 0 stop, 1 start */
    uint16_t rate_hz;   /* 1..1000 and at most the step rate, which it must divide
                           (rig image: 1 kHz control step; HIL image: fw_hil_config.rate_hz) */
} fw_stream;

typedef struct FW_PACKED {
    uint8_t id;     /* fw_param */
    float value;
} fw_param_value;

typedef struct FW_PACKED {
    uint8_t cmd;    /* id of the rejected command (0 when the header was not trusted) */
    uint8_t error;  /* fw_error */
    uint8_t field;  /* parameter id or payload field index the error is about */
    float lo, hi;   /* what is allowed: the range (FW_E_RANGE, FW_E_LIMIT), the payload
                       lengths (FW_E_BAD_LENGTH), the parameter ids (FW_E_UNKNOWN_PARAM);
                       else 0 */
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
    uint16_t rx_overflows; /* received bytes lost because the RX buffer was full (wraps) */
    uint16_t repeats;      /* repeated commands answered without acting again (wraps) */
} fw_status;

/* ---- HIL image ---------------------------------------------------------
 * The board steps one sim_c model (float, symplectic Euler, stick switch,
 * h = 1.0f / rate_hz) on Timer1 while it runs. Inputs from SET_DUTY, SET_SPEED,
 * SET_FORCE (and STOP, or the host-silence timeout, which zero them) take
 * effect at the next step boundary; every frame says from which step the
 * inputs it reports apply, so the host can replay exactly what the board did.
 * Steps are never skipped: a tick that comes while a step still runs is an
 * overrun (counted in fw_status.overruns, flagged FW_F_OVERRUN) and the model
 * falls behind the board clock. */
typedef struct FW_PACKED {
    uint8_t model;    /* fw_hil_model */
    uint8_t n_dof;    /* inertias of FW_HIL_DSN, 2..the build's largest (NACK gives it);
                         ignored (reported as the model's n) for the others */
    uint16_t rate_hz; /* step rate: 2000000 / rate_hz must be an integer (Timer1 at 2 MHz) */
} fw_hil_config;

typedef struct FW_PACKED {
    uint32_t step;    /* model steps taken so far */
    uint32_t target;  /* step at which it pauses, FW_HIL_RUN_FREE when running on */
} fw_hil_run;

typedef struct FW_PACKED {
    uint32_t step;     /* model steps taken: the state below is after this many */
    uint8_t model;     /* fw_hil_model */
    uint8_t n;         /* inertias */
    uint8_t nx;        /* state values (2 n + 4, ss_model.h) */
    uint8_t x_off;     /* first value below: x[x_off] */
    uint8_t x_count;   /* values filled below (0..FW_HIL_STATE_CHUNK) */
    int8_t slip_dir;   /* ss_model.slip_dir */
    uint8_t stuck;     /* ss_model.stuck */
    uint8_t running;   /* 1 while stepping */
    int32_t turns;     /* ss_model.turns */
    float u;           /* drive input in use: duty -1..1 (rig) or rad/s (strings) */
    float normal;      /* normal force / WOB in use, N */
    float x[FW_HIL_STATE_CHUNK];
} fw_hil_state;

/* One HIL step's synthesized sensors and part of the model state. */
typedef struct FW_PACKED {
    uint32_t step;        /* model steps taken (the state is after this many) */
    uint32_t t_us;        /* board clock when the step began, us (Timer2 ms + count) */
    int32_t count_top;    /* encoder on inertia 0 (rig: motor; strings: top), CPR_MOTOR counts,
                             ss_model_encoder_count */
    int32_t count_bit;    /* encoder on the last inertia (rig: rotor 1; strings: bit), CPR_ROTOR */
    float force;          /* load-cell reading of the normal force, N: quantised to whole ADC
                             counts through FORCE_GAIN (offset 0) */
    float u;              /* drive input in use (fw_hil_state.u) */
    float normal;         /* normal force / WOB in use, N */
    uint32_t input_step;  /* u and normal apply from the step after this many steps */
    uint16_t step_cycles; /* CPU cycles of this step (8-cycle resolution) */
    uint16_t flags;       /* fw_flag */
    int8_t slip_dir;
    uint8_t stuck;
    uint8_t x_off;        /* x[x_off .. x_off + x_count - 1] follow; x_off advances each frame */
    uint8_t x_count;      /* when nx > FW_HIL_TLM_X, so that consecutive frames cover all of x */
    float x[FW_HIL_TLM_X];
} fw_hil_telemetry;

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
