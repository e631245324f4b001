#include "state.h"

#include "protocol.h"

fw_state g;

uint16_t state_flags(void)
{
    uint16_t f = (uint16_t)(g.flags | g.since_frame);
    if (g.streaming) f |= FW_F_STREAMING;
#if !FW_BUILD_HIL
    if (g.speed_loop) f |= FW_F_SPEED_LOOP;
    if (g.force_loop) f |= FW_F_FORCE_LOOP;
    if (g.saturated) f |= FW_F_SATURATED;
#endif
    return f;
}
