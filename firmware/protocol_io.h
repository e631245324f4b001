/* Frames on the wire (protocol.h): COBS + CRC-16, command dispatch. */
#ifndef FW_PROTOCOL_IO_H
#define FW_PROTOCOL_IO_H
#include <stdint.h>
#include <string.h>

/* Handles the received bytes; answers each complete frame. */
void proto_poll(uint32_t now_ms);
/* Once a millisecond: forgets a kept reply older than TIMEOUT_MS, so that its
 * 16-bit time stamp never wraps into a false repeat 65.5 s later. */
void proto_tick(uint32_t now_ms);
/* Queues one packet (id, seq, payload, CRC) as a COBS frame with its
 * delimiter straight into the TX ring, in one pass, if `reserve` bytes stay
 * free after it. Returns 1 when queued, 0 when it did not fit (nothing
 * written). Payloads up to FW_MAX_PAYLOAD bytes. */
uint8_t proto_queue(uint8_t id, uint8_t seq, const void *payload, uint8_t n, uint8_t reserve);
/* Replies (wait for TX room): ACK with the command's reply payload, NACK
 * with the field and the allowed range (FW_E_RANGE). */
void proto_ack(uint8_t cmd, uint8_t seq, const void *reply, uint8_t n);
/* ACK of a long reply built whole (its first byte the command id), so that it
 * is not copied on the stack again. */
void proto_ack_whole(uint8_t seq, const void *payload, uint8_t n);
void proto_nack(uint8_t cmd, uint8_t seq, uint8_t err, uint8_t field, float lo, float hi);

/* A little-endian f32 field of a payload. */
static inline float proto_f32(const uint8_t *p)
{
    float v;
    memcpy(&v, p, sizeof v);
    return v;
}

static inline uint8_t proto_in_range(float v, float lo, float hi)
{
    return v >= lo && v <= hi; /* NaN fails */
}
#endif
