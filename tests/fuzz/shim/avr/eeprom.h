/* Host stand-in for <avr/eeprom.h>: the EEPROM is a RAM array in
 * tests/fuzz/hal.c; addresses are offsets into it (checked there). */
#ifndef FUZZ_SHIM_AVR_EEPROM_H
#define FUZZ_SHIM_AVR_EEPROM_H
#include <stddef.h>
#include <stdint.h>

void eeprom_read_block(void *dst, const void *src, size_t n);
void eeprom_update_byte(uint8_t *addr, uint8_t value);
#define eeprom_busy_wait() ((void)0) /* writes complete at once */
#endif
