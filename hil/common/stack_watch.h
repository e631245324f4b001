/* Stack-overflow watch for libsimavr harnesses (simavr_run, simboard): after
 * every avr_run() step, track the lowest stack pointer and report when it
 * reaches the end of .data+.bss. */
#ifndef HIL_STACK_WATCH_H
#define HIL_STACK_WATCH_H

#include <stdint.h>
#include <sim_avr.h>


typedef struct {
    uint32_t static_end; /* first address above .data+.bss */
    uint16_t sp_min;     /* lowest stack pointer seen */
    uint8_t sph_prev;
    int settle;
} stack_watch;

static inline void stack_watch_init(stack_watch *w, const avr_t *avr, uint32_t static_end)
{
    w->static_end = static_end;
    w->sp_min = 0xFFFF;
    w->sph_prev = avr->data[R_SPH];
    w->settle = 0;
}

/* 1 when the stack pointer went below the end of .data+.bss. SP changes by
 * two 8-bit writes (SPH, then SREG, then SPL in avr-gcc prologues): after an
 * SPH change, let it settle for a few instructions before sampling, to skip
 * the half-written values. */
static inline int stack_watch_step(stack_watch *w, const avr_t *avr)
{
    if (avr->data[R_SPH] != w->sph_prev) {
        w->sph_prev = avr->data[R_SPH];
        w->settle = 3;
    } else if (w->settle) {
        w->settle--;
    } else {
        uint16_t sp = (uint16_t)(avr->data[R_SPL] | (w->sph_prev << 8));
        if (sp < w->sp_min) {
            w->sp_min = sp;
            if (sp < w->static_end)
                return 1;
        }
    }
    return 0;
}

#endif
