/* Consistent Overhead Byte Stuffing (no 0x00 in the output). */
#ifndef FW_COBS_H
#define FW_COBS_H
#include <stdint.h>

/* Encodes n bytes of src into dst (room for n + n/254 + 1 bytes); returns the
 * encoded length, without the 0x00 delimiter. */
uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst);
/* Decodes n bytes (no delimiter) into dst of size cap; returns the decoded
 * length, or -1 on a malformed input or overflow. dst may be src: every
 * output byte is written behind the input byte it comes from. */
int16_t cobs_decode(const uint8_t *src, uint8_t n, uint8_t *dst, uint8_t cap);
#endif
