/* ns per plant_step: all effects off, and every effect on (defaults). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "plant.h"

static plant g_p;

static double bench(int all_on)
{
    plant_config c;
    plant_inputs in = {0.6, 0.0, 1, 1550.0};
    struct timespec a, b;
    char err[256];
    long k, n = 2000000;
    double sink = 0;
    plant_config_defaults(&c);
    if (all_on) {
        size_t j;
        for (j = 0; j < fx_n_keys; j++)
            if (fx_keys[j].kind == FX_BOOL)
                *(int *)((char *)&c.fx + fx_keys[j].offset) = 1;
    }
    if (plant_init(&g_p, &c, err, sizeof err) != PLANT_OK) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < n; k++) {
        plant_step(&g_p, 1e-4, &in);
        sink += (double)plant_out(&g_p)->count_motor;
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    if (sink == 0.5)
        printf("?");
    return ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n;
}

int main(void)
{
    printf("plant_step, double ss_real, -O2: all effects off %.0f ns, all on %.0f ns\n",
           bench(0), bench(1));
    return 0;
}
