/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xor out
 * (check value of "123456789": 0x29B1). Table-driven: 512 bytes of flash. */
#ifndef FW_CRC16_H
#define FW_CRC16_H
#include <stdint.h>

#ifdef __AVR__
#include <avr/pgmspace.h>
#define CRC16_TAB(i) pgm_read_word(&crc16_tab[i])
#else
#define PROGMEM
#define CRC16_TAB(i) (crc16_tab[i])
#endif

#define CRC16_INIT 0xFFFFu
extern const uint16_t crc16_tab[256] PROGMEM;

static inline __attribute__((always_inline)) uint16_t crc16_byte(uint16_t crc, uint8_t b)
{
    return (uint16_t)((uint16_t)(crc << 8) ^ CRC16_TAB((uint8_t)((crc >> 8) ^ b)));
}
uint16_t crc16_update(uint16_t crc, const uint8_t *p, uint8_t n);
#endif
