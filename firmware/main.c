/* Firmware of the torsional stick-slip test rig (ATmega328P, 16 MHz).
 *
 * Rig image: on each 1 kHz Timer2 tick one control step (float) and, when
 * streaming, one telemetry frame. HIL image (FW_BUILD_HIL): on each Timer1
 * tick one sim_c model step (hil.c); Timer2 is only the ms clock. In between,
 * received frames are answered; otherwise the CPU sleeps (idle) until the
 * next interrupt. Interrupts only move bytes, count edges and tick clocks. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <string.h>

#include "config.h"
#include "params.h"
#include "protocol.h"
#include "protocol_io.h"
#include "safety.h"
#include "state.h"
#include "telemetry.h"
#include "timebase.h"
#include "uart.h"
#if FW_BUILD_HIL
#include "hil.h"
#else
#include "control.h"
#include "encoder.h"
#include "force.h"
#include "motor.h"
#endif

#if FW_BUILD_HIL
static void loop(void)
{
    for (;;) {
        uint8_t ms_tick, step;
        cli(); /* hil_due reads the ISR's 16-bit tick count */
        ms_tick = g_tick_flag;
        step = hil_due();
        if (!ms_tick && !step && !uart_rx_pending()) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
            continue;
        }
        g_tick_flag = 0;
        sei();
        wdt_reset();
        if (step) {
            hil_step();
        }
        if (ms_tick) {
            uint32_t now = ms_now();
            hil_safety(now);
            proto_tick(now);
        }
        if (uart_rx_pending()) {
            proto_poll(ms_now());
            hil_after_command();
        }
    }
}
#else
static void loop(void)
{
    uint32_t last_ms = ms_now();

    for (;;) {
        uint8_t tick;
        /* the wake-up path stays short: most wake-ups are TX and encoder
         * interrupts with nothing for the foreground to do */
        cli();
        tick = g_tick_flag;
        if (!tick && !uart_rx_pending()) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
            continue;
        }
        g_tick_flag = 0;
        sei();
        wdt_reset();
        if (tick) {
            uint32_t now = ms_now();
#ifdef FW_TEST_WDT_HANG /* test build only: hang once at FW_TEST_WDT_HANG ms, the watchdog
                           must reset */
            {
                static uint8_t hung __attribute__((section(".noinit")));
                if (now == (uint32_t)FW_TEST_WDT_HANG && hung != 0xA5u) {
                    hung = 0xA5u;
                    for (;;) {
                    }
                }
            }
#endif
            uint32_t t0, cyc;
            if ((uint32_t)(now - last_ms) > 1u) {
                uint32_t missed = now - last_ms - 1u;
                g.overruns = (uint16_t)(g.overruns + (missed > 0xFFFFu ? 0xFFFFu : missed));
                g.since_frame |= FW_F_OVERRUN;
            }
            last_ms = now;
            proto_tick(now);
            t0 = ts_now();
            g.t_step_us = now * 1000u; /* the step's tick time: fixed step */
            g.steps++;
            control_step(now);
            telemetry_step();
            cyc = (ts_now() - t0) * 8u; /* 0.5 us ticks -> cycles */
            if (cyc > g.worst_step_cycles) {
                g.worst_step_cycles = (uint16_t)(cyc > 0xFFFFu ? 0xFFFFu : cyc);
            }
        }
        if (uart_rx_pending()) {
            proto_poll(last_ms);
        }
    }
}
#endif

int main(void)
{
    memset(&g, 0, sizeof g);
    g.reset_cause = safety_reset_cause();
    if (params_load()) {
        g.flags |= FW_F_EEPROM_DEFAULTS;
    }
    g.mode = FW_MODE_IDLE;
    g.stream_div = 1;
#if FW_BUILD_HIL
    hil_init();
#else
    g.servo_us = control_release_us();
    motor_init();
    timebase_servo_init(g.servo_us);
    encoder_init();
    force_init();
    control_init();
    control_all_off();
#endif
    timebase_init();
    uart_init();
    safety_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    g.last_cmd_ms = ms_now();
    loop();
}
