#include "timebase.h"

#include <avr/interrupt.h>
#include <util/atomic.h>

volatile uint32_t g_tick_ms;
volatile uint8_t g_tick_flag;

#if !FW_BUILD_HIL
volatile uint32_t g_t1_base;
volatile uint8_t g_t1_ovf8;

void timebase_servo_init(uint16_t servo_us)
{
    /* Timer1 mode 14 (fast PWM, TOP = ICR1), OC1A non-inverting, clk/8.
     * ICR1 and OCR1A are written before the clock starts (simavr quirk). */
    PORTB &= (uint8_t) ~(1u << PIN_SERVO_BIT);
    DDRB |= (uint8_t)((1u << PIN_SERVO_BIT) | (1u << PIN_LED_BIT));
    TCCR1A = (uint8_t)((1u << COM1A1) | (1u << WGM11));
    TCCR1B = (uint8_t)((1u << WGM13) | (1u << WGM12)); /* mode 14, clock stopped */
    TCNT1 = 0;
    ICR1 = (uint16_t)(SERVO_PERIOD_TICKS - 1u);
    OCR1A = (uint16_t)(servo_us * SERVO_TICKS_PER_US);
    TIFR1 = (uint8_t)(1u << TOV1);
    TIMSK1 = (uint8_t)(1u << TOIE1);
    TCCR1B = (uint8_t)((1u << WGM13) | (1u << WGM12) | (1u << CS11));
}

ISR(TIMER1_OVF_vect)
{
    g_t1_base += SERVO_PERIOD_TICKS;
    g_t1_ovf8++;
}

void servo_write(uint16_t us)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { OCR1A = (uint16_t)(us * SERVO_TICKS_PER_US); }
}

uint32_t ts_now(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = ts_now_isr(); }
    return t;
}
#endif

void timebase_init(void)
{
    /* Timer2 CTC, clk/64, OCR2A = 249: 1 kHz */
    TCCR2A = (uint8_t)(1u << WGM21);
    TCCR2B = 0;
    OCR2A = 249;
    TCNT2 = 0;
    TIFR2 = (uint8_t)(1u << OCF2A);
    TIMSK2 = (uint8_t)(1u << OCIE2A);
    TCCR2B = (uint8_t)(1u << CS22);
}

ISR(TIMER2_COMPA_vect)
{
    g_tick_ms++;
    g_tick_flag = 1;
}

uint32_t ms_now(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = g_tick_ms; }
    return t;
}

uint32_t us_now(void)
{
    uint32_t ms;
    uint8_t c;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        ms = g_tick_ms;
        c = TCNT2;
        if ((TIFR2 & (1u << OCF2A)) && c < 125u) {
            ms++;
        }
    }
    return ms * 1000u + (uint32_t)c * 4u;
}
