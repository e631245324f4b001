/* Frames on the wire (protocol.h): COBS + CRC-16, command dispatch. */
#ifndef FW_PROTOCOL_IO_H
#define FW_PROTOCOL_IO_H
#include <stdint.h>

/* Handles the received bytes; answers each complete frame. */
void proto_poll(uint32_t now_ms);
/* Queues one packet (id, seq, payload, CRC) as a COBS frame with its
 * delimiter straight into the TX ring, in one pass, if `reserve` bytes stay
 * free after it. Returns 1 when queued, 0 when it did not fit (nothing
 * written). Payloads up to FW_MAX_PAYLOAD bytes. */
uint8_t proto_queue(uint8_t id, uint8_t seq, const void *payload, uint8_t n, uint8_t reserve);
#endif
