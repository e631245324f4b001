#include "motor.h"

#include <avr/io.h>

#include "config.h"
#include "pins.h"

#define FWD_BIT (1u << PIN_MOTOR_FWD_BIT) /* PD6, OC0A */
#define REV_BIT (1u << PIN_MOTOR_REV_BIT) /* PD5, OC0B */
#define EN_BIT (1u << PIN_MOTOR_EN_BIT)   /* PD7 */
#define WGM_FAST ((1u << WGM01) | (1u << WGM00))

void motor_init(void)
{
    PORTD &= (uint8_t) ~(FWD_BIT | REV_BIT | EN_BIT);
    DDRD |= (uint8_t)(FWD_BIT | REV_BIT | EN_BIT);
    TCCR0A = (uint8_t)WGM_FAST; /* outputs disconnected until a duty is set */
    TCCR0B = (uint8_t)(1u << CS00);
    OCR0A = 0; /* after the mode: simavr warns on OCR writes in mode 0 */
    OCR0B = 0;
#ifdef FW_HBRIDGE_BTS7960
    PORTD |= (uint8_t)EN_BIT; /* R_EN + L_EN: both half-bridges enabled */
#endif
}

static int16_t cur_cmd = 1, cur_applied; /* 1: force the first write */

int16_t motor_set(int16_t duty)
{
    uint8_t neg;
    uint16_t mag;
    uint8_t d8;
    if (duty == INT16_MIN) {
        duty = -32767;
    }
    if (duty == cur_cmd) {
        return cur_applied;
    }
    cur_cmd = duty;
    neg = duty < 0;
    mag = (uint16_t)(neg ? -duty : duty);
    d8 = (uint8_t)(((uint32_t)mag * 255u + 16384u) >> 15); /* no division: 32767 -> 255 */
#ifdef FW_HBRIDGE_BTS7960
    /* RPWM = OC0A, LPWM = OC0B; the idle side is held low (a connected
     * output at OCR = 0 would still give a one-cycle spike per period). */
    if (d8 == 0) {
        TCCR0A = (uint8_t)WGM_FAST;
        PORTD &= (uint8_t) ~(FWD_BIT | REV_BIT);
    } else if (!neg) {
        OCR0A = d8;
        OCR0B = 0;
        PORTD &= (uint8_t)~REV_BIT;
        TCCR0A = (uint8_t)(WGM_FAST | (1u << COM0A1));
    } else {
        OCR0B = d8;
        OCR0A = 0;
        PORTD &= (uint8_t)~FWD_BIT;
        TCCR0A = (uint8_t)(WGM_FAST | (1u << COM0B1));
    }
#else /* L298N: ENA = OC0A (PWM), IN1 = PD7, IN2 = PD5 (direction) */
    if (d8 == 0) {
        TCCR0A = (uint8_t)WGM_FAST;
        PORTD &= (uint8_t) ~(FWD_BIT | REV_BIT | EN_BIT);
    } else {
        OCR0A = d8;
        if (!neg) {
            PORTD = (uint8_t)((PORTD & (uint8_t)~REV_BIT) | EN_BIT);
        } else {
            PORTD = (uint8_t)((PORTD & (uint8_t)~EN_BIT) | REV_BIT);
        }
        TCCR0A = (uint8_t)(WGM_FAST | (1u << COM0A1));
    }
#endif
    {
        int16_t applied = (int16_t)(((uint16_t)d8 * 257u) >> 1); /* d8 * 32767 / 255 */
        cur_applied = neg ? (int16_t)-applied : applied;
        return cur_applied;
    }
}
