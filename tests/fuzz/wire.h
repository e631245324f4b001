/* The wire format, written from protocol.h's description independently of
 * firmware/cobs.c and crc16.c: COBS, CRC-16/CCITT-FALSE, whole frames. */
#ifndef FUZZ_WIRE_H
#define FUZZ_WIRE_H
#include <stddef.h>
#include <stdint.h>

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, MSB first, no xor out). */
uint16_t wire_crc16(const uint8_t *p, size_t n);
/* COBS of n bytes into dst (room for n + n / 254 + 1); returns its length. */
size_t wire_cobs_encode(const uint8_t *src, size_t n, uint8_t *dst);
/* Decodes n COBS bytes (no delimiters) into dst of size cap: the length, or
 * -1 when malformed (a zero byte, a block running past the end) or too long. */
int wire_cobs_decode(const uint8_t *src, size_t n, uint8_t *dst, size_t cap);
/* A whole frame: 0x00, COBS(id, seq, payload, crc16 LE), 0x00; returns its
 * length (at most n + 8 for n <= 250). */
size_t wire_frame(uint8_t id, uint8_t seq, const uint8_t *payload, size_t n, uint8_t *out);
#endif
