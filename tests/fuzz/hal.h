/* Host hardware layer for the natively built rig firmware: the interfaces of
 * uart.c, timebase.c, motor.c, encoder.c and force.c (which are not compiled
 * here), the EEPROM, the watchdog and MCUSR. The harness drives the board
 * (bytes in, time, sensors); the checker sees every byte the firmware reads,
 * every frame it queues, every ADC sample it takes. */
#ifndef FUZZ_HAL_H
#define FUZZ_HAL_H
#include <stdint.h>

#include "encoder.h"

enum {
    HAL_EEPROM_SIZE = 1024, /* ATmega328P */
    HAL_TX_BYTES_PER_MS = 100 /* 1 Mbaud, 8N1 */
};

typedef struct {
    int32_t count;    /* x4 counts, wraps like the firmware's 32-bit count */
    uint32_t t_edge;  /* timestamp of the last edge, 0.5 us ticks */
    int64_t pos_mc;   /* position, 1/1000 count */
    int32_t v;        /* speed, counts/s (set by the harness) */
} hal_encoder;

typedef struct {
    uint32_t ms;             /* board clock (Timer2 ms) */
    hal_encoder enc[ENC_N];
    uint16_t adc;            /* the load cell's ADC reading, 0..1023 */
    int16_t motor_cmd;       /* last duty given to the H-bridge, q15 */
    int16_t motor_applied;   /* what the 8-bit PWM drives, q15 */
    uint16_t servo_us;       /* brake servo pulse now */
    uint8_t wdt_period;      /* 0xFF: watchdog off */
    int16_t eeprom_stuck;    /* EEPROM address whose writes do not take, -1: none */
    uint32_t eeprom_writes;  /* bytes written (eeprom_update_byte calls) */
    uint16_t rx_overflows;   /* bytes lost because the RX ring was full */
} hal_board;

extern hal_board hal;
extern uint8_t hal_eeprom[HAL_EEPROM_SIZE];

/* Power-on at board time start_ms: rings empty, actuators off, sensors at
 * rest; the EEPROM keeps its content. */
void hal_reset(uint32_t start_ms);
/* The UART receive interrupt: one byte in (lost when the ring is full). */
void hal_rx_push(uint8_t c);
/* One ms of board time: the encoders move, the UART sends. */
void hal_tick(void);
/* Timer1 servo output at boot (timebase_servo_init). */
void hal_servo_init(uint16_t us);
/* Free bytes of the TX ring now. */
uint8_t hal_tx_room(void);
#if FUZZ_SELFTEST_BUG == 2
/* After each proto_poll: undoes what the deliberate bug hid. */
void hal_selftest_restore(void);
#endif
#endif
