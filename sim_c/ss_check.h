/* Internal: range check used by the validators. Not part of the API. */
#ifndef SS_CHECK_H
#define SS_CHECK_H

#include "ss_error.h"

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
