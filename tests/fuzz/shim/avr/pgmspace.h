/* Host stand-in for <avr/pgmspace.h>: one address space, flash reads are
 * plain reads. */
#ifndef FUZZ_SHIM_AVR_PGMSPACE_H
#define FUZZ_SHIM_AVR_PGMSPACE_H
#include <stdint.h>
#include <string.h>

#define PROGMEM
#define memcpy_P memcpy
#define pgm_read_byte(addr) (*(const uint8_t *)(addr))
#define pgm_read_word(addr) (*(const uint16_t *)(addr))
#endif
