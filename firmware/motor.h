/* Motor H-bridge on Timer0 fast PWM, clk/1: 62.5 kHz, 8 bit (pins.h). */
#ifndef FW_MOTOR_H
#define FW_MOTOR_H
#include <stdint.h>
void motor_init(void);
/* q15 duty, -32767..32767; returns the duty applied (quantised to 1/255). */
int16_t motor_set(int16_t duty_q15);
#endif
