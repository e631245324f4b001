/* HIL image only: one sim_c model stepped on Timer1 (CTC, clk/8, 2 MHz) in
 * the foreground, its inputs from the host's commands, its synthesized
 * sensors and state as telemetry (protocol.h, "HIL image"). */
#ifndef FW_HIL_H
#define FW_HIL_H
#include <stdint.h>

/* Boot configuration: rig model, 1000 Hz, paused, inputs zero. */
void hil_init(void);
/* A step tick is waiting (only while running). Interrupts off. */
uint8_t hil_due(void);
/* One model step, its telemetry frame when due, the pause at the target. */
void hil_step(void);
/* Host-silence timeout: zeroes the inputs (FW_F_TIMEOUT). */
void hil_safety(uint32_t now_ms);
/* Step rate now, Hz (the stream rate must divide it). */
uint16_t hil_rate_hz(void);
/* Telemetry restarts its x chunk at x[0] (STREAM on). */
void hil_stream_restart(void);
/* SET_MODE: IDLE pauses and zeroes the inputs. */
void hil_mode_idle(void);
/* Inputs zero (STOP). */
void hil_inputs_off(void);
/* Running: EEPROM writes would stall the steps. */
uint8_t hil_running(void);
/* Commands of the HIL image with model inputs or HIL payloads (SET_DUTY,
 * SET_SPEED, SET_FORCE, HIL_CONFIG, HIL_RUN, HIL_STATE); the payload length
 * is already checked. */
void hil_command(uint8_t id, uint8_t seq, const uint8_t *pl);
/* After each received frame: completes an accepted HIL_CONFIG (builds the
 * model, ACKs), outside the protocol's stack frames. */
void hil_after_command(void);
#endif
