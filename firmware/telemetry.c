#include "telemetry.h"

#include "config.h"
#include "protocol.h"
#include "protocol_io.h"
#include "state.h"
#include "uart.h"

uint8_t telemetry_due(void)
{
    if (!g.streaming || ++g.stream_cnt < g.stream_div) {
        return 0;
    }
    g.stream_cnt = 0;
    return 1;
}

void telemetry_send(uint8_t id, const void *frame, uint8_t n)
{
    if (!proto_queue(id, g.tlm_seq, frame, n, TX_REPLY_RESERVE)) {
        g.tx_dropped++;
        g.since_frame |= FW_F_TX_DROP;
        return;
    }
    g.tlm_seq++;
    g.since_frame = 0;
}

#if !FW_BUILD_HIL
void telemetry_step(void)
{
    fw_telemetry t;
    if (!telemetry_due()) {
        return;
    }
    t.step = g.steps;
    t.t_us = g.t_step_us;
    t.count_motor = g.count[ENC_MOTOR];
    t.count_rotor = g.count[ENC_ROTOR];
    t.w_motor = g.w[ENC_MOTOR];
    t.w_rotor = g.w[ENC_ROTOR];
    t.force = g.force;
    t.duty = g.duty;
    t.servo_us = g.servo_us;
    t.flags = state_flags();
    telemetry_send(FW_MSG_TELEMETRY, &t, sizeof t);
}
#endif
