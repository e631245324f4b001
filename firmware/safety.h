/* Watchdog, host-silence timeout, over-speed cutoff (rig image), reset cause. */
#ifndef FW_SAFETY_H
#define FW_SAFETY_H
#include <stdint.h>

#include "config.h"

/* fw_reset bits from MCUSR, saved before main (MCUSR is then cleared). */
uint8_t safety_reset_cause(void);
void safety_init(void);
/* A valid command arrived: restarts the timeout. (FW_F_TIMEOUT stays set
 * until a command that sets the actuators: duty, speed, force, mode, stop.) */
void safety_host_alive(uint32_t now_ms);
/* 1 when no command came for longer than TIMEOUT_MS. */
uint8_t safety_host_silent(uint32_t now_ms);
#if !FW_BUILD_HIL
/* Called by each control step after the measurements: trips (motor off,
 * brake released) on over-speed or host timeout; returns 1 while tripped or
 * right after tripping, with the outputs already off. */
uint8_t safety_check(uint32_t now_ms);
#endif
/* Clears the over-speed and timeout trips (FW_CMD_STOP, SET_MODE idle). */
void safety_clear(void);
/* Clears the timeout trip (a new set-point: the host is in control again). */
void safety_clear_timeout(void);
#endif
