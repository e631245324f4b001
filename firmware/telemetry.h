/* fw_telemetry frames at the configured rate; never blocks: a frame that
 * does not fit in the TX ring (keeping room for replies) is dropped and
 * counted (fw_status.tx_dropped, FW_F_TX_DROP in the next frame). */
#ifndef FW_TELEMETRY_H
#define FW_TELEMETRY_H
void telemetry_step(void);
#endif
