/* Load-cell amplifier on A0 (ADC0, AVcc reference), one conversion per
 * control step (ADC clock 125 kHz: 104 us), started by the step, read by the
 * next one: no ADC interrupt. */
#ifndef FW_FORCE_H
#define FW_FORCE_H
#include <stdint.h>
void force_init(void);
/* Latest conversion (0..1023) and start the next one. */
uint16_t force_sample(void);
#endif
