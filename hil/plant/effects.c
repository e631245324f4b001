/* Real-world effects of the virtual rig: parameter table and physical models.
 * See effects.h for the meaning of each effect, README.md for the ranges. */
#include "effects.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define K(sec, field, key, kind, def, lo, hi, unit) \
    { sec, key, offsetof(plant_effects, field), kind, def, lo, hi, unit }
#define ON(sec, field) K(sec, field.enabled, "enabled", FX_BOOL, 0, 0, 1, "true|false")

/* Defaults are representative hobby-rig values [R]; ranges bound what the
 * models are meant for (and what keeps the fixed step stable). */
const fx_key fx_keys[] = {
    ON("hbridge", hbridge),
    K("hbridge", hbridge.deadband, "deadband", FX_REAL, 0.05, 0.0, 0.5, "-"),
    K("hbridge", hbridge.v_drop, "v_drop", FX_REAL, 1.4, 0.0, 6.0, "V"),
    K("hbridge", hbridge.r_source, "r_source", FX_REAL, 0.2, 0.0, 10.0, "ohm"),
    ON("brush", brush),
    K("brush", brush.v_brush, "v_brush", FX_REAL, 0.6, 0.0, 3.0, "V"),
    K("brush", brush.i_smooth, "i_smooth", FX_REAL, 0.01, 1e-4, 1.0, "A"),
    ON("servo", servo),
    K("servo", servo.tau, "tau", FX_REAL, 0.05, 1e-4, 2.0, "s"),
    K("servo", servo.rate, "rate", FX_REAL, 60.0, 0.1, 1e4, "mm/s"),
    K("servo", servo.k_linkage, "k_linkage", FX_REAL, 20.0, 0.1, 1e4, "N/mm"),
    ON("sensor", sensor),
    K("sensor", sensor.tau, "tau", FX_REAL, 0.01, 0.0, 1.0, "s"),
    K("sensor", sensor.noise_v, "noise_v", FX_REAL, 0.005, 0.0, 0.5, "V"),
    K("sensor", sensor.seed, "seed", FX_INT, 1, 0, 4294967295.0, "-"),
    ON("sensor_delay", sensor_delay),
    K("sensor_delay", sensor_delay.delay, "delay", FX_REAL, 0.005, 0.0, 0.2, "s"),
    ON("runout", runout),
    K("runout", runout.runout_mm, "runout_mm", FX_REAL, 0.05, 0.0, 2.0, "mm"),
    K("runout", runout.mu_ripple, "mu_ripple", FX_REAL, 0.05, 0.0, 0.5, "-"),
    K("runout", runout.phase_deg, "phase_deg", FX_REAL, 0.0, -360.0, 360.0, "deg"),
    ON("lugre", lugre),
    K("lugre", lugre.sigma0, "sigma0", FX_REAL, 2000.0, 1.0, 1e5, "1/rad"),
    K("lugre", lugre.sigma1, "sigma1", FX_REAL, 3.0, 0.0, 100.0, "s/rad"),
    ON("backlash", backlash),
    K("backlash", backlash.gap_deg, "gap_deg", FX_REAL, 2.0, 0.0, 45.0, "deg"),
    ON("drift", drift),
    K("drift", drift.heat_capacity, "heat_capacity", FX_REAL, 20.0, 0.01, 1e5, "J/K"),
    K("drift", drift.cooling, "cooling", FX_REAL, 0.1, 0.0, 1e3, "W/K"),
    K("drift", drift.mu_per_kelvin, "mu_per_kelvin", FX_REAL, 0.005, -0.05, 0.05, "1/K"),
    K("drift", drift.temp0, "temp0", FX_REAL, 0.0, -50.0, 200.0, "K"),
    ON("bearing", bearing),
    K("bearing", bearing.tc_motor, "tc_motor", FX_REAL, 0.04, 0.0, 1.0, "N m"),
    K("bearing", bearing.tc_rotor2, "tc_rotor2", FX_REAL, 4e-3, 0.0, 0.5, "N m"),
    K("bearing", bearing.tc_rotor1, "tc_rotor1", FX_REAL, 4e-3, 0.0, 0.5, "N m"),
};
const size_t fx_n_keys = sizeof fx_keys / sizeof fx_keys[0];

static double *real_at(plant_effects *e, size_t off) { return (double *)((char *)e + off); }
static int *int_at(plant_effects *e, size_t off) { return (int *)((char *)e + off); }

void fx_defaults(plant_effects *e)
{
    size_t k;
    memset(e, 0, sizeof *e);
    for (k = 0; k < fx_n_keys; k++) {
        if (fx_keys[k].kind == FX_BOOL)
            *int_at(e, fx_keys[k].offset) = (int)fx_keys[k].def;
        else
            *real_at(e, fx_keys[k].offset) = fx_keys[k].def;
    }
}

int fx_validate(const plant_effects *e, char *err, size_t err_len)
{
    size_t k;
    plant_effects *w = (plant_effects *)e; /* read only */
    for (k = 0; k < fx_n_keys; k++) {
        const fx_key *d = &fx_keys[k];
        if (d->kind == FX_BOOL) {
            int v = *int_at(w, d->offset);
            if (v != 0 && v != 1) {
                snprintf(err, err_len, "[%s] %s = %d: must be true or false", d->section, d->key,
                         v);
                return -1;
            }
        } else {
            double v = *real_at(w, d->offset);
            if (!(v >= d->lo && v <= d->hi) || (d->kind == FX_INT && v != floor(v))) {
                snprintf(err, err_len, "[%s] %s = %g: out of range %.10g..%.10g %s%s", d->section,
                         d->key, v, d->lo, d->hi, d->unit,
                         d->kind == FX_INT ? " (an integer)" : "");
                return -1;
            }
        }
    }
    return 0;
}

/* ---- H-bridge and brushes ---------------------------------------------- */

double fx_bridge_u(const fx_hbridge *hb, const fx_brush *br, double duty, double v_supply,
                   double i)
{
    double u = duty;
    if (hb->enabled) {
        /* dead time removes a fixed slice of each period; the output is the
         * supply minus the switch drop minus the sag of the source under
         * load, never below zero */
        double a = fabs(duty) - hb->deadband;
        double v_avail = v_supply - hb->v_drop - hb->r_source * fabs(i);
        if (a < 0)
            a = 0;
        if (v_avail < 0)
            v_avail = 0;
        u = (duty < 0 ? -a : a) * v_avail / v_supply;
    }
    if (br->enabled) {
        double s = i / br->i_smooth;
        if (s > 1)
            s = 1;
        if (s < -1)
            s = -1;
        u -= br->v_brush * s / v_supply;
    }
    if (u > 1)
        u = 1;
    if (u < -1)
        u = -1;
    return u;
}

/* ---- servo and contact ------------------------------------------------- */

double fx_lag_factor(double dt, double tau)
{
    return tau > 0 ? 1.0 - exp(-dt / tau) : 1.0;
}

double fx_servo_step(double x, double x_cmd, double a, double max_dx)
{
    double dx = a * (x_cmd - x);
    if (dx > max_dx)
        dx = max_dx;
    if (dx < -max_dx)
        dx = -max_dx;
    return x + dx;
}

double fx_series_k(double k_contact, const fx_servo *s)
{
    if (!s->enabled)
        return k_contact;
    return k_contact * s->k_linkage / (k_contact + s->k_linkage);
}

/* ---- run-out ------------------------------------------------------------ */

#define FX_DEG (3.14159265358979323846 / 180.0)

double fx_runout_gap(const fx_runout *r, double theta)
{
    return r->runout_mm * cos(theta - r->phase_deg * FX_DEG);
}

double fx_runout_mu(const fx_runout *r, double theta)
{
    return 1.0 + r->mu_ripple * cos(theta - r->phase_deg * FX_DEG);
}

/* ---- backlash ------------------------------------------------------------ */

double fx_backlash_torque(double phi, double dw, double half_gap, double k, double c)
{
    double t;
    if (phi > half_gap) {
        t = k * (phi - half_gap) + c * dw;
        return t > 0 ? t : 0;
    }
    if (phi < -half_gap) {
        t = k * (phi + half_gap) + c * dw;
        return t < 0 ? t : 0;
    }
    return 0;
}

/* ---- pad temperature ------------------------------------------------------ */

double fx_drift_temp(const fx_drift *d, double temp, double p, double dt)
{
    /* C dT/dt = p - G T, exact over the step for constant p */
    if (d->cooling > 0) {
        double t_inf = p / d->cooling;
        return t_inf + (temp - t_inf) * exp(-dt * d->cooling / d->heat_capacity);
    }
    return temp + dt * p / d->heat_capacity;
}

double fx_drift_mu(const fx_drift *d, double temp)
{
    double f = 1.0 + d->mu_per_kelvin * temp;
    return f > 0 ? f : 0; /* a coefficient of friction is never negative */
}

/* ---- noise ------------------------------------------------------------------ */

void fx_rng_seed(fx_rng *r, uint64_t seed)
{
    /* splitmix64 of the seed, so that 0 and small seeds give a good state */
    uint64_t z = seed + 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    r->s = z ? z : 1;
    r->has_spare = 0;
    r->spare = 0;
}

static double rng_uniform(fx_rng *r) /* (0, 1) */
{
    uint64_t x = r->s;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    r->s = x;
    x *= 0x2545F4914F6CDD1Dull;
    return ((double)(x >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

double fx_rng_gauss(fx_rng *r)
{
    double u1, u2, m;
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    u1 = rng_uniform(r);
    u2 = rng_uniform(r);
    m = sqrt(-2.0 * log(u1));
    r->spare = m * sin(2 * 3.14159265358979323846 * u2);
    r->has_spare = 1;
    return m * cos(2 * 3.14159265358979323846 * u2);
}
