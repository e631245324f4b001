/* Two x4 quadrature encoders: motor on INT0/INT1 (PD2/PD3), rotor 1 on
 * PCINT9/PCINT10 (PC1/PC2). Every edge is counted and timestamped (Timer1,
 * 0.5 us); speed comes from the time between edges, not counts per period. */
#ifndef FW_ENCODER_H
#define FW_ENCODER_H
#include <stdint.h>

enum { ENC_MOTOR = 0, ENC_ROTOR = 1, ENC_N = 2 };

/* What the foreground gets: count extended to 32 bits, last edge time. */
typedef struct {
    int32_t count;  /* x4 counts */
    uint32_t t;     /* timestamp of the last edge, 0.5 us ticks: valid when the
                       count changed in the last 2.5 s (older edges alias) */
    uint8_t errors; /* impossible transitions (both lines changed), wraps */
} enc_raw;

/* What the interrupts keep (small, so the ISRs stay short). */
typedef struct {
    int16_t count;  /* wraps; extended by encoder_read */
    uint16_t t_lo;  /* TCNT1 at the last edge */
    uint8_t t_ovf;  /* Timer1 overflows (mod 256) at the last edge */
    uint8_t prev;   /* last A|B<<1 state */
    uint8_t errors;
} enc_isr;

extern volatile enc_isr g_enc[ENC_N];

void encoder_init(void);
/* Consistent copy of one encoder's state (call at least every 16k edges). */
void encoder_read(uint8_t i, enc_raw *out);
#endif
