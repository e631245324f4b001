/* sim_c: the torsion/friction model of the stick-slip toolkit. One header for
 * users (firmware, tests, the host binding). Portable C99: no heap, no I/O. */
#ifndef SIM_H
#define SIM_H

#include "ss_config.h"
#include "ss_error.h"
#include "ss_friction.h"
#include "ss_model.h"
#include "ss_params.h"
#include "ss_metrics.h"
#include "ss_speed_pi.h"

#endif
