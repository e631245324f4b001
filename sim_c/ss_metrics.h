/* Streaming stick-slip metrics in constant memory, cheap enough for the board.
 *
 * Feed one speed sample per step (after the transient). Severity is the usual
 * (w_max - w_min) / (2 w_mean); the period comes from upward crossings of the
 * running mean, with hysteresis so that noise and sticking plateaus do not
 * count as crossings.
 */
#ifndef SS_METRICS_H
#define SS_METRICS_H

#include "ss_config.h"

typedef struct {
    ss_real stick_threshold; /* |w| below this counts as stuck, rad/s */
    ss_real hysteresis;      /* crossing band, fraction of (w_max - w_min) */
    ss_real hyst_min;        /* smallest crossing band, rad/s */
    uint32_t n;              /* samples */
    uint32_t n_stick;        /* samples with |w| < stick_threshold */
    ss_real w_min, w_max;
    ss_real sum, sum_c;      /* Kahan-compensated sum of w */
    uint8_t above;           /* side of the mean band last seen: 0 none, 1 below, 2 above */
    uint32_t n_up;           /* upward crossings seen */
    uint32_t n_cross;        /* upward crossings used (all but the first) */
    uint32_t first_cross;    /* sample index of the first and the last upward crossing */
    uint32_t last_cross;
} ss_metrics;

void ss_metrics_init(ss_metrics *m, ss_real stick_threshold);
void ss_metrics_add(ss_metrics *m, ss_real w);

ss_real ss_metrics_mean(const ss_metrics *m);
/* (w_max - w_min) / (2 w_mean); negative when the mean is not positive. */
ss_real ss_metrics_severity(const ss_metrics *m);
ss_real ss_metrics_stick_fraction(const ss_metrics *m);
/* Mean period in samples between upward crossings; 0 with fewer than two. */
ss_real ss_metrics_period_samples(const ss_metrics *m);
/* Half the peak-to-peak speed, rad/s. */
ss_real ss_metrics_amplitude(const ss_metrics *m);

#endif
