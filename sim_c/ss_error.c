/* Range checks shared by every validator. */
#include "ss_error.h"
#include "ss_check.h"

int ss_check_range(ss_fault *fault, ss_real v, ss_real lo, ss_real hi, int code, int field,
                   int index)
{
    /* Written so that NaN fails too: every comparison with NaN is false. */
    if (v >= lo && v <= hi)
        return SS_OK;
    if (fault) {
        fault->code = (int16_t)code;
        fault->field = (uint8_t)field;
        fault->index = (uint8_t)index;
        fault->lo = lo;
        fault->hi = hi;
    }
    return code;
}

int ss_check_ranges(const void *obj, const ss_range *tab, uint8_t n, ss_fault *fault)
{
    uint8_t i;
    for (i = 0; i < n; i++) {
        ss_range r;
        ss_real v;
        SS_ROM_READ(&r, &tab[i], sizeof r);
        memcpy(&v, (const char *)obj + r.offset, sizeof v);
        if (ss_check_range(fault, v, r.lo, r.hi, r.code, r.field, 0) != SS_OK)
            return r.code;
    }
    return SS_OK;
}
