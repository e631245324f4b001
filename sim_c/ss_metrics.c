#include "ss_metrics.h"

void ss_metrics_init(ss_metrics *m, ss_real stick_threshold)
{
    m->stick_threshold = stick_threshold;
    m->hysteresis = (ss_real)0.1;
    m->hyst_min = stick_threshold;
    m->n = 0;
    m->n_stick = 0;
    m->w_min = 0;
    m->w_max = 0;
    m->sum = 0;
    m->sum_c = 0;
    m->above = 0;
    m->n_up = 0;
    m->n_cross = 0;
    m->first_cross = 0;
    m->last_cross = 0;
}

void ss_metrics_add(ss_metrics *m, ss_real w)
{
    ss_real y, t, mean, band;
    if (m->n == 0 || w < m->w_min)
        m->w_min = w;
    if (m->n == 0 || w > m->w_max)
        m->w_max = w;
    /* Kahan summation: a float sum of 10^6 samples would lose the mean. */
    y = w - m->sum_c;
    t = m->sum + y;
    m->sum_c = (t - m->sum) - y;
    m->sum = t;
    m->n++;
    if (w < m->stick_threshold && w > -m->stick_threshold)
        m->n_stick++;

    mean = m->sum / (ss_real)m->n;
    band = m->hysteresis * (m->w_max - m->w_min);
    if (band < m->hyst_min)
        band = m->hyst_min;
    if (w < mean - band) {
        m->above = 1;
    } else if (w > mean + band) {
        /* the first upward crossing is skipped: the running mean and the
         * band are still settling during the first cycle */
        if (m->above == 1 && m->n_up++ > 0) {
            if (m->n_cross == 0)
                m->first_cross = m->n;
            m->last_cross = m->n;
            m->n_cross++;
        }
        m->above = 2;
    }
}

ss_real ss_metrics_mean(const ss_metrics *m)
{
    return m->n ? m->sum / (ss_real)m->n : 0;
}

ss_real ss_metrics_severity(const ss_metrics *m)
{
    ss_real mean = ss_metrics_mean(m);
    if (!(mean > 0))
        return -1;
    return (m->w_max - m->w_min) / (2 * mean);
}

ss_real ss_metrics_stick_fraction(const ss_metrics *m)
{
    return m->n ? (ss_real)m->n_stick / (ss_real)m->n : 0;
}

ss_real ss_metrics_period_samples(const ss_metrics *m)
{
    if (m->n_cross < 2)
        return 0;
    return (ss_real)(m->last_cross - m->first_cross) / (ss_real)(m->n_cross - 1);
}

ss_real ss_metrics_amplitude(const ss_metrics *m)
{
    return (ss_real)0.5 * (m->w_max - m->w_min);
}
