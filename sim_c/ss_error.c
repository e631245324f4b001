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
