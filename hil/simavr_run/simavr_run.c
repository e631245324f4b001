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

#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>

#include "../common/stack_watch.h"

enum { RC_OK = 0, RC_USAGE = 1, RC_TIMEOUT = 2, RC_CRASH = 3 };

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

/* Replaces avr_callback_sleep_raw: no pacing to real time. The cycle counter
 * still advances by the slept cycles (done by the run loop). */
static void sleep_noop(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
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

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(path, &fw) != 0) {
        fprintf(stderr, "simavr_run: cannot read ELF %s\n", path);
        return RC_USAGE;
    }
    if (!mcu) {
        mcu = fw.mmcu[0] ? fw.mmcu : "atmega328p";
    }
    if (!freq) {
        freq = fw.frequency ? fw.frequency : 16000000u;
    }

    avr_t *avr = avr_make_mcu_by_name(mcu);
    if (!avr) {
        fprintf(stderr, "simavr_run: unknown MCU %s\n", mcu);
        return RC_USAGE;
    }
    avr_init(avr);
    avr->log = g_quiet ? LOG_ERROR : LOG_WARNING;
    avr->frequency = (uint32_t)freq;
    avr_load_firmware(avr, &fw);
    avr->frequency = (uint32_t)freq; /* the ELF's value must not override --freq */
    avr->sleep = sleep_noop;

    /* UART0: our own output hook; no simavr console echo, no poll pacing */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_t *tx = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
    if (!tx) {
        fprintf(stderr, "simavr_run: %s has no UART0\n", mcu);
        return RC_USAGE;
    }
    avr_irq_register_notify(tx, uart_out, NULL);

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    if (!g_quiet) {
        fprintf(stderr, "simavr_run: %s on %s @ %lu Hz%s\n", path, mcu, (unsigned long)freq,
                max_cycles ? "" : " (no cycle limit)");
    }

    /* Stack watch: the stack must stay above .data + .bss (no heap here). */
    const uint16_t ram_start = 0x100; /* ATmega48..328 family */
    const uint16_t sp_top = (uint16_t)avr->ramend;
    stack_watch sw;
    stack_watch_init(&sw, avr, ram_start + fw.datasize + fw.bsssize);

    int rc;
    const char *why;
    for (;;) {
        int state = avr_run(avr);
        if (stack_watch_step(&sw, avr)) {
            rc = RC_CRASH;
            why = "STACK OVERFLOW (stack pointer below the end of .data+.bss)";
            break;
        }
        if (state == cpu_Done) {
            rc = RC_OK;
            why = "stopped (sleep with interrupts disabled)";
            break;
        }
        if (state == cpu_Crashed) {
            rc = RC_CRASH;
            why = "CRASHED";
            break;
        }
        if (max_cycles && avr->cycle >= max_cycles) {
            rc = RC_TIMEOUT;
            why = "TIMEOUT (max cycles reached)";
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
    if (sw.sp_min <= sp_top) {
        long free_bytes = (long)sw.sp_min - (long)sw.static_end + 1;
        fprintf(stderr, "stack: peak %u bytes, lowest SP 0x%04x, %ld bytes free above .data+.bss (%lu bytes)\n",
                (unsigned)(sp_top - sw.sp_min), (unsigned)sw.sp_min, free_bytes,
                (unsigned long)(fw.datasize + fw.bsssize));
    }
    fprintf(stderr, "cycles: %llu\n", cycles);
    avr_terminate(avr);
    return rc;

bad:
    usage(stderr);
    return RC_USAGE;
}
