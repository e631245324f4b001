/* Native steps per second on one core for every benchmark case. Prints one
 * line per case: case <model> <integrator> <law> h_us=<us> steps_per_s=<n> */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "bench_cases.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(void)
{
    static ss_model m;
    uint8_t mo, in, law;
    for (mo = 0; mo < BENCH_N_MODELS; mo++)
        for (in = 0; in < 2; in++)
            for (law = 0; law < BENCH_N_LAWS; law++) {
                uint32_t n = 1u << 14;
                double t = 0;
                int rc = bench_setup(&m, mo, law, in);
                printf("case %s %s %s", bench_model_names[mo], bench_integrator_names[in],
                       bench_law_names[law]);
                if (rc != SS_OK) {
                    printf(" error=%d\n", rc);
                    continue;
                }
                /* grow the batch until one run takes 0.2 s */
                for (;;) {
                    double t0 = now();
                    ss_model_run(&m, n);
                    t = now() - t0;
                    if (t > 0.2 || n >= (1u << 30))
                        break;
                    n *= 2;
                }
                printf(" h_us=%.0f steps_per_s=%.0f w_end=%.3f stuck_end=%d\n", (double)m.h * 1e6,
                       (double)n / t, (double)m.x[SS_X_W(&m, m.n - 1)], m.stuck);
            }
    return 0;
}
