/* What the libsimavr harnesses (simavr_run, simboard) share: load a firmware
 * ELF into a new MCU, hook UART0, and the run loop's exit conditions. Each
 * harness keeps its own options, messages and extra per-step work. */
#ifndef HIL_AVR_BOARD_H
#define HIL_AVR_BOARD_H

#include <stdint.h>
#include <string.h>

#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>

#include "stack_watch.h"

enum { RC_OK = 0, RC_USAGE = 1, RC_TIMEOUT = 2, RC_CRASH = 3 };

typedef struct {
    avr_t *avr;
    elf_firmware_t fw;
    const char *mcu; /* the MCU made */
    stack_watch sw;
} avr_board;

/* avr_board_load's errors: the caller words the message */
enum { AVR_BOARD_ERR_ELF = 1, AVR_BOARD_ERR_MCU = 2 };

/* Replaces avr_callback_sleep_raw: no pacing to real time. The cycle counter
 * still advances by the slept cycles (done by the run loop). */
static inline void avr_board_sleep_noop(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

/* Reads the ELF at path and makes, initialises and loads the MCU. mcu: NULL
 * for the ELF's, else atmega328p. freq: 0 for the ELF's, else 16 MHz; a given
 * one wins over the ELF's. quiet: simavr logs errors only. Returns 0 or an
 * AVR_BOARD_ERR_* (b->fw read, b->mcu set for ERR_MCU). */
static inline int avr_board_load(avr_board *b, const char *path, const char *mcu, uint32_t freq,
                                 int quiet)
{
    memset(b, 0, sizeof *b);
    if (elf_read_firmware(path, &b->fw) != 0) {
        return AVR_BOARD_ERR_ELF;
    }
    if (!mcu) {
        mcu = b->fw.mmcu[0] ? b->fw.mmcu : "atmega328p";
    }
    if (!freq) {
        freq = b->fw.frequency ? b->fw.frequency : 16000000u;
    }
    b->mcu = mcu;
    b->avr = avr_make_mcu_by_name(mcu);
    if (!b->avr) {
        return AVR_BOARD_ERR_MCU;
    }
    avr_init(b->avr);
    b->avr->log = quiet ? LOG_ERROR : LOG_WARNING;
    b->avr->frequency = freq;
    avr_load_firmware(b->avr, &b->fw);
    b->avr->frequency = freq; /* the ELF's value must not override the caller's */
    b->avr->sleep = avr_board_sleep_noop;
    /* the stack must stay above .data + .bss (no heap); RAM starts at 0x100
     * on the ATmega48..328 family */
    stack_watch_init(&b->sw, b->avr, 0x100u + b->fw.datasize + b->fw.bsssize);
    return 0;
}

/* UART0 output to out_cb; no simavr console echo, no poll pacing. Returns the
 * output IRQ, or NULL when the MCU has no UART0 (nothing hooked then). */
static inline avr_irq_t *avr_board_uart0(avr_t *avr, avr_irq_notify_t out_cb, void *param)
{
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_t *tx = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
    if (tx) {
        avr_irq_register_notify(tx, out_cb, param);
    }
    return tx;
}

/* Why a run stops, in the order checked after each avr_run() step. */
enum {
    AVR_STOP_NONE = 0,
    AVR_STOP_STACK,  /* stack overflow: RC_CRASH */
    AVR_STOP_DONE,   /* slept with interrupts off: RC_OK */
    AVR_STOP_CRASH,  /* simavr's cpu_Crashed: RC_CRASH */
    AVR_STOP_CYCLES, /* max_cycles (0: no limit) reached: RC_TIMEOUT */
    AVR_STOP_COUNT
};

/* Call after every avr_run(avr) with its result: AVR_STOP_NONE to go on. */
static inline int avr_board_stopped(avr_board *b, int state, uint64_t max_cycles)
{
    if (stack_watch_step(&b->sw, b->avr)) return AVR_STOP_STACK;
    if (state == cpu_Done) return AVR_STOP_DONE;
    if (state == cpu_Crashed) return AVR_STOP_CRASH;
    if (max_cycles && b->avr->cycle >= max_cycles) return AVR_STOP_CYCLES;
    return AVR_STOP_NONE;
}

static inline int avr_board_stop_rc(int stop)
{
    return stop == AVR_STOP_CYCLES ? RC_TIMEOUT
         : stop == AVR_STOP_STACK || stop == AVR_STOP_CRASH ? RC_CRASH : RC_OK;
}

#endif
