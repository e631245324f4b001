/*
 * unity_lite: implementation. See unity.h for the output format.
 * Written for this project (no code from ThrowTheSwitch Unity).
 */
#include "unity.h"

#include <float.h>
#include <setjmp.h>
#include <string.h>

/* ======================================================================== */
/* output                                                                    */
/* ======================================================================== */
#if defined(__AVR__)

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>

#ifndef F_CPU
#error "unity_lite: F_CPU must be defined for AVR builds"
#endif
#ifndef UNITY_LITE_BAUD
#define UNITY_LITE_BAUD 115200UL
#endif

static uint8_t ul_tx_used;

static void ul_out_init(void)
{
    /* double speed (U2X): UBRR = F_CPU / (8 * baud) - 1, rounded */
    const uint16_t ubrr =
        (uint16_t)((F_CPU + 4UL * (UNITY_LITE_BAUD)) / (8UL * (UNITY_LITE_BAUD)) - 1UL);
    /* No "UCSR0B = 0" first: in simavr 1.6 a UCSR0B write with TXEN0 = 0
     * clears UDRE0 for good, and polled transmission then waits forever. */
    /* U2X before UBRR0L: simavr latches the baud rate on the UBRR0L write.
     * Read-modify-write keeps the other bits as they are. */
    UCSR0A |= _BV(U2X0);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)(ubrr & 0xFF);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(TXEN0);
}

static void ul_out_raw(char c)
{
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    /* writing 1 to TXC0 clears it; it is set again when the last byte is out
     * (read-modify-write keeps U2X0) */
    UCSR0A |= _BV(TXC0);
    UDR0 = (uint8_t)c;
    ul_tx_used = 1;
}

static void ul_out_flush(void)
{
    if (ul_tx_used) {
        while (!(UCSR0A & _BV(TXC0))) {
        }
    }
}

static void ul_out_stop(void)
{
    ul_out_flush();
    /* sleeping with interrupts disabled: simavr ends the run ("cpu done");
     * a real chip stays asleep until reset. */
    set_sleep_mode(SLEEP_MODE_PWR_DOWN);
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}

#define UL_READ_P(p) ((char)pgm_read_byte(p))

#else /* host */

#include <stdio.h>

static void ul_out_init(void) {}
static void ul_out_raw(char c) { putchar(c); }
static void ul_out_flush(void) { fflush(stdout); }

#define UL_READ_P(p) (*(p))

#endif

/* ======================================================================== */
/* state                                                                     */
/* ======================================================================== */
static struct {
    const char *file_p;          /* file of UNITY_BEGIN() (flash on AVR) */
    const char *name_p;          /* current test's name (flash on AVR) */
    UnityTestFunction fn;        /* current test */
    int line;                    /* RUN_TEST line of the current test */
    unsigned passed, failed, ignored;
    uint8_t in_test;             /* an assertion may longjmp */
    uint8_t cur_failed;          /* current test printed its FAIL line */
    uint8_t cur_ignored;
    uint8_t mute;                /* drop output (second failure of a test) */
    uint8_t detail;              /* something printed after "FAIL: " */
} ul;

static jmp_buf ul_jmp;

__attribute__((weak)) void setUp(void) {}
__attribute__((weak)) void tearDown(void) {}

/* ---- printing helpers ------------------------------------------------------ */
static void ul_putc(char c)
{
    if (!ul.mute) {
        ul_out_raw(c);
    }
}

static void ul_puts(const char *s) /* string in RAM */
{
    if (s) {
        while (*s) {
            ul_putc(*s++);
        }
    }
}

static void ul_puts_p(const char *s) /* string in flash on AVR */
{
    char c;
    if (s) {
        while ((c = UL_READ_P(s)) != '\0') {
            ul_putc(c);
            s++;
        }
    }
}

#define UL_P(literal) ul_puts_p(UL_PSTR(literal))

static void ul_put_uint(ul_uint_t v)
{
    char buf[21];
    int i = 0;
    do {
        buf[i++] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    while (i > 0) {
        ul_putc(buf[--i]);
    }
}

static void ul_put_int(ul_sint_t v)
{
    if (v < 0) {
        ul_putc('-');
        ul_put_uint((ul_uint_t)0 - (ul_uint_t)v);
    } else {
        ul_put_uint((ul_uint_t)v);
    }
}

static void ul_put_hex(ul_uint_t v, int digits)
{
    int i;
    UL_P("0x");
    for (i = digits - 1; i >= 0; i--) {
        int d = (int)((v >> (4 * i)) & 0xFu);
        ul_putc((char)(d < 10 ? '0' + d : 'A' + d - 10));
    }
}

static int ul_is_nan(double v) { return v != v; }
static int ul_is_inf(double v) { return v > DBL_MAX || v < -DBL_MAX; }

#if defined(__AVR__)
/* %g-like, 7 significant digits, without printf float support.
 * (double is 32-bit on AVR, so this is float arithmetic.) */
static void ul_put_double(double v)
{
    char dig[7];
    int nd, i, e10 = 0;
    uint32_t m;

    if (ul_is_nan(v)) {
        UL_P("nan");
        return;
    }
    if (v < 0) {
        ul_putc('-');
        v = -v;
    }
    if (ul_is_inf(v)) {
        UL_P("inf");
        return;
    }
    if (v == 0) {
        ul_putc('0');
        return;
    }
    /* decimal exponent: v = d.ddd * 10^e10 */
    {
        double t = v;
        while (t >= 1e8) { t /= 1e8; e10 += 8; }
        while (t >= 10) { t /= 10; e10 += 1; }
        while (t < 1e-8) { t *= 1e8; e10 -= 8; }
        while (t < 1) { t *= 10; e10 -= 1; }
    }
    /* scale into [1e6, 1e7) with as few roundings as possible: powers of
     * ten up to 1e10 are exact in float, so one operation for most values */
    {
        int shift = e10 - 6;
        double pw = 1;
        while (shift > 10) { v /= 1e10; shift -= 10; }
        while (shift < -10) { v *= 1e10; shift += 10; }
        for (i = shift < 0 ? -shift : shift; i > 0; i--) {
            pw *= 10; /* exact */
        }
        if (shift > 0) v /= pw;
        if (shift < 0) v *= pw;
        e10 -= 6; /* now the value is v * 10^e10 */
        if (v >= 9999999.5) { v /= 10; e10 += 1; }
        if (v < 999999.5) { v *= 10; e10 -= 1; }
    }
    m = (uint32_t)(v + 0.5);
    if (m >= 10000000UL) {
        m /= 10;
        e10 += 1;
    }
    for (i = 6; i >= 0; i--) {
        dig[i] = (char)('0' + (int)(m % 10UL));
        m /= 10UL;
    }
    nd = 7;
    while (nd > 1 && dig[nd - 1] == '0') {
        nd--;
    }
    e10 += 6; /* value = d0.d1d2... * 10^e10 */
    if (e10 >= -4 && e10 < 7) { /* like printf's %g */
        if (e10 < 0) {
            UL_P("0.");
            for (i = -1; i > e10; i--) {
                ul_putc('0');
            }
            for (i = 0; i < nd; i++) {
                ul_putc(dig[i]);
            }
        } else {
            for (i = 0; i <= e10; i++) {
                ul_putc(i < nd ? dig[i] : '0');
            }
            if (nd > e10 + 1) {
                ul_putc('.');
                for (i = e10 + 1; i < nd; i++) {
                    ul_putc(dig[i]);
                }
            }
        }
    } else {
        ul_putc(dig[0]);
        if (nd > 1) {
            ul_putc('.');
            for (i = 1; i < nd; i++) {
                ul_putc(dig[i]);
            }
        }
        ul_putc('e');
        if (e10 < 0) {
            ul_putc('-');
            e10 = -e10;
        } else {
            ul_putc('+');
        }
        if (e10 < 10) {
            ul_putc('0');
        }
        ul_put_uint((ul_uint_t)e10);
    }
}
#define ul_put_float(v) ul_put_double((double)(v))
#else
static void ul_put_fmt(const char *fmt, double v)
{
    char buf[40];
    if (ul_is_nan(v)) {
        UL_P("nan"); /* not "-nan": same text as on AVR */
        return;
    }
    snprintf(buf, sizeof buf, fmt, v);
    ul_puts(buf);
}
static void ul_put_double(double v) { ul_put_fmt("%.15g", v); }
static void ul_put_float(float v) { ul_put_fmt("%.7g", (double)v); }
#endif

static void ul_end_line(void)
{
    ul_putc('\n');
    ul_out_flush();
}

/* "<file>:<line>:<test>:" */
static void ul_line_head(int line)
{
    ul_puts_p(ul.file_p);
    ul_putc(':');
    ul_put_int(line);
    ul_putc(':');
    if (ul.name_p) {
        ul_puts_p(ul.name_p);
    } else {
        UL_P("(outside a test)");
    }
    ul_putc(':');
}

/* ---- failure protocol ----------------------------------------------------------- */
/* Start a FAIL line. A test prints one line only: later failures of the same
 * test (e.g. in tearDown after a failed test) are muted. */
static void ul_fail_head(int line)
{
    if (ul.in_test && ul.cur_failed) {
        ul.mute = 1;
    } else {
        ul_line_head(line);
        UL_P("FAIL: ");
    }
    ul.detail = 0;
}

/* Detail text of the failure ("Expected 1 Was 2"). */
#define UL_DETAIL(literal) (ul.detail = 1, UL_P(literal))

static void ul_fail_tail(const char *msg)
{
    if (msg) {
        if (ul.detail) {
            UL_P(". ");
        }
        ul_puts(msg);
    }
    ul_end_line();
    ul.mute = 0;
    if (ul.in_test) {
        ul.cur_failed = 1;
        longjmp(ul_jmp, 1);
    }
    ul.failed++; /* assertion outside RUN_TEST: count it, carry on */
}

/* ======================================================================== */
/* runner                                                                    */
/* ======================================================================== */
void ul_begin(const char *file_p)
{
    ul_out_init();
    memset(&ul, 0, sizeof ul);
    ul.file_p = file_p;
}

void ul_run_test(UnityTestFunction fn, const char *name_p, int line)
{
    /* only statics are touched after setjmp (no clobbered locals) */
    ul.fn = fn;
    ul.name_p = name_p;
    ul.line = line;
    ul.cur_failed = 0;
    ul.cur_ignored = 0;
    ul.mute = 0;
    ul.in_test = 1;
    if (setjmp(ul_jmp) == 0) {
        setUp();
        ul.fn();
    }
    if (setjmp(ul_jmp) == 0) {
        tearDown();
    }
    ul.mute = 0;
    ul.in_test = 0;
    if (ul.cur_failed) {
        ul.failed++;
    } else if (ul.cur_ignored) {
        ul.ignored++;
    } else {
        ul_line_head(ul.line);
        UL_P("PASS");
        ul_end_line();
        ul.passed++;
    }
    ul.name_p = NULL;
}

int ul_end(void)
{
    ul_put_uint(ul.passed);
    UL_P(" passed, ");
    ul_put_uint(ul.failed);
    UL_P(" failed");
    if (ul.ignored) {
        UL_P(", ");
        ul_put_uint(ul.ignored);
        UL_P(" skipped");
    }
    ul_end_line();
#if defined(__AVR__)
    ul_out_stop();
#endif
    /* exit status of main(): keep it nonzero even for >255 failures */
    return ul.failed > 255u ? 255 : (int)ul.failed;
}

/* ======================================================================== */
/* control                                                                   */
/* ======================================================================== */
void ul_fail(int line, const char *msg)
{
    ul_fail_head(line);
    ul_fail_tail(msg);
}

void ul_ignore(int line, const char *msg)
{
    if (!ul.in_test) {
        return;
    }
    if (!ul.cur_failed) {
        ul_line_head(line);
        UL_P("IGNORE");
        if (msg) {
            UL_P(": ");
            ul_puts(msg);
        }
        ul_end_line();
        ul.cur_ignored = 1;
    }
    longjmp(ul_jmp, 1);
}

void ul_pass(void)
{
    if (ul.in_test) {
        longjmp(ul_jmp, 1);
    }
}

void ul_message(int line, const char *msg)
{
    ul_line_head(line);
    UL_P("INFO: ");
    ul_puts(msg);
    ul_end_line();
}

/* ======================================================================== */
/* assertions                                                                */
/* ======================================================================== */
void ul_assert_true(int cond, int want, int line, const char *msg)
{
    if (cond == want) {
        return;
    }
    ul_fail_head(line);
    if (want) {
        UL_DETAIL("Expression Evaluated To FALSE");
    } else {
        UL_DETAIL("Expected FALSE Was TRUE");
    }
    ul_fail_tail(msg);
}

static void ul_put_op(int op)
{
    switch (op) {
    case UL_LT: UL_P("less than "); break;
    case UL_GT: UL_P("greater than "); break;
    case UL_LE: UL_P("less than or equal to "); break;
    case UL_GE: UL_P("greater than or equal to "); break;
    case UL_NE: UL_P("not equal to "); break;
    default: break;
    }
}

/* op applied as: actual <op> reference */
#define UL_HOLDS(op, act, ref)                                          \
    ((op) == UL_EQ ? (act) == (ref) : (op) == UL_NE ? (act) != (ref)    \
     : (op) == UL_LT ? (act) < (ref) : (op) == UL_GT ? (act) > (ref)    \
     : (op) == UL_LE ? (act) <= (ref) : (act) >= (ref))

void ul_assert_int(ul_sint_t ref, ul_sint_t act, int op, int line, const char *msg)
{
    if (UL_HOLDS(op, act, ref)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_op(op);
    ul_put_int(ref);
    UL_P(" Was ");
    ul_put_int(act);
    ul_fail_tail(msg);
}

static void ul_put_uint_fmt(ul_uint_t v, int fmt)
{
    if (fmt == UL_DEC) {
        ul_put_uint(v);
    } else {
        ul_put_hex(v, fmt);
    }
}

void ul_assert_uint(ul_uint_t ref, ul_uint_t act, int op, int fmt, int line,
                    const char *msg)
{
    if (UL_HOLDS(op, act, ref)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_op(op);
    ul_put_uint_fmt(ref, fmt);
    UL_P(" Was ");
    ul_put_uint_fmt(act, fmt);
    ul_fail_tail(msg);
}

void ul_assert_int_within(ul_uint_t delta, ul_sint_t exp, ul_sint_t act, int line,
                          const char *msg)
{
    ul_uint_t diff = (act > exp) ? (ul_uint_t)act - (ul_uint_t)exp
                                 : (ul_uint_t)exp - (ul_uint_t)act;
    if (diff <= delta) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Values Not Within Delta ");
    ul_put_uint(delta);
    UL_P(". Expected ");
    ul_put_int(exp);
    UL_P(" Was ");
    ul_put_int(act);
    ul_fail_tail(msg);
}

void ul_assert_uint_within(ul_uint_t delta, ul_uint_t exp, ul_uint_t act, int line,
                           const char *msg)
{
    ul_uint_t diff = (act > exp) ? act - exp : exp - act;
    if (diff <= delta) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Values Not Within Delta ");
    ul_put_uint(delta);
    UL_P(". Expected ");
    ul_put_uint(exp);
    UL_P(" Was ");
    ul_put_uint(act);
    ul_fail_tail(msg);
}

/* |act - exp| <= |delta|; equal infinities and two NaNs count as equal */
static int ul_within_d(double delta, double exp, double act)
{
    double diff;
    if (ul_is_nan(exp) || ul_is_nan(act)) {
        return ul_is_nan(exp) && ul_is_nan(act);
    }
    if (ul_is_inf(exp) || ul_is_inf(act)) {
        return exp == act;
    }
    diff = act - exp;
    if (diff < 0) diff = -diff;
    if (delta < 0) delta = -delta;
    return !ul_is_inf(diff) && diff <= delta;
}

#if !defined(__AVR__)
static int ul_within_f(float delta, float exp, float act)
{
    float diff;
    if (ul_is_nan(exp) || ul_is_nan(act)) {
        return ul_is_nan(exp) && ul_is_nan(act);
    }
    if (ul_is_inf(exp) || ul_is_inf(act)) {
        return exp == act;
    }
    diff = act - exp;
    if (diff < 0) diff = -diff;
    if (delta < 0) delta = -delta;
    return diff <= FLT_MAX && diff <= delta;
}
#endif

#if !defined(__AVR__)
void ul_assert_float_within(float delta, float exp, float act, int line, const char *msg)
{
    if (ul_within_f(delta, exp, act)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_float(exp);
    UL_P(" Was ");
    ul_put_float(act);
    UL_P(" (delta ");
    ul_put_float(delta < 0 ? -delta : delta);
    ul_putc(')');
    ul_fail_tail(msg);
}

#endif

void ul_assert_double_within(double delta, double exp, double act, int line,
                             const char *msg)
{
    if (ul_within_d(delta, exp, act)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_double(exp);
    UL_P(" Was ");
    ul_put_double(act);
    UL_P(" (delta ");
    ul_put_double(delta < 0 ? -delta : delta);
    ul_putc(')');
    ul_fail_tail(msg);
}

#if !defined(__AVR__)
void ul_assert_float_cmp(float ref, float act, int op, int line, const char *msg)
{
    if (UL_HOLDS(op, act, ref)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_op(op);
    ul_put_float(ref);
    UL_P(" Was ");
    ul_put_float(act);
    ul_fail_tail(msg);
}

#endif

void ul_assert_double_cmp(double ref, double act, int op, int line, const char *msg)
{
    if (UL_HOLDS(op, act, ref)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_op(op);
    ul_put_double(ref);
    UL_P(" Was ");
    ul_put_double(act);
    ul_fail_tail(msg);
}

void ul_assert_float_is(double act, int what, int line, const char *msg)
{
    int ok;
    switch (what) {
    case 0: ok = ul_is_nan(act); break;
    case 1: ok = !ul_is_nan(act); break;
    case 2: ok = ul_is_inf(act) && act > 0; break;
    case 3: ok = ul_is_inf(act) && act < 0; break;
    default: ok = !ul_is_nan(act) && !ul_is_inf(act); break;
    }
    if (ok) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    switch (what) {
    case 0: UL_P("NaN"); break;
    case 1: UL_P("not NaN"); break;
    case 2: UL_P("+Inf"); break;
    case 3: UL_P("-Inf"); break;
    default: UL_P("a finite value"); break;
    }
    UL_P(" Was ");
    ul_put_double(act);
    ul_fail_tail(msg);
}

void ul_assert_ptr(const void *ref, const void *act, int op, int line, const char *msg)
{
    if ((op == UL_EQ) == (ref == act)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    ul_put_op(op);
    ul_put_hex((ul_uint_t)(uintptr_t)ref, (int)(2 * sizeof(void *)));
    UL_P(" Was ");
    ul_put_hex((ul_uint_t)(uintptr_t)act, (int)(2 * sizeof(void *)));
    ul_fail_tail(msg);
}

void ul_assert_null(const void *act, int want_null, int line, const char *msg)
{
    if ((act == NULL) == (want_null != 0)) {
        return;
    }
    ul_fail_head(line);
    if (want_null) {
        UL_DETAIL("Expected NULL");
    } else {
        UL_DETAIL("Expected Non-NULL");
    }
    ul_fail_tail(msg);
}

void ul_assert_string(const char *exp, const char *act, int line, const char *msg)
{
    if (exp == act || (exp && act && strcmp(exp, act) == 0)) {
        return;
    }
    ul_fail_head(line);
    UL_DETAIL("Expected ");
    if (exp) { ul_putc('\''); ul_puts(exp); ul_putc('\''); } else { UL_P("NULL"); }
    UL_P(" Was ");
    if (act) { ul_putc('\''); ul_puts(act); ul_putc('\''); } else { UL_P("NULL"); }
    ul_fail_tail(msg);
}

void ul_assert_memory(const void *exp, const void *act, size_t len, int line,
                      const char *msg)
{
    const uint8_t *e = (const uint8_t *)exp;
    const uint8_t *a = (const uint8_t *)act;
    size_t i;
    if (exp == act) {
        return;
    }
    if (exp && act) {
        for (i = 0; i < len; i++) {
            if (e[i] != a[i]) {
                break;
            }
        }
        if (i == len) {
            return;
        }
        ul_fail_head(line);
        UL_DETAIL("Memory Mismatch. Byte ");
        ul_put_uint((ul_uint_t)i);
        UL_P(" Expected ");
        ul_put_hex(e[i], 2);
        UL_P(" Was ");
        ul_put_hex(a[i], 2);
    } else {
        ul_fail_head(line);
        if (exp) {
            UL_DETAIL("Actual pointer was NULL");
        } else {
            UL_DETAIL("Expected pointer was NULL");
        }
    }
    ul_fail_tail(msg);
}

#if defined(__AVR__)
/* float and double are the same type on AVR: share the code */
void ul_assert_float_within(float delta, float exp, float act, int line, const char *msg)
{
    ul_assert_double_within(delta, exp, act, line, msg);
}

void ul_assert_float_cmp(float ref, float act, int op, int line, const char *msg)
{
    ul_assert_double_cmp(ref, act, op, line, msg);
}
#endif
