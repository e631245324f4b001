#include "wire.h"

#include <string.h>

/* the CRC of each byte value, from the bitwise definition on first use */
static uint16_t crc_of_byte(uint8_t b)
{
    uint16_t crc = (uint16_t)(b << 8);
    int bit;
    for (bit = 0; bit < 8; bit++) {
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

uint16_t wire_crc16(const uint8_t *p, size_t n)
{
    static uint16_t tab[256];
    static int have_tab;
    uint16_t crc = 0xFFFFu;
    if (!have_tab) {
        int i;
        for (i = 0; i < 256; i++) {
            tab[i] = crc_of_byte((uint8_t)i);
        }
        have_tab = 1;
    }
    while (n--) {
        crc = (uint16_t)((crc << 8) ^ tab[(uint8_t)((crc >> 8) ^ *p++)]);
    }
    return crc;
}

/* Each block: a code byte k, then k - 1 non-zero bytes; k < 0xFF stands for
 * a zero after them (but not after the last block). */
size_t wire_cobs_encode(const uint8_t *src, size_t n, uint8_t *dst)
{
    size_t out = 1, code_at = 0, i;
    uint8_t k = 1;
    for (i = 0; i < n; i++) {
        if (src[i] != 0) {
            dst[out++] = src[i];
            k++;
        }
        if (src[i] == 0 || k == 0xFF) {
            dst[code_at] = k;
            code_at = out++;
            k = 1;
        }
    }
    dst[code_at] = k;
    return out;
}

int wire_cobs_decode(const uint8_t *src, size_t n, uint8_t *dst, size_t cap)
{
    size_t in = 0, out = 0;
    while (in < n) {
        uint8_t k = src[in++];
        if (k == 0 || in + (size_t)(k - 1) > n) {
            return -1;
        }
        if (out + (size_t)(k - 1) > cap) {
            return -1;
        }
        memcpy(dst + out, src + in, (size_t)(k - 1));
        if (memchr(src + in, 0, (size_t)(k - 1)) != NULL) {
            return -1;
        }
        in += (size_t)(k - 1);
        out += (size_t)(k - 1);
        if (k != 0xFF && in < n) {
            if (out >= cap) {
                return -1;
            }
            dst[out++] = 0;
        }
    }
    return (int)out;
}

size_t wire_frame(uint8_t id, uint8_t seq, const uint8_t *payload, size_t n, uint8_t *out)
{
    uint8_t pkt[256];
    uint16_t crc;
    size_t len;
    pkt[0] = id;
    pkt[1] = seq;
    if (n) {
        memcpy(pkt + 2, payload, n);
    }
    crc = wire_crc16(pkt, n + 2);
    pkt[n + 2] = (uint8_t)crc;
    pkt[n + 3] = (uint8_t)(crc >> 8);
    out[0] = 0;
    len = wire_cobs_encode(pkt, n + 4, out + 1);
    out[len + 1] = 0;
    return len + 2;
}
