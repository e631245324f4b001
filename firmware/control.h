/* The 1 kHz control step (foreground, float): encoder speeds from edge
 * timestamps, force from the ADC, speed PI or open-loop duty, brake-force
 * PI, safety checks, outputs. */
#ifndef FW_CONTROL_H
#define FW_CONTROL_H
#include <stdint.h>

void control_init(void);
void control_step(uint32_t now_ms);
/* All actuators off: motor duty 0, brake released, loops off, set-points 0. */
void control_all_off(void);
/* Bumpless switch to the speed PI / force PI. */
void control_start_speed(float rpm);
void control_start_force(float n);
/* Mean of the last 16 ADC samples, counts. */
float control_adc_mean(void);
/* Servo pulse of the released brake. */
uint16_t control_release_us(void);
#endif
