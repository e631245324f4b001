/* The checker: a reference model of the protocol (protocol.h,
 * firmware/README.md) and the safety rules, fed with what the firmware reads
 * and sends (hal.c) and with its state around every frame and control step.
 * Any violation: chk_fail, which prints what was wrong and aborts. */
#ifndef FUZZ_CHECKER_H
#define FUZZ_CHECKER_H
#include <stddef.h>
#include <stdint.h>

/* After boot (state reset, parameters loaded from hal_eeprom): checks the
 * boot state and starts checking with MCUSR = mcusr before boot. */
void chk_boot(uint8_t mcusr);
/* Stops checking (the harness's unchecked setup); chk_end also finishes
 * what is pending. */
void chk_disarm(void);
void chk_end(void);

/* From hal.c: a byte the firmware read, a frame it queued (all its bytes,
 * delimiters included), an ADC sample it took. */
void chk_rx(uint8_t c);
void chk_tx(const uint8_t *f, size_t n);
void chk_adc(uint16_t v);

/* Around each proto_poll and each control tick (control_step and
 * telemetry_step), at board time now_ms. */
void chk_poll_begin(uint32_t now_ms);
void chk_poll_end(void);
void chk_step_begin(uint32_t now_ms);
void chk_step_end(void);

void chk_fail(const char *fmt, ...) __attribute__((noreturn, format(printf, 1, 2)));
#endif
