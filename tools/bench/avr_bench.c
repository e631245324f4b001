/* Cycles per model step on the ATmega328P, counted by Timer1 at the CPU clock
 * (cycle-exact under simavr). Prints one line per case:
 *   case <model> <integrator> <law> h=<s> mean=<cycles> worst=<cycles> steps=<n>
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include "bench_cases.h"

#define STEPS 3000u

static void uart_init(void)
{
    UCSR0A = _BV(U2X0); /* U2X before UBRR0L: simavr latches the baud rate there */
    UBRR0H = 0;
    UBRR0L = 1; /* 1 Mbaud at 16 MHz */
    UCSR0B = _BV(TXEN0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
}

static void put(char c)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = c;
}

static void puts_(const char *s)
{
    while (*s)
        put(*s++);
}

static void putu(uint32_t v)
{
    char b[11];
    uint8_t i = 0;
    do {
        b[i++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (i)
        put(b[--i]);
}

/* Cycles of one step: Timer1 counts every CPU cycle from 0; one overflow
 * adds 65536 (a step is far shorter than two). */
static uint32_t timed_step(ss_model *m)
{
    uint16_t t1;
    TCNT1 = 0;
    TIFR1 = _BV(TOV1);
    ss_model_step(m);
    t1 = TCNT1;
    return (uint32_t)t1 + ((TIFR1 & _BV(TOV1)) ? 65536ul : 0);
}

static ss_model model;

int main(void)
{
    uint8_t mo, law, in;
    uart_init();
    TCCR1A = 0;
    TCCR1B = _BV(CS10); /* no prescaler */
    puts_("avr_bench start\n");
    for (mo = 0; mo < BENCH_N_MODELS; mo++)
        for (in = 0; in < 2; in++)
            for (law = 0; law < BENCH_N_LAWS; law++) {
                uint32_t worst = 0, sum = 0, overhead = 0xffffffffu;
                uint16_t i;
                int rc = bench_setup(&model, mo, law, in);
                puts_("case ");
                puts_(bench_model_names[mo]);
                put(' ');
                puts_(bench_integrator_names[in]);
                put(' ');
                puts_(bench_law_names[law]);
                if (rc != SS_OK) {
                    puts_(" error=");
                    putu((uint32_t)rc);
                    put('\n');
                    continue;
                }
                /* timing overhead: the same writes and reads around nothing */
                for (i = 0; i < 8; i++) {
                    uint16_t t1;
                    TCNT1 = 0;
                    TIFR1 = _BV(TOV1);
                    t1 = TCNT1;
                    if (t1 < overhead)
                        overhead = t1;
                }
                for (i = 0; i < STEPS; i++) {
                    uint32_t c = timed_step(&model) - overhead;
                    sum += c;
                    if (c > worst)
                        worst = c;
                }
                puts_(" h_us=");
                putu((uint32_t)(model.h * 1e6f + 0.5f));
                puts_(" mean=");
                putu(sum / STEPS);
                puts_(" worst=");
                putu(worst);
                puts_(" steps=");
                putu(STEPS);
                puts_(" stuck_end=");
                putu(model.stuck);
                put('\n');
            }
    puts_("avr_bench done\n");
    while (!(UCSR0A & _BV(TXC0)))
        ;
    cli();
    sleep_enable();
    sleep_cpu();
    return 0;
}
