/* Telemetry frames at the configured rate; never blocks: a frame that does
 * not fit in the TX ring (keeping room for replies) is dropped and counted
 * (fw_status.tx_dropped, FW_F_TX_DROP in the next frame). */
#ifndef FW_TELEMETRY_H
#define FW_TELEMETRY_H
#include <stdint.h>

#include "config.h"

/* Called once per step: 1 when this step's frame is due. */
uint8_t telemetry_due(void);
/* Queues one frame (id FW_MSG_*TELEMETRY) or counts it as dropped. */
void telemetry_send(uint8_t id, const void *frame, uint8_t n);
#if !FW_BUILD_HIL
/* The rig image's fw_telemetry of this control step, when due. */
void telemetry_step(void);
#endif
#endif
