#include "safety.h"

#include <avr/io.h>
#include <avr/wdt.h>
#include <math.h>

#include "config.h"
#include "params.h"
#include "state.h"
#if !FW_BUILD_HIL
#include "control.h"
#endif

static uint8_t mcusr_copy __attribute__((section(".noinit")));

/* Runs before main: save and clear MCUSR, stop a watchdog left running by a
 * watchdog reset (it stays enabled across the reset). */
#ifdef __AVR__ /* natively (tests/fuzz) an ordinary function, called by the harness */
void safety_early(void) __attribute__((naked, used, section(".init3")));
#endif
void safety_early(void)
{
    mcusr_copy = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

uint8_t safety_reset_cause(void)
{
    uint8_t r = 0;
    if (mcusr_copy & (1u << PORF)) r |= FW_RESET_POWER_ON;
    if (mcusr_copy & (1u << EXTRF)) r |= FW_RESET_EXTERNAL;
    if (mcusr_copy & (1u << BORF)) r |= FW_RESET_BROWN_OUT;
    if (mcusr_copy & (1u << WDRF)) r |= FW_RESET_WATCHDOG;
    return r;
}

void safety_init(void)
{
    wdt_enable(FW_WDT_PERIOD);
}

void safety_host_alive(uint32_t now_ms)
{
    g.last_cmd_ms = now_ms;
}

void safety_clear(void)
{
    g.flags &= (uint16_t) ~(FW_F_OVERSPEED | FW_F_TIMEOUT);
}

void safety_clear_timeout(void)
{
    g.flags &= (uint16_t)~FW_F_TIMEOUT;
}

uint8_t safety_host_silent(uint32_t now_ms)
{
    return (uint32_t)(now_ms - g.last_cmd_ms) > (uint32_t)P(TIMEOUT_MS);
}

#if !FW_BUILD_HIL
static uint8_t active(void)
{
    return g.duty_cmd != 0 || g.speed_loop || g.force_loop || g.duty != 0;
}

uint8_t safety_check(uint32_t now_ms)
{
    const float lim = P(OVERSPEED_RPM) * (6.2831853f / 60.0f);
    if (fabsf(g.w[ENC_MOTOR]) > lim || fabsf(g.w[ENC_ROTOR]) > lim) {
        if (!(g.flags & FW_F_OVERSPEED)) {
            g.flags |= FW_F_OVERSPEED;
            control_all_off();
        }
    }
    if (active() && safety_host_silent(now_ms)) {
        g.flags |= FW_F_TIMEOUT;
        control_all_off();
    }
    if (g.flags & FW_F_OVERSPEED) {
        if (active()) {
            control_all_off();
        }
        return 1;
    }
    return 0;
}
#endif
