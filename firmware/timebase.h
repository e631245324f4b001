/* Timer2: the 1 kHz tick (rig image: the control step; both images: the ms
 * clock of timeouts and uptime). Timer1 (rig image): brake servo (OC1A, mode
 * 14, clk/8, 20 ms) and the edge timestamp clock (2 MHz, extended by its
 * overflow); the HIL image's Timer1 is the step clock (hil.c). */
#ifndef FW_TIMEBASE_H
#define FW_TIMEBASE_H
#include <stdint.h>

#include <avr/io.h>

#include "config.h"
#include "pins.h"

extern volatile uint32_t g_tick_ms; /* Timer2 ticks (ms) since boot */
extern volatile uint8_t g_tick_flag; /* set by each tick, cleared by the main loop */

/* Timer2. */
void timebase_init(void);
uint32_t ms_now(void);
/* Board time in us: ms ticks * 1000 + Timer2 count * 4. */
uint32_t us_now(void);

#if !FW_BUILD_HIL
extern volatile uint32_t g_t1_base; /* timestamp ticks at the last Timer1 TOP */
extern volatile uint8_t g_t1_ovf8;  /* Timer1 overflows, mod 256 */

/* Timer1: servo pulse servo_us, timestamps. */
void timebase_servo_init(uint16_t servo_us);
/* Servo pulse width, us (clamped by the caller). */
void servo_write(uint16_t us);

/* Timestamp in 0.5 us ticks; interrupts must be off (ISR or atomic block). */
static inline __attribute__((always_inline)) uint32_t ts_now_isr(void)
{
    uint16_t lo = TCNT1;
    uint32_t base = g_t1_base;
    if ((TIFR1 & (1u << TOV1)) && lo < (SERVO_PERIOD_TICKS / 2u)) {
        base += SERVO_PERIOD_TICKS;
    }
    return base + lo;
}
uint32_t ts_now(void);
#endif
#endif
