/* Host stand-in for <avr/wdt.h>: the watchdog is a state in tests/fuzz/hal.c. */
#ifndef FUZZ_SHIM_AVR_WDT_H
#define FUZZ_SHIM_AVR_WDT_H
#include <stdint.h>

#define WDTO_120MS 3 /* avr-libc's value */

void wdt_enable(uint8_t period);
void wdt_disable(void);
/* Called by the firmware's waiting loops: time passes (hal.c). */
void wdt_reset(void);
#endif
