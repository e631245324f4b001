/*
 * simboard: the simulated Uno. Runs the rig firmware ELF on libsimavr,
 * bridges UART0 to a pseudo-terminal, and (with --rig) wires the virtual
 * rig (hil/plant) to the firmware's pins (firmware/pins.h).
 *
 *   simboard [options] firmware.elf
 *
 * stdout: exactly one line at start, "PTY <slave path>\n", then nothing.
 * Everything else (simavr messages, --isr-stats, errors) goes to stderr.
 *
 * Exit status: 0 ended by SIGTERM/SIGINT (or the firmware stopped: sleep with
 * interrupts off), 2 --max-cycles reached, 3 firmware crash or stack
 * overflow, 1 usage, load or plant configuration error.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_eeprom.h>
#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_cycle_timers.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_time.h>

#include "../common/avr_board.h"

#include "pins.h"

#ifdef HAVE_PLANT
#include "effects_file.h"
#include "plant.h"
#endif

/* ATmega328P data-space addresses (datasheet, register summary) */
enum {
    R_PORTD = 0x2B,
    R_DDRD = 0x2A,
    R_TCCR0A = 0x44,
    R_TCCR0B = 0x45,
    R_OCR0A = 0x47,
    R_OCR0B = 0x48,
    R_TCCR1A = 0x80,
    R_TCCR1B = 0x81,
    R_OCR1AL = 0x88,
    R_OCR1AH = 0x89,
    R_UCSR0B = 0xC1 /* bit 4: RXEN0 */
};

static volatile sig_atomic_t g_stop;
static int g_quiet;
static avr_t *avr;

/* ---- UART <-> pty ------------------------------------------------------ */

static int pty_master = -1, pty_slave = -1;
static avr_irq_t *uart_in;
static int uart_xoff;
static uint8_t inbuf[4096];
static size_t in_len, in_pos;
#define OUTBUF_SIZE (1u << 16)
static uint8_t outbuf[OUTBUF_SIZE];
static size_t out_head, out_tail; /* ring; out_head - out_tail bytes pending */
static unsigned long long out_dropped;

static void out_put(uint8_t b)
{
    if (out_head - out_tail >= OUTBUF_SIZE) {
        out_dropped++;
        return;
    }
    outbuf[out_head++ % OUTBUF_SIZE] = b;
}

/* ---- link fault injection (board -> host) ---------------------------------
 * A frame is the bytes up to and including a 0x00 delimiter (a lone 0x00, the
 * leading delimiter of every frame, is idle fill and passes as it is). Frames are
 * counted (only those whose first byte after the COBS code is --fault-msg, when
 * given); every --drop-tx-frame-every N-th counted frame is not sent, every
 * --corrupt-tx-every N-th has one bit flipped in a COBS data byte (never into a
 * 0x00, so the frame stays one frame and decodes to a packet with one wrong
 * bit: a CRC error); every --drop-tx-byte-every N-th loses one byte that is not
 * its delimiter (a byte lost on the wire: the frame no longer decodes or fails
 * its CRC, the next frame is intact). Deterministic. Each fault is logged on
 * stderr with the frame as the firmware sent it. */

static unsigned long fault_drop_every, fault_corrupt_every, fault_byte_every;
static int fault_msg = -1;
static int faults_on;
static uint8_t fbuf[1024];
static size_t fbuf_len;
static unsigned long long f_frames, f_counted, f_dropped, f_corrupted, f_bytes_lost;

static void fault_log(const char *what, unsigned long long k)
{
    size_t i;
    fprintf(stderr, "simboard: link fault: %s frame %llu:", what, k);
    for (i = 0; i < fbuf_len; i++) {
        fprintf(stderr, "%s%02x", i ? "" : " ", fbuf[i]);
    }
    fputc('\n', stderr);
}

static void fault_frame_end(void)
{
    size_t i;
    int drop = 0, corrupt = 0, lose_byte = 0;
    if (fbuf_len == 1) { /* a lone delimiter (a frame's leading one): idle fill, no frame */
        out_put(0);
        fbuf_len = 0;
        return;
    }
    f_frames++;
    /* COBS: fbuf[0] is a code byte; the packet's first byte (its id) follows it
     * unless the code is 1 (then that byte is 0) */
    int id = fbuf_len >= 2 && fbuf[0] >= 2 ? fbuf[1] : 0;
    if (fbuf_len >= 2 && (fault_msg < 0 || id == fault_msg)) {
        f_counted++;
        drop = fault_drop_every && f_counted % fault_drop_every == 0;
        corrupt = !drop && fault_corrupt_every && f_counted % fault_corrupt_every == 0;
        lose_byte = !drop && !corrupt && fault_byte_every && f_counted % fault_byte_every == 0;
    }
    if (lose_byte && fbuf_len >= 2) {
        size_t at = (size_t)((f_bytes_lost * 5u) % (fbuf_len - 1u));
        fault_log("lost a byte of", f_counted);
        memmove(fbuf + at, fbuf + at + 1, fbuf_len - at - 1u);
        fbuf_len--;
        f_bytes_lost++;
    }
    if (drop) {
        f_dropped++;
        fault_log("dropped", f_counted);
        fbuf_len = 0;
        return;
    }
    if (corrupt) {
        /* the data (non-code) byte positions of the COBS block structure */
        size_t data_pos[sizeof fbuf], n = 0, pos = 0;
        while (pos < fbuf_len - 1) {
            size_t code = fbuf[pos];
            for (i = pos + 1; i < pos + code && i < fbuf_len - 1; i++) {
                data_pos[n++] = i;
            }
            pos += code ? code : 1;
        }
        if (n) {
            size_t at = data_pos[(f_corrupted * 7u) % n];
            unsigned bit = (unsigned)(f_corrupted % 8u);
            fault_log("corrupted", f_counted);
            if ((fbuf[at] ^ (1u << bit)) == 0) {
                bit = (bit + 1u) % 8u;
            }
            fbuf[at] ^= (uint8_t)(1u << bit);
            f_corrupted++;
        }
    }
    for (i = 0; i < fbuf_len; i++) {
        out_put(fbuf[i]);
    }
    fbuf_len = 0;
}

static void uart_out_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (!faults_on) {
        out_put((uint8_t)value);
        return;
    }
    if (fbuf_len == sizeof fbuf) { /* not a frame of this protocol: pass it on */
        size_t i;
        for (i = 0; i < fbuf_len; i++) {
            out_put(fbuf[i]);
        }
        fbuf_len = 0;
    }
    fbuf[fbuf_len++] = (uint8_t)value;
    if (value == 0) {
        fault_frame_end();
    }
}

static void uart_xon_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xoff = 0;
}

static void uart_xoff_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xoff = 1;
}

static void pty_write_some(void)
{
    while (out_head != out_tail) {
        size_t start = out_tail % OUTBUF_SIZE;
        size_t n = out_head - out_tail;
        if (n > OUTBUF_SIZE - start) {
            n = OUTBUF_SIZE - start;
        }
        ssize_t w = write(pty_master, outbuf + start, n);
        if (w <= 0) {
            break; /* EAGAIN: nobody reading; keep it for later */
        }
        out_tail += (size_t)w;
    }
}

static void pty_pump(void)
{
    /* board -> host; when the host reads slower than the board sends (flat
     * out, 1 kHz telemetry), simulated time waits for it instead of losing
     * bytes: a real board never runs faster than real time */
    pty_write_some();
    while (out_head - out_tail > OUTBUF_SIZE / 2 && !g_stop) {
        struct pollfd pfd = {pty_master, POLLOUT, 0};
        poll(&pfd, 1, 50);
        pty_write_some();
        if (out_head - out_tail <= OUTBUF_SIZE / 4) {
            break;
        }
    }
    /* host -> board, while simavr's RX fifo has room */
    if (in_pos == in_len) {
        ssize_t r = read(pty_master, inbuf, sizeof inbuf);
        in_pos = 0;
        in_len = r > 0 ? (size_t)r : 0;
    }
    /* simavr drops bytes while the receiver is off (boot, reset): hold them */
    while (in_pos < in_len && !uart_xoff && (avr->data[R_UCSR0B] & (1u << 4))) {
        avr_raise_irq(uart_in, inbuf[in_pos++]);
    }
}

/* ---- pacing -------------------------------------------------------------- */

static int g_realtime;
static struct timespec wall0;
static avr_cycle_count_t cycle0;
#define PUMP_US 200

static double wall_since(const struct timespec *t0)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)(t.tv_sec - t0->tv_sec) + 1e-9 * (double)(t.tv_nsec - t0->tv_nsec);
}

/* --clock FILE: the board's clock for the host, two little-endian u64 in a
 * shared mapping: simulated cycles and cycles per second (written at each
 * pump, every PUMP_US of simulated time; 8-byte aligned stores do not tear). */
static volatile uint64_t *g_clock;

static int clock_open(const char *path)
{
    int fd = open(path, O_RDWR | O_CREAT | O_TRUNC, 0644);
    void *m;
    if (fd < 0 || ftruncate(fd, 2 * sizeof(uint64_t)) != 0) {
        fprintf(stderr, "simboard: cannot create %s: %s\n", path, strerror(errno));
        if (fd >= 0) close(fd);
        return -1;
    }
    m = mmap(NULL, 2 * sizeof(uint64_t), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    close(fd);
    if (m == MAP_FAILED) {
        fprintf(stderr, "simboard: cannot map %s: %s\n", path, strerror(errno));
        return -1;
    }
    g_clock = m;
    return 0;
}

static avr_cycle_count_t pump_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    if (g_clock) {
        g_clock[1] = a->frequency;
        g_clock[0] = a->cycle;
    }
    pty_pump();
    if (g_realtime) {
        double sim = (double)(a->cycle - cycle0) / (double)a->frequency;
        double ahead = sim - wall_since(&wall0);
        if (ahead > 0.0005) {
            struct timespec d;
            d.tv_sec = (time_t)ahead;
            d.tv_nsec = (long)((ahead - (double)d.tv_sec) * 1e9);
            nanosleep(&d, NULL);
        }
    }
    return when + avr_usec_to_cycles(a, PUMP_US);
}

/* ---- interrupt statistics (--isr-stats) ---------------------------------- */

static const char *const vec_names[26] = {
    "RESET", "INT0", "INT1", "PCINT0", "PCINT1", "PCINT2", "WDT", "TIMER2_COMPA",
    "TIMER2_COMPB", "TIMER2_OVF", "TIMER1_CAPT", "TIMER1_COMPA", "TIMER1_COMPB", "TIMER1_OVF",
    "TIMER0_COMPA", "TIMER0_COMPB", "TIMER0_OVF", "SPI_STC", "USART_RX", "USART_UDRE",
    "USART_TX", "ADC", "EE_READY", "ANALOG_COMP", "TWI", "SPM_READY"};
static int g_isr_stats;
static unsigned long long isr_count[26], isr_total[26], isr_max[26];
#define ISR_ENTRY_CYCLES 4 /* hardware: push PC and jump to the vector */

/* ---- virtual rig ---------------------------------------------------------- */

#ifdef HAVE_PLANT
static int g_rig;
static int g_l298n;
static plant g_plant;
static double g_plant_dt = 1e-4;
static avr_cycle_count_t plant_cycles;
static avr_irq_t *adc0_irq;
static FILE *truth_f;
static double truth_rate = 1000.0;
static double truth_next;
static unsigned long truth_rows;
static avr_cycle_count_t edge_gap = 640; /* shortest time between two edges of one encoder: 40 us, the firmware README guarantee */
static uint32_t cpr_motor, cpr_rotor; /* 0: the plant's defaults */

/* One encoder's edge generator. Each plant step, the count boundaries the
 * true angle crossed during the step are queued with their interpolated
 * times, shifted one plant step later (the edges lag the truth by one plant
 * step, 100 us by default); a cycle timer emits them in order, never two
 * closer than edge_gap cycles (later ones are delayed, counted in lagged). */
#define ENC_QUEUE 1024u
typedef struct {
    char port;          /* both lines on one port (pins.h) */
    uint8_t bit_a, bit_b;
    avr_irq_t *a, *b;
    double cpr;
    double c_prev;      /* continuous count at the previous plant step */
    int64_t emitted;    /* count the lines show */
    avr_cycle_count_t q_t[ENC_QUEUE];
    int8_t q_d[ENC_QUEUE];
    unsigned q_head, q_tail; /* q_head - q_tail events pending */
    int64_t backlog;    /* steps that did not fit in the queue */
    avr_cycle_count_t last_edge;
    int pending;        /* timer registered */
    unsigned long long edges, lagged, overflow;
} enc_gen;
static enc_gen enc[2];

/* x4 phase of a count: state A | B<<1 follows 0,1,3,2 forward (A leads B) */
static void enc_levels(int64_t c, int *a, int *b)
{
    static const int A[4] = {0, 1, 1, 0}, B[4] = {0, 0, 1, 1};
    int ph = (int)(((c % 4) + 4) % 4);
    *a = A[ph];
    *b = B[ph];
}

/* Drives the lines, and makes them the port's "external" input values:
 * simavr re-raises an input pin with PORT = 1 (pull-up) to 1 on every write
 * of its PORT register unless an external value is set. */
static void enc_drive(enc_gen *e, int a, int b)
{
    avr_ioport_external_t x;
    uint8_t mask = (uint8_t)((1u << e->bit_a) | (1u << e->bit_b));
    memset(&x, 0, sizeof x);
    x.name = (unsigned)e->port;
    x.mask = mask;
    x.value = (uint8_t)(((unsigned)a << e->bit_a) | ((unsigned)b << e->bit_b));
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(e->port), &x);
    avr_raise_irq(e->a, (uint32_t)a);
    avr_raise_irq(e->b, (uint32_t)b);
}

/* time of the next event, or 0 when none */
static avr_cycle_count_t enc_next(enc_gen *e)
{
    avr_cycle_count_t t, earliest = e->last_edge + edge_gap;
    if (e->q_head != e->q_tail) {
        t = e->q_t[e->q_tail % ENC_QUEUE];
    } else if (e->backlog) {
        t = earliest;
    } else {
        return 0;
    }
    if (t < earliest) {
        t = earliest;
        e->lagged++;
    }
    if (t <= avr->cycle) {
        t = avr->cycle + 1;
    }
    return t;
}

static avr_cycle_count_t enc_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    enc_gen *e = param;
    int d, la, lb;
    (void)a;
    if (e->q_head != e->q_tail) {
        d = e->q_d[e->q_tail % ENC_QUEUE];
        e->q_tail++;
    } else if (e->backlog) {
        d = e->backlog > 0 ? 1 : -1;
        e->backlog -= d;
    } else {
        e->pending = 0;
        return 0;
    }
    e->emitted += d;
    enc_levels(e->emitted, &la, &lb);
    enc_drive(e, la, lb);
    e->edges++;
    e->last_edge = when;
    when = enc_next(e);
    if (!when) {
        e->pending = 0;
    }
    return when;
}

static void enc_push(enc_gen *e, avr_cycle_count_t t, int d)
{
    if (e->q_head - e->q_tail >= ENC_QUEUE) {
        e->backlog += d;
        e->overflow++;
        return;
    }
    e->q_t[e->q_head % ENC_QUEUE] = t;
    e->q_d[e->q_head % ENC_QUEUE] = (int8_t)d;
    e->q_head++;
}

/* The plant moved the shaft from c_prev to c (counts) over the step that
 * ends now: queue the crossings, one step later. */
static void enc_update(enc_gen *e, double theta)
{
    double c0 = e->c_prev, c1 = theta / (2.0 * 3.14159265358979323846) * e->cpr;
    double k0 = floor(c0), k1 = floor(c1);
    avr_cycle_count_t t0 = avr->cycle; /* start of the one-step-late window */
    double k;
    if (k1 > k0) {
        for (k = k0 + 1.0; k <= k1; k += 1.0) {
            enc_push(e, t0 + (avr_cycle_count_t)((k - c0) / (c1 - c0) * (double)plant_cycles), +1);
        }
    } else if (k1 < k0) {
        for (k = k0; k > k1; k -= 1.0) {
            enc_push(e, t0 + (avr_cycle_count_t)((c0 - k) / (c0 - c1) * (double)plant_cycles), -1);
        }
    }
    e->c_prev = c1;
    if (!e->pending) {
        avr_cycle_count_t t = enc_next(e);
        if (t) {
            e->pending = 1;
            avr_cycle_timer_register(avr, t - avr->cycle, enc_timer, e);
        }
    }
}

static double pwm_duty(uint8_t tccr0a, uint8_t com_bit, uint8_t ocr, uint8_t port_bit)
{
    if (avr->data[R_TCCR0B] & 7u) {
        if (tccr0a & (1u << com_bit)) {
            return ((double)ocr + 1.0) / 256.0; /* fast PWM, non-inverting */
        }
    }
    return (avr->data[R_PORTD] & (1u << port_bit)) && (avr->data[R_DDRD] & (1u << port_bit)) ? 1.0 : 0.0;
}

static void read_inputs(plant_inputs *in)
{
    uint8_t t0a = avr->data[R_TCCR0A];
    uint8_t portd = avr->data[R_PORTD];
    uint8_t ddrd = avr->data[R_DDRD];
    double pwm_a = pwm_duty(t0a, 7, avr->data[R_OCR0A], PIN_MOTOR_FWD_BIT);
    int en = (portd & ddrd & (1u << PIN_MOTOR_EN_BIT)) != 0;
    memset(in, 0, sizeof *in);
    if (!g_l298n) { /* BTS7960: RPWM = OC0A, LPWM = OC0B, EN = D7 */
        in->duty_fwd = pwm_a;
        in->duty_rev = pwm_duty(t0a, 5, avr->data[R_OCR0B], PIN_MOTOR_REV_BIT);
        in->enable = en;
    } else { /* L298N: ENA = OC0A, IN1 = D7, IN2 = D5 */
        int in2 = (portd & ddrd & (1u << PIN_MOTOR_REV_BIT)) != 0;
        in->enable = 1;
        in->duty_fwd = (en && !in2) ? pwm_a : 0.0;
        in->duty_rev = (!en && in2) ? pwm_a : 0.0;
    }
    /* servo: Timer1 running with OC1A connected; OCR1A in 0.5 us ticks */
    if ((avr->data[R_TCCR1B] & 7u) && (avr->data[R_TCCR1A] & 0x80u)) {
        uint16_t ocr = (uint16_t)(avr->data[R_OCR1AL] | (avr->data[R_OCR1AH] << 8));
        in->servo_us = (double)ocr / (double)SERVO_TICKS_PER_US;
    } else {
        in->servo_us = 0.0;
    }
}

static void truth_row(const plant_outputs *o, const plant_inputs *in)
{
    fprintf(truth_f, "%.6f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%lld,%lld,%d,%.5f,%.5f,%.1f\n",
            o->t, o->theta_motor, o->theta_rotor2, o->theta_rotor1, o->w_motor, o->w_rotor2,
            o->w_rotor1, o->current, o->normal, o->force_v, (long long)o->count_motor,
            (long long)o->count_rotor1, o->stuck, in->duty_fwd, in->duty_rev, in->servo_us);
}

static avr_cycle_count_t plant_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    plant_inputs in;
    const plant_outputs *o;
    (void)a;
    (void)param;
    read_inputs(&in);
    if (plant_step(&g_plant, g_plant_dt, &in) != PLANT_OK) {
        fprintf(stderr, "simboard: plant_step failed at t=%.6f s\n", plant_out(&g_plant)->t);
        g_stop = 2;
        return 0;
    }
    o = plant_out(&g_plant);
    enc_update(&enc[0], o->theta_motor);
    enc_update(&enc[1], o->theta_rotor1);
    avr_raise_irq(adc0_irq, (uint32_t)(o->force_v * 1000.0 + 0.5));
    if (truth_f && o->t + 1e-12 >= truth_next) {
        truth_row(o, &in);
        truth_next += 1.0 / truth_rate;
        if (++truth_rows % 100u == 0) {
            fflush(truth_f);
        }
    }
    return when + plant_cycles;
}
#endif

/* ---- timers ---------------------------------------------------------------- */

/* The harness's cycle timers: at start, and again after every reset of the
 * MCU (watchdog), because avr_reset() cancels all cycle timers. The virtual
 * rig keeps its state across a reset of the board (as a real rig would);
 * encoder edges still queued are emitted at once. */
static void arm_timers(void)
{
    avr_cycle_timer_register_usec(avr, PUMP_US, pump_timer, NULL);
#ifdef HAVE_PLANT
    if (g_rig) {
        int i;
        for (i = 0; i < 2; i++) {
            enc[i].pending = 0;
            enc[i].last_edge = 0;
            while (enc[i].q_head != enc[i].q_tail) {
                enc[i].backlog += enc[i].q_d[enc[i].q_tail++ % ENC_QUEUE];
            }
            if (enc[i].backlog) {
                enc[i].pending = 1;
                avr_cycle_timer_register(avr, edge_gap, enc_timer, &enc[i]);
            }
        }
        avr_cycle_timer_register(avr, plant_cycles, plant_timer, NULL);
    }
#endif
}

/* ---- misc ---------------------------------------------------------------- */

static void logger(avr_t *a, const int level, const char *format, va_list ap)
{
    (void)a;
    if (level > (g_quiet ? LOG_ERROR : LOG_WARNING)) {
        return;
    }
    fputs("simavr: ", stderr);
    vfprintf(stderr, format, ap);
}

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void usage(FILE *f)
{
    fputs("usage: simboard [options] firmware.elf\n"
          "  --realtime        pace the simulation to the wall clock (default: flat out)\n"
          "  --link PATH       also make PATH a symlink to the pty (removed at exit)\n"
          "  --max-cycles N    stop (status 2) after N simulated cycles\n"
          "  --isr-stats       at exit, print per-vector interrupt counts and cycles on stderr\n"
          "  --pc-histogram F  at exit, write \"byte_address cycles\" per instruction to F (profiling)\n"
          "  --quiet           only errors on stderr\n"
          "  --eeprom FILE     EEPROM image: loaded at start when FILE exists, written at exit\n"
          "  --clock FILE      publish the simulated clock in FILE (u64 cycles, u64 cycles/s)\n"
          "  --drop-tx-frame-every N  link fault: do not send every N-th board frame\n"
          "  --corrupt-tx-every N     link fault: flip one bit in every N-th board frame\n"
          "  --drop-tx-byte-every N   link fault: lose one byte of every N-th board frame\n"
          "  --fault-msg ID    count only frames of packet id ID for the faults (0x82 telemetry)\n"
#ifdef HAVE_PLANT
          "  --rig             attach the virtual rig (hil/plant) to the firmware's pins\n"
          "  --effects FILE    real-world effects of the rig (INI, hil/plant/README.md)\n"
          "  --plant-dt S      plant step, s (default 1e-4)\n"
          "  --hbridge TYPE    bts7960 (default) or l298n: how the pins drive the motor\n"
          "  --edge-gap N      shortest time between two edges of one encoder, cycles (640 = 40 us)\n"
          "  --cpr-motor N     motor encoder counts/rev, x4 (plant default 2048)\n"
          "  --cpr-rotor N     rotor-1 encoder counts/rev, x4 (plant default 2048)\n"
          "  --truth FILE      CSV of the plant's true state (header line names the columns)\n"
          "  --truth-rate HZ   rows per simulated second (default 1000)\n"
#endif
          "stdout: one line \"PTY <path>\". exit: 0 signal, 2 max cycles, 3 crash, 1 error\n",
          f);
}

int main(int argc, char **argv)
{
    const char *path = NULL, *link_path = NULL, *pc_hist_path = NULL, *eeprom_path = NULL,
               *clock_path = NULL;
    unsigned long long max_cycles = 0;
#ifdef HAVE_PLANT
    const char *effects_path = NULL, *truth_path = NULL;
#endif
    int i;

    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--realtime")) {
            g_realtime = 1;
        } else if (!strcmp(a, "--link")) {
            if (++i >= argc) goto bad;
            link_path = argv[i];
        } else if (!strcmp(a, "--max-cycles")) {
            if (++i >= argc) goto bad;
            max_cycles = strtoull(argv[i], NULL, 0);
        } else if (!strcmp(a, "--isr-stats")) {
            g_isr_stats = 1;
        } else if (!strcmp(a, "--pc-histogram")) {
            if (++i >= argc) goto bad;
            pc_hist_path = argv[i];
        } else if (!strcmp(a, "--quiet")) {
            g_quiet = 1;
        } else if (!strcmp(a, "--clock")) {
            if (++i >= argc) goto bad;
            clock_path = argv[i];
        } else if (!strcmp(a, "--eeprom")) {
            if (++i >= argc) goto bad;
            eeprom_path = argv[i];
        } else if (!strcmp(a, "--drop-tx-frame-every") || !strcmp(a, "--corrupt-tx-every") ||
                   !strcmp(a, "--drop-tx-byte-every")) {
            unsigned long v;
            if (i + 1 >= argc) goto bad;
            v = strtoul(argv[i + 1], NULL, 0);
            if (v < 1) goto bad;
            if (!strcmp(a, "--drop-tx-frame-every")) fault_drop_every = v;
            else if (a[2] == 'c') fault_corrupt_every = v;
            else fault_byte_every = v;
            faults_on = 1;
            i++;
        } else if (!strcmp(a, "--fault-msg")) {
            unsigned long v;
            if (++i >= argc) goto bad;
            v = strtoul(argv[i], NULL, 0);
            if (v > 255) goto bad;
            fault_msg = (int)v;
#ifdef HAVE_PLANT
        } else if (!strcmp(a, "--rig")) {
            g_rig = 1;
        } else if (!strcmp(a, "--effects")) {
            if (++i >= argc) goto bad;
            effects_path = argv[i];
        } else if (!strcmp(a, "--plant-dt")) {
            if (++i >= argc) goto bad;
            g_plant_dt = strtod(argv[i], NULL);
            if (!(g_plant_dt >= 1e-6 && g_plant_dt <= 1e-2)) goto bad;
        } else if (!strcmp(a, "--hbridge")) {
            if (++i >= argc) goto bad;
            if (!strcmp(argv[i], "l298n")) g_l298n = 1;
            else if (strcmp(argv[i], "bts7960")) goto bad;
        } else if (!strcmp(a, "--edge-gap")) {
            if (++i >= argc) goto bad;
            edge_gap = strtoull(argv[i], NULL, 0);
            if (edge_gap < 1) goto bad;
        } else if (!strcmp(a, "--cpr-motor") || !strcmp(a, "--cpr-rotor")) {
            unsigned long v;
            if (i + 1 >= argc) goto bad;
            v = strtoul(argv[i + 1], NULL, 0);
            if (v < 4 || v > 1000000) goto bad;
            if (a[6] == 'm') cpr_motor = (uint32_t)v; else cpr_rotor = (uint32_t)v;
            i++;
        } else if (!strcmp(a, "--truth")) {
            if (++i >= argc) goto bad;
            truth_path = argv[i];
        } else if (!strcmp(a, "--truth-rate")) {
            if (++i >= argc) goto bad;
            truth_rate = strtod(argv[i], NULL);
            if (!(truth_rate > 0.0 && truth_rate <= 1e6)) goto bad;
#endif
        } else if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return RC_OK;
        } else if (a[0] == '-') {
            fprintf(stderr, "simboard: unknown option %s\n", a);
            goto bad;
        } else if (!path) {
            path = a;
        } else {
            goto bad;
        }
    }
    if (!path) goto bad;

    avr_global_logger_set(logger);
    avr_board b; /* the Uno: 16 MHz whatever the ELF says */
    int err = avr_board_load(&b, path, NULL, 16000000u, g_quiet);
    if (err == AVR_BOARD_ERR_ELF) {
        fprintf(stderr, "simboard: cannot read ELF %s\n", path);
        return RC_USAGE;
    }
    if (err == AVR_BOARD_ERR_MCU) {
        fprintf(stderr, "simboard: unknown MCU\n");
        return RC_USAGE;
    }
    avr = b.avr;
    avr->vcc = avr->avcc = avr->aref = 5000; /* mV: AVcc is the ADC reference */
    /* simavr's "strict level trigger" emulation polls INT0/INT1 every few
     * cycles while the pin is low, whatever the ISC mode: the firmware uses
     * any-edge mode, where it does not apply, and it made the simulation
     * 10-20x slower whenever a motor encoder line was low */
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);

    if (clock_path && clock_open(clock_path) != 0) {
        return RC_USAGE;
    }

    /* --eeprom: the image a real board keeps across power cycles (a missing
     * file is a blank EEPROM, 0xFF, as simavr starts with) */
    if (eeprom_path) {
        FILE *f = fopen(eeprom_path, "rb");
        if (f) {
            uint8_t ee[4096];
            size_t n = fread(ee, 1, sizeof ee, f);
            int more = fgetc(f) != EOF;
            fclose(f);
            if (n != (size_t)avr->e2end + 1u || more) {
                fprintf(stderr, "simboard: %s: %zu%s bytes, the EEPROM has %u\n", eeprom_path, n,
                        more ? "+" : "", (unsigned)avr->e2end + 1u);
                return RC_USAGE;
            }
            avr_eeprom_desc_t d = {.ee = ee, .offset = 0, .size = (uint32_t)n};
            avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
        } else if (errno != ENOENT) {
            fprintf(stderr, "simboard: cannot read %s: %s\n", eeprom_path, strerror(errno));
            return RC_USAGE;
        }
    }

#ifdef HAVE_PLANT
    if (g_rig) {
        plant_config cfg;
        char err[256];
        plant_config_defaults(&cfg);
        cfg.dt = g_plant_dt;
        if (cpr_motor) cfg.cpr_motor = cpr_motor;
        if (cpr_rotor) cfg.cpr_rotor1 = cpr_rotor;
        if (effects_path && plant_effects_load(effects_path, &cfg.fx, err, sizeof err) != 0) {
            fprintf(stderr, "simboard: %s\n", err);
            return RC_USAGE;
        }
        if (plant_init(&g_plant, &cfg, err, sizeof err) != PLANT_OK) {
            fprintf(stderr, "simboard: plant: %s\n", err);
            return RC_USAGE;
        }
        if (truth_path) {
            truth_f = fopen(truth_path, "w");
            if (!truth_f) {
                fprintf(stderr, "simboard: cannot write %s: %s\n", truth_path, strerror(errno));
                return RC_USAGE;
            }
            fputs("t_s,theta_motor_rad,theta_rotor2_rad,theta_rotor1_rad,w_motor_rad_s,"
                  "w_rotor2_rad_s,w_rotor1_rad_s,current_a,normal_n,force_v,count_motor,"
                  "count_rotor1,stuck,duty_fwd,duty_rev,servo_us\n",
                  truth_f);
        }
        plant_cycles = avr_usec_to_cycles(avr, (uint32_t)(g_plant_dt * 1e6 + 0.5));
        if (plant_cycles < 1) plant_cycles = 1;
        enc[0].a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(PIN_ENC_MOTOR_A_PORT), PIN_ENC_MOTOR_A_BIT);
        enc[0].b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(PIN_ENC_MOTOR_B_PORT), PIN_ENC_MOTOR_B_BIT);
        enc[1].a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(PIN_ENC_ROTOR_A_PORT), PIN_ENC_ROTOR_A_BIT);
        enc[1].b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(PIN_ENC_ROTOR_B_PORT), PIN_ENC_ROTOR_B_BIT);
        adc0_irq = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + PIN_FORCE_ADC);
        enc[0].port = PIN_ENC_MOTOR_A_PORT;
        enc[0].bit_a = PIN_ENC_MOTOR_A_BIT;
        enc[0].bit_b = PIN_ENC_MOTOR_B_BIT;
        enc[1].port = PIN_ENC_ROTOR_A_PORT;
        enc[1].bit_a = PIN_ENC_ROTOR_A_BIT;
        enc[1].bit_b = PIN_ENC_ROTOR_B_BIT;
        enc[0].cpr = (double)cfg.cpr_motor;
        enc[1].cpr = (double)cfg.cpr_rotor1;
        enc[0].c_prev = plant_out(&g_plant)->theta_motor / (2.0 * 3.14159265358979323846) * enc[0].cpr;
        enc[1].c_prev = plant_out(&g_plant)->theta_rotor1 / (2.0 * 3.14159265358979323846) * enc[1].cpr;
        for (i = 0; i < 2; i++) {
            int la, lb;
            enc[i].emitted = (int64_t)floor(enc[i].c_prev);
            enc_levels(enc[i].emitted, &la, &lb);
            enc_drive(&enc[i], la, lb);
        }
        avr_raise_irq(adc0_irq, (uint32_t)(plant_out(&g_plant)->force_v * 1000.0 + 0.5));
    }
#endif

    /* UART0 <-> pty */
    {
        struct termios tio;
        char name[256];
        avr_board_uart0(avr, uart_out_cb, NULL);
        uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                                uart_xon_cb, NULL);
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                                uart_xoff_cb, NULL);
        if (openpty(&pty_master, &pty_slave, name, NULL, NULL) != 0) {
            fprintf(stderr, "simboard: openpty: %s\n", strerror(errno));
            return RC_USAGE;
        }
        tcgetattr(pty_slave, &tio);
        cfmakeraw(&tio);
        tcsetattr(pty_slave, TCSANOW, &tio);
        fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
        /* the slave stays open here too: no EIO on the master between host sessions */
        if (link_path) {
            unlink(link_path);
            if (symlink(name, link_path) != 0) {
                fprintf(stderr, "simboard: symlink %s: %s\n", link_path, strerror(errno));
                return RC_USAGE;
            }
        }
        printf("PTY %s\n", name);
        fflush(stdout);
    }
    arm_timers();

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    /* a board left behind by a crashed host must not run flat out forever */
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() == 1) {
        g_stop = 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &wall0);
    cycle0 = avr->cycle;

    static const char *const stop_why[AVR_STOP_COUNT] = {
        [AVR_STOP_STACK] = "STACK OVERFLOW",
        [AVR_STOP_DONE] = "firmware stopped (sleep with interrupts off)",
        [AVR_STOP_CRASH] = "CRASHED",
        [AVR_STOP_CYCLES] = "max cycles reached",
    };
    const stack_watch *sw = &b.sw;
    int in_isr = 0, vec = 0;
    avr_cycle_count_t cli_start = 0, cli_max = 0;
    int seen_sei = 0;
    avr_cycle_count_t isr_start = 0;
    int rc = RC_OK;
    const char *why = "stopped by a signal";

    static unsigned long long *pc_hist;
    if (pc_hist_path) {
        pc_hist = calloc((size_t)avr->flashend + 1u, sizeof *pc_hist);
    }
    for (;;) {
        int reti = 0;
        avr_flashaddr_t pc_before = avr->pc;
        avr_cycle_count_t cyc_before = avr->cycle;
        if (g_isr_stats && in_isr && avr->pc + 1 < avr->flashend &&
            avr->flash[avr->pc] == 0x18 && avr->flash[avr->pc + 1] == 0x95) {
            reti = 1; /* RETI (0x9518) about to execute */
        }
        int state = avr_run(avr);
        if (pc_hist && pc_before <= avr->flashend) {
            pc_hist[pc_before] += (unsigned long long)(avr->cycle - cyc_before);
        }
        if (g_isr_stats) {
            if (reti) {
                unsigned long long d = (unsigned long long)(avr->cycle - isr_start) + ISR_ENTRY_CYCLES;
                isr_count[vec]++;
                isr_total[vec] += d;
                if (d > isr_max[vec]) isr_max[vec] = d;
                in_isr = 0;
            }
            if (!in_isr && avr->pc > 0 && avr->pc < 26u * 4u && (avr->pc & 3u) == 0) {
                in_isr = 1;
                vec = (int)(avr->pc / 4u);
                isr_start = avr->cycle;
                if (cli_start) { /* an interrupt ends a cli stretch (sei; sleep) */
                    if (avr->cycle - cli_start > cli_max) cli_max = avr->cycle - cli_start;
                    cli_start = 0;
                }
            }
            /* foreground stretches with interrupts disabled (not sleeping) */
            if (avr->sreg[S_I]) {
                seen_sei = 1; /* boot (before the first sei) does not count */
            }
            if (!in_isr && seen_sei && avr->state == cpu_Running) {
                if (!avr->sreg[S_I]) {
                    if (!cli_start) cli_start = cyc_before;
                } else if (cli_start) {
                    if (avr->cycle - cli_start > cli_max) cli_max = avr->cycle - cli_start;
                    cli_start = 0;
                }
            }
        }
        if (avr->pc == 0 && avr->cycle > 16) {
            fprintf(stderr, "simboard: firmware reset (watchdog or jump to 0) at %.6f s\n",
                    (double)avr->cycle / (double)avr->frequency);
            arm_timers();
            in_isr = 0;
        }
        int stop = avr_board_stopped(&b, state, max_cycles);
        if (stop) {
            rc = avr_board_stop_rc(stop);
            why = stop_why[stop];
            break;
        }
        if (g_stop) {
            if (g_stop == 2) {
                rc = RC_USAGE;
                why = "plant error";
            }
            break;
        }
    }
    pty_pump();
    if (rc != RC_OK || !g_quiet) {
        fprintf(stderr, "simboard: %s at pc=0x%05lx after %.3f s simulated (%.3f s wall)\n", why,
                (unsigned long)avr->pc, (double)avr->cycle / (double)avr->frequency,
                wall_since(&wall0));
    }
    if (faults_on) {
        fprintf(stderr, "simboard: link faults: %llu frames sent by the firmware, %llu counted, "
                "%llu dropped, %llu corrupted, %llu lost a byte\n", f_frames, f_counted, f_dropped,
                f_corrupted, f_bytes_lost);
    }
    if (!g_quiet) {
        fprintf(stderr, "simboard: stack peak %u bytes, %ld bytes free; uart bytes dropped %llu\n",
                (unsigned)((uint16_t)avr->ramend - sw->sp_min), (long)sw->sp_min - (long)sw->static_end + 1,
                out_dropped);
#ifdef HAVE_PLANT
        if (g_rig) {
            for (i = 0; i < 2; i++) {
                fprintf(stderr, "simboard: %s encoder: %llu edges, %llu delayed by the gap limit, "
                        "%llu queue overflows, count %lld\n", i ? "rotor" : "motor", enc[i].edges,
                        enc[i].lagged, enc[i].overflow, (long long)enc[i].emitted);
            }
        }
#endif
    }
    if (g_isr_stats) {
        double secs = (double)avr->cycle / (double)avr->frequency;
        fprintf(stderr, "isr: longest foreground stretch with interrupts disabled: %llu cycles\n",
                (unsigned long long)cli_max);
        fprintf(stderr, "isr: vector name count max_cycles mean_cycles cpu_percent\n");
        for (i = 1; i < 26; i++) {
            if (isr_count[i]) {
                fprintf(stderr, "isr: %d %s %llu %llu %.1f %.2f\n", i, vec_names[i], isr_count[i],
                        isr_max[i], (double)isr_total[i] / (double)isr_count[i],
                        100.0 * (double)isr_total[i] / ((double)avr->frequency * secs));
            }
        }
    }
#ifdef HAVE_PLANT
    if (truth_f) fclose(truth_f);
#endif
    if (eeprom_path) {
        static uint8_t ee[4096];
        avr_eeprom_desc_t d = {.ee = ee, .offset = 0, .size = (uint32_t)avr->e2end + 1u};
        char tmp[4096];
        FILE *f;
        /* simavr 1.6 answers this ioctl with -1 although it copied the data */
        if (d.size <= sizeof ee) avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
        else d.ee = NULL;
        snprintf(tmp, sizeof tmp, "%s.tmp", eeprom_path);
        f = fopen(tmp, "wb");
        if (!f || !d.ee || fwrite(d.ee, 1, d.size, f) != d.size || fclose(f) != 0 ||
            rename(tmp, eeprom_path) != 0) {
            fprintf(stderr, "simboard: cannot write %s: %s\n", eeprom_path, strerror(errno));
            if (rc == RC_OK) rc = RC_USAGE;
        }
    }
    if (pc_hist) {
        FILE *f = fopen(pc_hist_path, "w");
        if (f) {
            uint32_t a;
            for (a = 0; a <= avr->flashend; a++) {
                if (pc_hist[a]) fprintf(f, "%u %llu\n", (unsigned)a, pc_hist[a]);
            }
            fclose(f);
        }
    }
    if (link_path) unlink(link_path);
    avr_terminate(avr);
    return rc;

bad:
    usage(stderr);
    return RC_USAGE;
}
