/* Host stand-in for <avr/io.h>: the registers the natively built firmware
 * sources name, as plain variables (defined in tests/fuzz/hal.c when used),
 * and the ATmega328P bit numbers they use. */
#ifndef FUZZ_SHIM_AVR_IO_H
#define FUZZ_SHIM_AVR_IO_H
#include <stdint.h>

extern volatile uint8_t MCUSR;  /* reset cause: set by the harness before boot */
extern volatile uint16_t TCNT1; /* Timer1 (timebase.h's inline timestamp; unused here) */
extern volatile uint8_t TIFR1;

#define PORF 0
#define EXTRF 1
#define BORF 2
#define WDRF 3
#define TOV1 0
#endif
