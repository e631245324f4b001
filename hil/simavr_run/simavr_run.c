/*
 * simavr_run: run an AVR firmware ELF on simavr, flat out, and forward its
 * UART0 output to stdout.
 *
 *   simavr_run [--mcu atmega328p] [--freq 16000000] [--max-cycles N] [--quiet] firmware.elf
 *
 * Exit status:
 *   0  firmware stopped normally: it slept with interrupts disabled
 *      (cli(); sleep_cpu();), or reached avr-libc's exit loop (cli; rjmp .)
 *   2  timeout: --max-cycles simulated cycles elapsed first
 *   3  crash (simavr reported cpu_Crashed: bad opcode, bad jump, ...)
 *   1  usage or load error
 * At the end "cycles: N" (total simulated cycles) is printed on stderr, after
 * a "stack: ..." line with the peak stack use. A stack pointer that goes below
 * the end of .data+.bss (stack overflow) stops the run as a crash (status 3).
 *
 * The simulation is cycle-exact but not paced: simavr's sleep callback (which
 * would usleep to follow real time) is replaced by a no-op, and the UART's
 * poll-sleep is disabled. UART bytes are written raw (no colour codes, no
 * line prefix), flushed at each newline and at the end.
 */
#include <errno.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <sim_avr.h>
#include <sim_irq.h>

#include "../common/avr_board.h"

static int g_quiet;
static volatile sig_atomic_t g_interrupted;

static void usage(FILE *f)
{
    fputs("usage: simavr_run [--mcu NAME] [--freq HZ] [--max-cycles N] [--quiet] firmware.elf\n"
          "  --mcu NAME       MCU if the ELF does not name one (default atmega328p)\n"
          "  --freq HZ        clock frequency (default: from the ELF, else 16000000)\n"
          "  --max-cycles N   stop with exit status 2 after N cycles (default 0 = no limit)\n"
          "  --quiet          no informational messages from simavr or simavr_run\n"
          "exit status: 0 stopped normally, 2 timeout, 3 crash, 1 usage/load error\n",
          f);
}

/* Accepts decimal numbers, optionally written like 16000000UL or 1e9. */
static int parse_u64(const char *s, uint64_t *out)
{
    char *end = NULL;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 0);
    if (errno || end == s) {
        return -1;
    }
    if (*end == 'e' || *end == 'E') {
        char *end2 = NULL;
        long e = strtol(end + 1, &end2, 10);
        if (end2 == end + 1 || e < 0 || e > 19) {
            return -1;
        }
        while (e-- > 0) {
            v *= 10u;
        }
        end = end2;
    }
    while (*end == 'u' || *end == 'U' || *end == 'l' || *end == 'L') {
        end++;
    }
    if (*end != '\0') {
        return -1;
    }
    *out = (uint64_t)v;
    return 0;
}

/* simavr's messages go to stderr, prefixed "simavr: ", without its colour
 * codes; --quiet keeps errors only. */
static void logger(avr_t *avr, const int level, const char *format, va_list ap)
{
    static int at_line_start = 1;
    char buf[512];
    const char *p;
    (void)avr;
    if (level > (g_quiet ? LOG_ERROR : LOG_WARNING)) {
        return;
    }
    vsnprintf(buf, sizeof buf, format, ap);
    for (p = buf; *p; p++) {
        if (*p == '\033') { /* skip an ANSI escape sequence ESC [ ... letter */
            if (p[1] == '[') {
                p += 2;
                while (*p && !((*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z'))) {
                    p++;
                }
                if (!*p) {
                    break;
                }
            }
            continue;
        }
        if (at_line_start) {
            fputs("simavr: ", stderr);
            at_line_start = 0;
        }
        fputc(*p, stderr);
        if (*p == '\n') {
            at_line_start = 1;
        }
    }
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    putchar((int)(value & 0xFFu));
    if ((value & 0xFFu) == '\n') {
        fflush(stdout);
    }
}

static void on_signal(int sig)
{
    (void)sig;
    g_interrupted = 1;
}

/* avr-libc/libgcc _exit: "cli" then "rjmp ." (0xCFFF) forever. */
static int at_exit_loop(const avr_t *avr)
{
    if (avr->sreg[S_I] || avr->pc + 1 > avr->flashend) {
        return 0;
    }
    return avr->flash[avr->pc] == 0xFF && avr->flash[avr->pc + 1] == 0xCF;
}

int main(int argc, char **argv)
{
    const char *mcu = NULL;
    const char *path = NULL;
    uint64_t freq = 0;
    uint64_t max_cycles = 0;
    int i;

    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--mcu") || !strcmp(a, "-m")) {
            if (++i >= argc) goto bad;
            mcu = argv[i];
        } else if (!strcmp(a, "--freq") || !strcmp(a, "-f")) {
            if (++i >= argc || parse_u64(argv[i], &freq) || freq == 0 || freq > UINT32_MAX) goto bad;
        } else if (!strcmp(a, "--max-cycles")) {
            if (++i >= argc || parse_u64(argv[i], &max_cycles)) goto bad;
        } else if (!strcmp(a, "--quiet") || !strcmp(a, "-q")) {
            g_quiet = 1;
        } else if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return RC_OK;
        } else if (a[0] == '-' && a[1] != '\0') {
            fprintf(stderr, "simavr_run: unknown option %s\n", a);
            goto bad;
        } else if (!path) {
            path = a;
        } else {
            goto bad;
        }
    }
    if (!path) {
        goto bad;
    }

    avr_global_logger_set(logger);

    avr_board b;
    int err = avr_board_load(&b, path, mcu, (uint32_t)freq, g_quiet);
    if (err == AVR_BOARD_ERR_ELF) {
        fprintf(stderr, "simavr_run: cannot read ELF %s\n", path);
        return RC_USAGE;
    }
    if (err == AVR_BOARD_ERR_MCU) {
        fprintf(stderr, "simavr_run: unknown MCU %s\n", b.mcu);
        return RC_USAGE;
    }
    avr_t *avr = b.avr;
    mcu = b.mcu;
    freq = avr->frequency;

    if (!avr_board_uart0(avr, uart_out, NULL)) {
        fprintf(stderr, "simavr_run: %s has no UART0\n", mcu);
        return RC_USAGE;
    }

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    if (!g_quiet) {
        fprintf(stderr, "simavr_run: %s on %s @ %lu Hz%s\n", path, mcu, (unsigned long)freq,
                max_cycles ? "" : " (no cycle limit)");
    }

    static const char *const stop_why[AVR_STOP_COUNT] = {
        [AVR_STOP_STACK] = "STACK OVERFLOW (stack pointer below the end of .data+.bss)",
        [AVR_STOP_DONE] = "stopped (sleep with interrupts disabled)",
        [AVR_STOP_CRASH] = "CRASHED",
        [AVR_STOP_CYCLES] = "TIMEOUT (max cycles reached)",
    };
    const uint16_t sp_top = (uint16_t)avr->ramend;
    const stack_watch *sw = &b.sw;
    int rc;
    const char *why;
    for (;;) {
        int state = avr_run(avr);
        int stop = avr_board_stopped(&b, state, max_cycles);
        if (stop) {
            rc = avr_board_stop_rc(stop);
            why = stop_why[stop];
            break;
        }
        if (state == cpu_Running && at_exit_loop(avr)) {
            rc = RC_OK;
            why = "stopped (exit loop with interrupts disabled)";
            break;
        }
        if (g_interrupted) {
            rc = RC_TIMEOUT;
            why = "interrupted by a signal";
            break;
        }
    }
    fflush(stdout);

    unsigned long long cycles = (unsigned long long)avr->cycle;
    if (rc != RC_OK || !g_quiet) {
        fprintf(stderr, "simavr_run: %s at pc=0x%05lx\n", why, (unsigned long)avr->pc);
    }
    if (sw->sp_min <= sp_top) {
        long free_bytes = (long)sw->sp_min - (long)sw->static_end + 1;
        fprintf(stderr, "stack: peak %u bytes, lowest SP 0x%04x, %ld bytes free above .data+.bss (%lu bytes)\n",
                (unsigned)(sp_top - sw->sp_min), (unsigned)sw->sp_min, free_bytes,
                (unsigned long)(b.fw.datasize + b.fw.bsssize));
    }
    fprintf(stderr, "cycles: %llu\n", cycles);
    avr_terminate(avr);
    return rc;

bad:
    usage(stderr);
    return RC_USAGE;
}
