/* Internal: range check used by the validators. Not part of the API. */
#ifndef SS_CHECK_H
#define SS_CHECK_H

#include <stddef.h>
#include <string.h>
#include "ss_error.h"

/* Range tables live in flash on the AVR (the 2 KB of RAM cannot hold them). */
#ifdef __AVR__
#include <avr/pgmspace.h>
#define SS_ROM PROGMEM
#define SS_ROM_READ(dst, src, n) memcpy_P((dst), (src), (n))
#else
#define SS_ROM
#define SS_ROM_READ(dst, src, n) memcpy((dst), (src), (n))
#endif

/* One ss_real member of a parameter struct and its allowed range. A table of
 * these replaces a chain of SS_CHECKs: about a third of the AVR code. */
typedef struct {
    uint16_t offset; /* offsetof the member */
    uint8_t field;   /* ss_field */
    uint8_t code;    /* ss_err */
    ss_real lo, hi;
} ss_range;

#define SS_RANGE(type, member, lo, hi, code, field) \
    { offsetof(type, member), (field), (code), (ss_real)(lo), (ss_real)(hi) }

/* Check every entry of tab (n entries, in SS_ROM) against obj, in order. */
int ss_check_ranges(const void *obj, const ss_range *tab, uint8_t n, ss_fault *fault);

/* SS_OK when lo <= v <= hi, else fills fault (if not NULL) and returns code. */
int ss_check_range(ss_fault *fault, ss_real v, ss_real lo, ss_real hi, int code, int field,
                   int index);

/* Return from the enclosing function on the first failing check. */
#define SS_CHECK(fault, v, lo, hi, code, field, index)                                  \
    do {                                                                                \
        int ss_rc_ = ss_check_range((fault), (v), (lo), (hi), (code), (field), (index)); \
        if (ss_rc_ != SS_OK)                                                            \
            return ss_rc_;                                                              \
    } while (0)

#endif
