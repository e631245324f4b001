/* libFuzzer's custom mutator and cross-over for the record format of
 * records.h: besides libFuzzer's byte mutations, whole records are inserted
 * (new ones, or copies), deleted, moved, mutated one at a time, and spliced
 * from another input at record boundaries, so that command sequences change
 * without breaking the records after them. */
#include <stdint.h>
#include <string.h>

#include "harness.h"

size_t LLVMFuzzerMutate(uint8_t *data, size_t size, size_t max_size);
size_t LLVMFuzzerCustomMutator(uint8_t *data, size_t size, size_t max_size, unsigned int seed);
size_t LLVMFuzzerCustomCrossOver(const uint8_t *d1, size_t s1, const uint8_t *d2, size_t s2,
                                 uint8_t *out, size_t max_out, unsigned int seed);

#define MAX_RECORDS 4096
#define NEW_RECORD_MAX 24 /* bytes tried for a new record */

static uint32_t rng;

static uint32_t rnd(uint32_t n)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return n ? rng % n : 0;
}

/* Record starts: at[0] is the end of the header, at[k] the end of the input. */
static size_t split(const uint8_t *d, size_t n, size_t *at)
{
    size_t k = 0, p = fuzz_header_len(d, n);
    at[k] = p;
    while (p < n && k < MAX_RECORDS - 1) {
        p += fuzz_record_len(d + p, n - p);
        at[++k] = p;
    }
    return k;
}

/* Replaces d[from, to) with the n bytes of b (a copy: b may lie in d);
 * returns the new size, or 0 when it does not fit. */
static size_t splice(uint8_t *d, size_t size, size_t max, size_t from, size_t to,
                     const uint8_t *b, size_t n)
{
    uint8_t tmp[NEW_RECORD_MAX * 64];
    if (size - (to - from) + n > max || n > sizeof tmp) {
        return 0;
    }
    if (n) {
        memcpy(tmp, b, n);
    }
    memmove(d + from + n, d + to, size - to);
    if (n) {
        memcpy(d + from, tmp, n);
    }
    return size - (to - from) + n;
}

size_t LLVMFuzzerCustomMutator(uint8_t *data, size_t size, size_t max_size, unsigned int seed)
{
    static size_t at[MAX_RECORDS];
    uint8_t rec[NEW_RECORD_MAX * 64];
    size_t k, i, j, n, out = 0;
    rng = seed | 1u;
    k = split(data, size, at);
    i = rnd((uint32_t)k);
    j = rnd((uint32_t)k + 1);
    switch (k ? rnd(8) : 7) {
    case 0: /* delete record i */
        out = splice(data, size, max_size, at[i], at[i + 1], NULL, 0);
        break;
    case 1: /* copy record i before record j */
        n = at[i + 1] - at[i];
        if (n <= sizeof rec) {
            memcpy(rec, data + at[i], n);
            out = splice(data, size, max_size, at[j], at[j], rec, n);
        }
        break;
    case 2: /* byte mutations inside record i only */
        n = at[i + 1] - at[i];
        if (n + 8 <= sizeof rec) {
            memcpy(rec, data + at[i], n);
            n = LLVMFuzzerMutate(rec, n, n + 8);
            out = splice(data, size, max_size, at[i], at[i + 1], rec, n);
        }
        break;
    case 3: case 4: { /* a new record before record j: random bytes that read as one record */
        int tries;
        for (tries = 0; tries < 4 && !out; tries++) {
            for (n = 0; n < NEW_RECORD_MAX; n++) {
                rec[n] = (uint8_t)rnd(256);
            }
            n = fuzz_record_len(rec, NEW_RECORD_MAX);
            if (n < NEW_RECORD_MAX) {
                out = splice(data, size, max_size, at[j], at[j], rec, n);
            }
        }
        break;
    }
    default: /* libFuzzer's own mutations */
        break;
    }
    return out ? out : LLVMFuzzerMutate(data, size, max_size);
}

/* the header and records of d1 up to one of its records, then a run of
 * records of d2 (as many as fit), then the rest of d1 */
size_t LLVMFuzzerCustomCrossOver(const uint8_t *d1, size_t s1, const uint8_t *d2, size_t s2,
                                 uint8_t *out, size_t max_out, unsigned int seed)
{
    static size_t a1[MAX_RECORDS], a2[MAX_RECORDS];
    size_t k1 = split(d1, s1, a1), k2 = split(d2, s2, a2), cut, j, e;
    rng = seed | 1u;
    if (s1 > max_out) {
        s1 = max_out;
    }
    cut = a1[rnd((uint32_t)k1 + 1)];
    cut = cut < s1 ? cut : s1;
    j = rnd((uint32_t)k2 + 1);
    e = j + rnd((uint32_t)(k2 - j) + 1);
    while (e > j && s1 + (a2[e] - a2[j]) > max_out) {
        e--;
    }
    memcpy(out, d1, cut);
    memcpy(out + cut, d2 + a2[j], a2[e] - a2[j]);
    memcpy(out + cut + (a2[e] - a2[j]), d1 + cut, s1 - cut);
    return s1 + (a2[e] - a2[j]);
}
