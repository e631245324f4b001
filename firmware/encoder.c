#include "encoder.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "pins.h"
#include "timebase.h"

volatile enc_isr g_enc[ENC_N];
static int32_t count32[ENC_N];
static int16_t count16[ENC_N];

/* index prev<<2 | cur, state = A | B<<1; forward (A leads B): 0,1,3,2,0 */
static const int8_t qdec[16] = {
    0, +1, -1, 0, /* prev 0 */
    -1, 0, 0, +1, /* prev 1 */
    +1, 0, 0, -1, /* prev 2 */
    0, -1, +1, 0  /* prev 3 */
};

#define MOTOR_STATE() ((uint8_t)((PIND >> PIN_ENC_MOTOR_A_BIT) & 3u))
#define ROTOR_STATE() ((uint8_t)((PINC >> PIN_ENC_ROTOR_A_BIT) & 3u))

#if PIN_ENC_MOTOR_B_BIT != PIN_ENC_MOTOR_A_BIT + 1 || PIN_ENC_ROTOR_B_BIT != PIN_ENC_ROTOR_A_BIT + 1
#error "encoder B must be the pin after A"
#endif

void encoder_init(void)
{
    DDRD &= (uint8_t) ~((1u << PIN_ENC_MOTOR_A_BIT) | (1u << PIN_ENC_MOTOR_B_BIT));
    PORTD |= (uint8_t)((1u << PIN_ENC_MOTOR_A_BIT) | (1u << PIN_ENC_MOTOR_B_BIT)); /* pull-ups */
    DDRC &= (uint8_t) ~((1u << PIN_ENC_ROTOR_A_BIT) | (1u << PIN_ENC_ROTOR_B_BIT));
    PORTC |= (uint8_t)((1u << PIN_ENC_ROTOR_A_BIT) | (1u << PIN_ENC_ROTOR_B_BIT));
    g_enc[ENC_MOTOR].prev = MOTOR_STATE();
    g_enc[ENC_ROTOR].prev = ROTOR_STATE();
    EICRA = (uint8_t)((1u << ISC00) | (1u << ISC10)); /* any edge */
    EIFR = (uint8_t)((1u << INTF0) | (1u << INTF1));
    EIMSK = (uint8_t)((1u << INT0) | (1u << INT1));
    PCMSK1 = (uint8_t)((1u << PCINT9) | (1u << PCINT10));
    PCIFR = (uint8_t)(1u << PCIF1);
    PCICR = (uint8_t)(1u << PCIE1);
}

/* Timer1 count and overflow number of now (an overflow pending while the
 * count is already small belongs to now). */
#define STAMP(lo, ov)                                                      \
    do {                                                                   \
        lo = TCNT1;                                                        \
        ov = g_t1_ovf8;                                                    \
        if ((TIFR1 & (1u << TOV1)) && lo < (uint16_t)(SERVO_PERIOD_TICKS / 2u)) { \
            ov++;                                                          \
        }                                                                  \
    } while (0)

static inline __attribute__((always_inline)) void edge(volatile enc_isr *e, uint8_t s,
                                                       uint16_t lo, uint8_t ov)
{
    uint8_t p = e->prev;
    int8_t d;
    if (s == p) {
        return; /* glitch shorter than the ISR: nothing changed */
    }
    e->prev = s;
    d = qdec[(uint8_t)(p << 2) | s];
    if (d == 0) {
        e->errors++;
        return;
    }
    e->count += d;
    e->t_lo = lo;
    e->t_ovf = ov;
}

ISR(INT0_vect)
{
    uint8_t s = MOTOR_STATE();
    uint16_t lo;
    uint8_t ov;
    STAMP(lo, ov);
    edge(&g_enc[ENC_MOTOR], s, lo, ov);
}

ISR(INT1_vect, ISR_ALIASOF(INT0_vect));

ISR(PCINT1_vect)
{
    uint8_t s = ROTOR_STATE();
    uint16_t lo;
    uint8_t ov;
    STAMP(lo, ov);
    edge(&g_enc[ENC_ROTOR], s, lo, ov);
}

void encoder_read(uint8_t i, enc_raw *out)
{
    int16_t c;
    uint16_t lo;
    uint8_t ov, ov_now;
    uint32_t base;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        c = g_enc[i].count;
        lo = g_enc[i].t_lo;
        ov = g_enc[i].t_ovf;
        out->errors = g_enc[i].errors;
        ov_now = g_t1_ovf8;
        base = g_t1_base;
    }
    /* modulo 2^32: the count wraps after 2^31 edges (two days at 12 kHz), and
     * signed overflow would be undefined */
    count32[i] = (int32_t)((uint32_t)count32[i] + (uint32_t)(int32_t)(int16_t)(c - count16[i]));
    count16[i] = c;
    out->count = count32[i];
    /* base of overflow number ov: the current one, an older one, or the
     * next one (an overflow still pending when the edge came) */
    out->t = base - (uint32_t)((int32_t)(int8_t)(uint8_t)(ov_now - ov) * (int32_t)SERVO_PERIOD_TICKS) + lo;
}
