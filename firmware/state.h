/* The firmware's shared state: written by the foreground only (ISRs have
 * their own variables in uart.c, encoder.c, timebase.c, hil.c). Rig-only
 * fields are left out of the HIL image (its model state is in hil.c). */
#ifndef FW_STATE_H
#define FW_STATE_H
#include <stdint.h>

#include "config.h"
#if !FW_BUILD_HIL
#include "encoder.h"
#endif

typedef struct {
    uint8_t mode;        /* fw_mode */
    uint8_t reset_cause; /* fw_reset */
    uint16_t flags;      /* latched fw_flag bits: TIMEOUT, OVERSPEED, EEPROM_DEFAULTS */
    uint16_t since_frame; /* OVERRUN, TX_DROP since the last telemetry frame */

    /* commands */
    float speed_sp;     /* RPM */
    float force_sp;     /* N */

    /* streaming */
    uint8_t streaming;
    uint16_t stream_hz;
    uint16_t stream_div; /* steps per frame */
    uint16_t stream_cnt;
    uint8_t tlm_seq;

#if !FW_BUILD_HIL
    int16_t duty_cmd;   /* open-loop duty, q15 */
    uint8_t speed_loop; /* motor under the speed PI */
    uint8_t force_loop; /* brake under the force PI */

    /* measurements and outputs of the last step */
    int32_t count[ENC_N];
    float w[ENC_N]; /* rad/s */
    float force;    /* N */
    uint16_t adc_raw;
    int16_t duty;      /* applied, q15 */
    uint16_t servo_us; /* applied */
    uint8_t saturated;
    uint32_t t_step_us;
#endif

    /* counters */
    uint32_t steps;
    uint16_t overruns;
    uint16_t rx_errors;
    uint16_t repeats;   /* repeated commands answered from the kept reply */
    uint16_t tx_dropped;
    uint16_t worst_step_cycles;
    uint32_t last_cmd_ms;
} fw_state;

extern fw_state g;

/* flags as reported (latched | live | since the last frame) */
uint16_t state_flags(void);
#endif
