/*
 * unity_lite: a small unit-test assertion library with Unity's API names.
 *
 * Written for this project. Test sources use only names that ThrowTheSwitch
 * Unity also defines, so they compile unchanged against the real Unity
 * (`test_framework = unity` in platformio.ini, where its registry is reachable).
 *
 * Output, one line per test (Unity's format):
 *     <file>:<line>:<test>:PASS
 *     <file>:<line>:<test>:FAIL: <message>
 *     <file>:<line>:<test>:IGNORE[: <message>]
 * and last a summary line:
 *     N passed, N failed            (", N skipped" follows when tests were ignored)
 * <file> is the file that called UNITY_BEGIN(); <line> is the RUN_TEST line for
 * PASS and the failing assertion's line for FAIL.
 *
 * A failing assertion stops the current test (setjmp/longjmp) and the test's
 * tearDown() still runs. Integers are compared as 64-bit on the host and 32-bit
 * on AVR; FLOAT macros compare in float, DOUBLE macros in double (which is
 * 32-bit on AVR). Floats print without printf float support.
 *
 * Host: output on stdout, main returns UNITY_END() (= number of failed tests).
 * AVR: output on UART0 (polled, TX only, 8N1, U2X) at UNITY_LITE_BAUD (default
 * 115200), initialised by UNITY_BEGIN(); UNITY_END() flushes the UART, then
 * disables interrupts and sleeps, which stops a simulator (simavr) cleanly.
 */
#ifndef UNITY_LITE_H
#define UNITY_LITE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define UNITY_LITE 1

/* ---- integer types used for comparisons and printing -------------------- */
#if defined(__AVR__)
typedef int32_t ul_sint_t;
typedef uint32_t ul_uint_t;
#include <avr/pgmspace.h>
/* Literal strings of the library (test names, file name) live in flash. */
#define UL_PSTR(s) PSTR(s)
#else
typedef int64_t ul_sint_t;
typedef uint64_t ul_uint_t;
#define UL_PSTR(s) (s)
#endif

typedef void (*UnityTestFunction)(void);

/* Defined by each test file; weak empty defaults exist in unity.c. */
void setUp(void);
void tearDown(void);

/* ---- runner --------------------------------------------------------------- */
void ul_begin(const char *file_p);
int ul_end(void);
void ul_run_test(UnityTestFunction fn, const char *name_p, int line);

#define UNITY_BEGIN() ul_begin(UL_PSTR(__FILE__))
#define UNITY_END() ul_end()
#define RUN_TEST(fn) ul_run_test(fn, UL_PSTR(#fn), __LINE__)

/* ---- internals called by the macros ------------------------------------- */
/* kind of comparison for ul_assert_int/ul_assert_uint */
enum {
    UL_EQ = 0, /* actual == expected */
    UL_NE,     /* actual != expected */
    UL_LT,     /* actual <  threshold */
    UL_GT,     /* actual >  threshold */
    UL_LE,     /* actual <= threshold */
    UL_GE      /* actual >= threshold */
};
enum { UL_DEC = 0, UL_HEX8 = 2, UL_HEX16 = 4, UL_HEX32 = 8 };

void ul_fail(int line, const char *msg);             /* does not return */
void ul_ignore(int line, const char *msg);          /* does not return */
void ul_pass(void);                                  /* does not return */
void ul_message(int line, const char *msg);
void ul_assert_true(int cond, int want, int line, const char *msg);
void ul_assert_int(ul_sint_t ref, ul_sint_t act, int op, int line, const char *msg);
void ul_assert_uint(ul_uint_t ref, ul_uint_t act, int op, int fmt, int line,
                    const char *msg);
void ul_assert_int_within(ul_uint_t delta, ul_sint_t exp, ul_sint_t act, int line,
                          const char *msg);
void ul_assert_uint_within(ul_uint_t delta, ul_uint_t exp, ul_uint_t act, int line,
                           const char *msg);
void ul_assert_float_within(float delta, float exp, float act, int line, const char *msg);
void ul_assert_double_within(double delta, double exp, double act, int line,
                             const char *msg);
void ul_assert_float_cmp(float ref, float act, int op, int line, const char *msg);
void ul_assert_double_cmp(double ref, double act, int op, int line, const char *msg);
/* what: 0 nan, 1 not nan, 2 +inf, 3 -inf, 4 finite */
void ul_assert_float_is(double act, int what, int line, const char *msg);
void ul_assert_ptr(const void *ref, const void *act, int op, int line, const char *msg);
void ul_assert_null(const void *act, int want_null, int line, const char *msg);
void ul_assert_string(const char *exp, const char *act, int line, const char *msg);
void ul_assert_memory(const void *exp, const void *act, size_t len, int line,
                      const char *msg);

/* Relative tolerance of EQUAL_FLOAT / EQUAL_DOUBLE (Unity's defaults). */
#ifndef UNITY_FLOAT_PRECISION
#define UNITY_FLOAT_PRECISION (0.00001f)
#endif
#ifndef UNITY_DOUBLE_PRECISION
#define UNITY_DOUBLE_PRECISION (1e-12)
#endif

/* ---- control -------------------------------------------------------------- */
#define TEST_FAIL_MESSAGE(message) ul_fail(__LINE__, (message))
#define TEST_FAIL() ul_fail(__LINE__, NULL)
#define TEST_IGNORE_MESSAGE(message) ul_ignore(__LINE__, (message))
#define TEST_IGNORE() ul_ignore(__LINE__, NULL)
#define TEST_PASS() ul_pass()
#define TEST_PASS_MESSAGE(message) (ul_message(__LINE__, (message)), ul_pass())
#define TEST_MESSAGE(message) ul_message(__LINE__, (message))

/* ---- booleans -------------------------------------------------------------- */
#define TEST_ASSERT_MESSAGE(condition, message) \
    ul_assert_true((condition) ? 1 : 0, 1, __LINE__, (message))
#define TEST_ASSERT(condition) TEST_ASSERT_MESSAGE(condition, NULL)
#define TEST_ASSERT_TRUE_MESSAGE(condition, message) TEST_ASSERT_MESSAGE(condition, message)
#define TEST_ASSERT_TRUE(condition) TEST_ASSERT_MESSAGE(condition, NULL)
#define TEST_ASSERT_UNLESS_MESSAGE(condition, message) \
    ul_assert_true((condition) ? 1 : 0, 0, __LINE__, (message))
#define TEST_ASSERT_UNLESS(condition) TEST_ASSERT_UNLESS_MESSAGE(condition, NULL)
#define TEST_ASSERT_FALSE_MESSAGE(condition, message) TEST_ASSERT_UNLESS_MESSAGE(condition, message)
#define TEST_ASSERT_FALSE(condition) TEST_ASSERT_UNLESS_MESSAGE(condition, NULL)

/* ---- pointers -------------------------------------------------------------- */
#define TEST_ASSERT_NULL_MESSAGE(pointer, message) \
    ul_assert_null((const void *)(pointer), 1, __LINE__, (message))
#define TEST_ASSERT_NULL(pointer) TEST_ASSERT_NULL_MESSAGE(pointer, NULL)
#define TEST_ASSERT_NOT_NULL_MESSAGE(pointer, message) \
    ul_assert_null((const void *)(pointer), 0, __LINE__, (message))
#define TEST_ASSERT_NOT_NULL(pointer) TEST_ASSERT_NOT_NULL_MESSAGE(pointer, NULL)
#define TEST_ASSERT_EQUAL_PTR_MESSAGE(expected, actual, message) \
    ul_assert_ptr((const void *)(expected), (const void *)(actual), UL_EQ, __LINE__, (message))
#define TEST_ASSERT_EQUAL_PTR(expected, actual) TEST_ASSERT_EQUAL_PTR_MESSAGE(expected, actual, NULL)

/* ---- integers: equality ---------------------------------------------------- */
#define UL_EQ_S(e, a, m) ul_assert_int((ul_sint_t)(e), (ul_sint_t)(a), UL_EQ, __LINE__, (m))
#define UL_EQ_U(e, a, f, m) ul_assert_uint((ul_uint_t)(e), (ul_uint_t)(a), UL_EQ, (f), __LINE__, (m))

#define TEST_ASSERT_EQUAL_INT_MESSAGE(e, a, m) UL_EQ_S(e, a, m)
#define TEST_ASSERT_EQUAL_INT8_MESSAGE(e, a, m) UL_EQ_S((int8_t)(e), (int8_t)(a), m)
#define TEST_ASSERT_EQUAL_INT16_MESSAGE(e, a, m) UL_EQ_S((int16_t)(e), (int16_t)(a), m)
#define TEST_ASSERT_EQUAL_INT32_MESSAGE(e, a, m) UL_EQ_S((int32_t)(e), (int32_t)(a), m)
#define TEST_ASSERT_EQUAL_UINT_MESSAGE(e, a, m) UL_EQ_U((unsigned int)(e), (unsigned int)(a), UL_DEC, m)
#define TEST_ASSERT_EQUAL_UINT8_MESSAGE(e, a, m) UL_EQ_U((uint8_t)(e), (uint8_t)(a), UL_DEC, m)
#define TEST_ASSERT_EQUAL_UINT16_MESSAGE(e, a, m) UL_EQ_U((uint16_t)(e), (uint16_t)(a), UL_DEC, m)
#define TEST_ASSERT_EQUAL_UINT32_MESSAGE(e, a, m) UL_EQ_U((uint32_t)(e), (uint32_t)(a), UL_DEC, m)
#define TEST_ASSERT_EQUAL_size_t_MESSAGE(e, a, m) UL_EQ_U((size_t)(e), (size_t)(a), UL_DEC, m)
#define TEST_ASSERT_EQUAL_HEX8_MESSAGE(e, a, m) UL_EQ_U((uint8_t)(e), (uint8_t)(a), UL_HEX8, m)
#define TEST_ASSERT_EQUAL_HEX16_MESSAGE(e, a, m) UL_EQ_U((uint16_t)(e), (uint16_t)(a), UL_HEX16, m)
#define TEST_ASSERT_EQUAL_HEX32_MESSAGE(e, a, m) UL_EQ_U((uint32_t)(e), (uint32_t)(a), UL_HEX32, m)
#define TEST_ASSERT_EQUAL_MESSAGE(e, a, m) UL_EQ_S(e, a, m)

#define TEST_ASSERT_EQUAL_INT(e, a) TEST_ASSERT_EQUAL_INT_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_INT8(e, a) TEST_ASSERT_EQUAL_INT8_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_INT16(e, a) TEST_ASSERT_EQUAL_INT16_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_INT32(e, a) TEST_ASSERT_EQUAL_INT32_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_UINT(e, a) TEST_ASSERT_EQUAL_UINT_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_UINT8(e, a) TEST_ASSERT_EQUAL_UINT8_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_UINT16(e, a) TEST_ASSERT_EQUAL_UINT16_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_UINT32(e, a) TEST_ASSERT_EQUAL_UINT32_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_size_t(e, a) TEST_ASSERT_EQUAL_size_t_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_HEX8(e, a) TEST_ASSERT_EQUAL_HEX8_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_HEX16(e, a) TEST_ASSERT_EQUAL_HEX16_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL_HEX32(e, a) TEST_ASSERT_EQUAL_HEX32_MESSAGE(e, a, NULL)
#define TEST_ASSERT_EQUAL(e, a) TEST_ASSERT_EQUAL_MESSAGE(e, a, NULL)

#define TEST_ASSERT_NOT_EQUAL_MESSAGE(e, a, m) \
    ul_assert_int((ul_sint_t)(e), (ul_sint_t)(a), UL_NE, __LINE__, (m))
#define TEST_ASSERT_NOT_EQUAL(e, a) TEST_ASSERT_NOT_EQUAL_MESSAGE(e, a, NULL)
#define TEST_ASSERT_NOT_EQUAL_INT_MESSAGE(e, a, m) TEST_ASSERT_NOT_EQUAL_MESSAGE(e, a, m)
#define TEST_ASSERT_NOT_EQUAL_INT(e, a) TEST_ASSERT_NOT_EQUAL_MESSAGE(e, a, NULL)

/* ---- integers: within a delta ------------------------------------------------ */
#define TEST_ASSERT_INT_WITHIN_MESSAGE(d, e, a, m) \
    ul_assert_int_within((ul_uint_t)(d), (ul_sint_t)(e), (ul_sint_t)(a), __LINE__, (m))
#define TEST_ASSERT_INT_WITHIN(d, e, a) TEST_ASSERT_INT_WITHIN_MESSAGE(d, e, a, NULL)
#define TEST_ASSERT_INT32_WITHIN_MESSAGE(d, e, a, m) \
    TEST_ASSERT_INT_WITHIN_MESSAGE(d, (int32_t)(e), (int32_t)(a), m)
#define TEST_ASSERT_INT32_WITHIN(d, e, a) TEST_ASSERT_INT32_WITHIN_MESSAGE(d, e, a, NULL)
#define TEST_ASSERT_UINT_WITHIN_MESSAGE(d, e, a, m) \
    ul_assert_uint_within((ul_uint_t)(d), (ul_uint_t)(e), (ul_uint_t)(a), __LINE__, (m))
#define TEST_ASSERT_UINT_WITHIN(d, e, a) TEST_ASSERT_UINT_WITHIN_MESSAGE(d, e, a, NULL)
#define TEST_ASSERT_UINT32_WITHIN_MESSAGE(d, e, a, m) \
    TEST_ASSERT_UINT_WITHIN_MESSAGE(d, (uint32_t)(e), (uint32_t)(a), m)
#define TEST_ASSERT_UINT32_WITHIN(d, e, a) TEST_ASSERT_UINT32_WITHIN_MESSAGE(d, e, a, NULL)

/* ---- integers: ordering (Unity: threshold first, then actual) --------------- */
#define UL_CMP_S(t, a, op, m) ul_assert_int((ul_sint_t)(t), (ul_sint_t)(a), (op), __LINE__, (m))
#define UL_CMP_U(t, a, op, m) ul_assert_uint((ul_uint_t)(t), (ul_uint_t)(a), (op), UL_DEC, __LINE__, (m))

#define TEST_ASSERT_GREATER_THAN_MESSAGE(t, a, m) UL_CMP_S(t, a, UL_GT, m)
#define TEST_ASSERT_LESS_THAN_MESSAGE(t, a, m) UL_CMP_S(t, a, UL_LT, m)
#define TEST_ASSERT_GREATER_OR_EQUAL_MESSAGE(t, a, m) UL_CMP_S(t, a, UL_GE, m)
#define TEST_ASSERT_LESS_OR_EQUAL_MESSAGE(t, a, m) UL_CMP_S(t, a, UL_LE, m)
#define TEST_ASSERT_GREATER_THAN(t, a) UL_CMP_S(t, a, UL_GT, NULL)
#define TEST_ASSERT_LESS_THAN(t, a) UL_CMP_S(t, a, UL_LT, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL(t, a) UL_CMP_S(t, a, UL_GE, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL(t, a) UL_CMP_S(t, a, UL_LE, NULL)
#define TEST_ASSERT_GREATER_THAN_INT(t, a) UL_CMP_S(t, a, UL_GT, NULL)
#define TEST_ASSERT_LESS_THAN_INT(t, a) UL_CMP_S(t, a, UL_LT, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_INT(t, a) UL_CMP_S(t, a, UL_GE, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_INT(t, a) UL_CMP_S(t, a, UL_LE, NULL)
#define TEST_ASSERT_GREATER_THAN_INT32(t, a) UL_CMP_S((int32_t)(t), (int32_t)(a), UL_GT, NULL)
#define TEST_ASSERT_LESS_THAN_INT32(t, a) UL_CMP_S((int32_t)(t), (int32_t)(a), UL_LT, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_INT32(t, a) UL_CMP_S((int32_t)(t), (int32_t)(a), UL_GE, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_INT32(t, a) UL_CMP_S((int32_t)(t), (int32_t)(a), UL_LE, NULL)
#define TEST_ASSERT_GREATER_THAN_UINT(t, a) UL_CMP_U((unsigned int)(t), (unsigned int)(a), UL_GT, NULL)
#define TEST_ASSERT_LESS_THAN_UINT(t, a) UL_CMP_U((unsigned int)(t), (unsigned int)(a), UL_LT, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_UINT(t, a) UL_CMP_U((unsigned int)(t), (unsigned int)(a), UL_GE, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_UINT(t, a) UL_CMP_U((unsigned int)(t), (unsigned int)(a), UL_LE, NULL)
#define TEST_ASSERT_GREATER_THAN_UINT32(t, a) UL_CMP_U((uint32_t)(t), (uint32_t)(a), UL_GT, NULL)
#define TEST_ASSERT_LESS_THAN_UINT32(t, a) UL_CMP_U((uint32_t)(t), (uint32_t)(a), UL_LT, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_UINT32(t, a) UL_CMP_U((uint32_t)(t), (uint32_t)(a), UL_GE, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_UINT32(t, a) UL_CMP_U((uint32_t)(t), (uint32_t)(a), UL_LE, NULL)

/* ---- floating point ----------------------------------------------------------- */
#define TEST_ASSERT_FLOAT_WITHIN_MESSAGE(d, e, a, m) \
    ul_assert_float_within((float)(d), (float)(e), (float)(a), __LINE__, (m))
#define TEST_ASSERT_FLOAT_WITHIN(d, e, a) TEST_ASSERT_FLOAT_WITHIN_MESSAGE(d, e, a, NULL)
#define TEST_ASSERT_EQUAL_FLOAT_MESSAGE(e, a, m) \
    ul_assert_float_within((float)(e) * UNITY_FLOAT_PRECISION, (float)(e), (float)(a), __LINE__, (m))
#define TEST_ASSERT_EQUAL_FLOAT(e, a) TEST_ASSERT_EQUAL_FLOAT_MESSAGE(e, a, NULL)
#define TEST_ASSERT_DOUBLE_WITHIN_MESSAGE(d, e, a, m) \
    ul_assert_double_within((double)(d), (double)(e), (double)(a), __LINE__, (m))
#define TEST_ASSERT_DOUBLE_WITHIN(d, e, a) TEST_ASSERT_DOUBLE_WITHIN_MESSAGE(d, e, a, NULL)
#define TEST_ASSERT_EQUAL_DOUBLE_MESSAGE(e, a, m) \
    ul_assert_double_within((double)(e) * UNITY_DOUBLE_PRECISION, (double)(e), (double)(a), __LINE__, (m))
#define TEST_ASSERT_EQUAL_DOUBLE(e, a) TEST_ASSERT_EQUAL_DOUBLE_MESSAGE(e, a, NULL)

#define TEST_ASSERT_GREATER_THAN_FLOAT(t, a) ul_assert_float_cmp((float)(t), (float)(a), UL_GT, __LINE__, NULL)
#define TEST_ASSERT_LESS_THAN_FLOAT(t, a) ul_assert_float_cmp((float)(t), (float)(a), UL_LT, __LINE__, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_FLOAT(t, a) ul_assert_float_cmp((float)(t), (float)(a), UL_GE, __LINE__, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_FLOAT(t, a) ul_assert_float_cmp((float)(t), (float)(a), UL_LE, __LINE__, NULL)
#define TEST_ASSERT_GREATER_THAN_DOUBLE(t, a) ul_assert_double_cmp((double)(t), (double)(a), UL_GT, __LINE__, NULL)
#define TEST_ASSERT_LESS_THAN_DOUBLE(t, a) ul_assert_double_cmp((double)(t), (double)(a), UL_LT, __LINE__, NULL)
#define TEST_ASSERT_GREATER_OR_EQUAL_DOUBLE(t, a) ul_assert_double_cmp((double)(t), (double)(a), UL_GE, __LINE__, NULL)
#define TEST_ASSERT_LESS_OR_EQUAL_DOUBLE(t, a) ul_assert_double_cmp((double)(t), (double)(a), UL_LE, __LINE__, NULL)

#define TEST_ASSERT_FLOAT_IS_NAN(a) ul_assert_float_is((double)(float)(a), 0, __LINE__, NULL)
#define TEST_ASSERT_FLOAT_IS_NOT_NAN(a) ul_assert_float_is((double)(float)(a), 1, __LINE__, NULL)
#define TEST_ASSERT_FLOAT_IS_INF(a) ul_assert_float_is((double)(float)(a), 2, __LINE__, NULL)
#define TEST_ASSERT_FLOAT_IS_NEG_INF(a) ul_assert_float_is((double)(float)(a), 3, __LINE__, NULL)
#define TEST_ASSERT_FLOAT_IS_DETERMINATE(a) ul_assert_float_is((double)(float)(a), 4, __LINE__, NULL)
#define TEST_ASSERT_DOUBLE_IS_NAN(a) ul_assert_float_is((double)(a), 0, __LINE__, NULL)
#define TEST_ASSERT_DOUBLE_IS_NOT_NAN(a) ul_assert_float_is((double)(a), 1, __LINE__, NULL)
#define TEST_ASSERT_DOUBLE_IS_INF(a) ul_assert_float_is((double)(a), 2, __LINE__, NULL)
#define TEST_ASSERT_DOUBLE_IS_NEG_INF(a) ul_assert_float_is((double)(a), 3, __LINE__, NULL)
#define TEST_ASSERT_DOUBLE_IS_DETERMINATE(a) ul_assert_float_is((double)(a), 4, __LINE__, NULL)

/* ---- strings and memory ------------------------------------------------------- */
#define TEST_ASSERT_EQUAL_STRING_MESSAGE(e, a, m) ul_assert_string((e), (a), __LINE__, (m))
#define TEST_ASSERT_EQUAL_STRING(e, a) ul_assert_string((e), (a), __LINE__, NULL)
#define TEST_ASSERT_EQUAL_MEMORY_MESSAGE(e, a, len, m) \
    ul_assert_memory((e), (a), (size_t)(len), __LINE__, (m))
#define TEST_ASSERT_EQUAL_MEMORY(e, a, len) ul_assert_memory((e), (a), (size_t)(len), __LINE__, NULL)

#ifdef __cplusplus
}
#endif

#endif /* UNITY_LITE_H */
