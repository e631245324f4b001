#include "telemetry.h"

#include "config.h"
#include "protocol.h"
#include "protocol_io.h"
#include "state.h"
#include "uart.h"

void telemetry_step(void)
{
    fw_telemetry t;
    if (!g.streaming) {
        return;
    }
    if (++g.stream_cnt < g.stream_div) {
        return;
    }
    g.stream_cnt = 0;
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
    if (!proto_queue(FW_MSG_TELEMETRY, g.tlm_seq, &t, sizeof t, TX_REPLY_RESERVE)) {
        g.tx_dropped++;
        g.since_frame |= FW_F_TX_DROP;
        return;
    }
    g.tlm_seq++;
    g.since_frame = 0;
}
