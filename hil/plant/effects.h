/* Real-world effects of the virtual rig, as small physical models.
 *
 * Each effect has an on/off switch and its own parameters in SI-like units
 * (named in the field comments). The models here are the "reality" the
 * simulated board shows the firmware; they are written independently of any
 * model a diagnosis tool may later fit. The plant (plant.c) calls them around
 * sim_c's rig model. Units, defaults and ranges: hil/plant/README.md and the
 * table fx_keys[] below (one source for defaults, ranges and the INI parser).
 */
#ifndef PLANT_EFFECTS_H
#define PLANT_EFFECTS_H

#include <stddef.h>
#include <stdint.h>

/* H-bridge dead band (dead time eats a fixed share of every PWM period) and
 * supply saturation (switch drop plus source resistance: the bridge output
 * sags with current and cannot exceed the supply). */
typedef struct {
    int enabled;
    double deadband;  /* duty lost per period, fraction of the period, - */
    double v_drop;    /* bridge switch drop (both switches), V */
    double r_source;  /* supply source resistance, ohm */
} fx_hbridge;

/* Brush contact drop: a voltage opposing the current, smoothed over i_smooth. */
typedef struct {
    int enabled;
    double v_brush;   /* V */
    double i_smooth;  /* current over which the drop reaches full value, A */
} fx_brush;

/* Brake servo: first-order lag and slew-rate limit of the servo arm, and a
 * compliant linkage in series with the pad contact. */
typedef struct {
    int enabled;
    double tau;        /* position lag time constant, s */
    double rate;       /* largest arm speed, mm/s at the pad */
    double k_linkage;  /* linkage stiffness in series with the contact, N/mm */
} fx_servo;

/* Force sensor dynamics (first order) and additive Gaussian noise. */
typedef struct {
    int enabled;
    double tau;      /* sensor time constant, s */
    double noise_v;  /* noise standard deviation at the output, V */
    double seed;     /* RNG seed (integer 0..4294967295): runs are reproducible */
} fx_sensor;

/* Pure transport delay of the force sensor output. */
typedef struct {
    int enabled;
    double delay;  /* s */
} fx_sensor_delay;

/* Disc run-out: the pad gap varies once per revolution of rotor 1 (normal
 * force through the contact stiffness), and so does the local friction
 * coefficient (surface patchiness). */
typedef struct {
    int enabled;
    double runout_mm;  /* axial run-out amplitude of the disc face, mm */
    double mu_ripple;  /* relative amplitude of mu, - */
    double phase_deg;  /* angle of rotor 1 where both peak, deg */
} fx_runout;

/* LuGre pad friction (sim_c's SS_FRIC_LUGRE with the rig's Stribeck curve as
 * g(w)) instead of the Stribeck law with the stick switch. */
typedef struct {
    int enabled;
    double sigma0;  /* bristle stiffness, 1/rad */
    double sigma1;  /* bristle damping, s/rad */
} fx_lugre;

/* Backlash in the motor coupling: shaft 1 carries no torque within a total
 * free play of gap_deg (dead zone), contact is one-sided. */
typedef struct {
    int enabled;
    double gap_deg;  /* total free play, deg at the motor output shaft */
} fx_backlash;

/* Friction-coefficient drift with pad temperature: friction power heats the
 * pad (heat capacity), it cools to ambient (conductance), mu scales
 * linearly with the temperature rise. */
typedef struct {
    int enabled;
    double heat_capacity;  /* J/K */
    double cooling;        /* W/K */
    double mu_per_kelvin;  /* relative change of mu per K of rise, 1/K */
    double temp0;          /* initial temperature rise above ambient, K */
} fx_drift;

/* Bearing Coulomb losses different from the model's (replace its values). */
typedef struct {
    int enabled;
    double tc_motor;   /* N m */
    double tc_rotor2;  /* N m */
    double tc_rotor1;  /* N m */
} fx_bearing;

typedef struct {
    fx_hbridge hbridge;
    fx_brush brush;
    fx_servo servo;
    fx_sensor sensor;
    fx_sensor_delay sensor_delay;
    fx_runout runout;
    fx_lugre lugre;
    fx_backlash backlash;
    fx_drift drift;
    fx_bearing bearing;
} plant_effects;

/* One parameter: section, key, where it lives, its range and unit. The
 * `enabled` switches are listed too (kind FX_BOOL). */
typedef enum { FX_BOOL = 0, FX_REAL = 1, FX_INT = 2 } fx_kind;
typedef struct {
    const char *section;
    const char *key;
    size_t offset;   /* in plant_effects */
    uint8_t kind;    /* fx_kind */
    double def, lo, hi;
    const char *unit;
} fx_key;

extern const fx_key fx_keys[];
extern const size_t fx_n_keys;

/* Every effect off, every parameter at its default. */
void fx_defaults(plant_effects *e);

/* Check every value against fx_keys' ranges. Returns 0, or -1 with a message
 * naming the section, key and range in err. */
int fx_validate(const plant_effects *e, char *err, size_t err_len);

/* ---- the physical models (pure functions and small state updates) ---- */

/* Motor terminal voltage as a fraction of the supply (-1..1) for a bridge
 * command duty (-1..1) and the armature current i (A). Ideal without effects. */
double fx_bridge_u(const fx_hbridge *hb, const fx_brush *br, double duty, double v_supply,
                   double i);

/* Servo arm position (mm) one step on toward the command x_cmd (mm). a is
 * 1 - exp(-dt/tau), max_dx = rate * dt. */
double fx_servo_step(double x, double x_cmd, double a, double max_dx);

/* Series stiffness of contact and linkage, N/mm. */
double fx_series_k(double k_contact, const fx_servo *s);

/* Exact first-order update factor 1 - exp(-dt/tau) (1 for tau <= 0). */
double fx_lag_factor(double dt, double tau);

/* Gap and mu modulation of the run-out at rotor-1 angle theta (rad). */
double fx_runout_gap(const fx_runout *r, double theta);
double fx_runout_mu(const fx_runout *r, double theta);

/* Coupling torque through a dead zone of half-width half_gap (rad): twist
 * phi = motor angle - rotor-2 angle, dw their relative speed. One-sided
 * contact: the torque never pulls. */
double fx_backlash_torque(double phi, double dw, double half_gap, double k, double c);

/* Pad temperature rise after one step with friction power p (W). */
double fx_drift_temp(const fx_drift *d, double temp, double p, double dt);
double fx_drift_mu(const fx_drift *d, double temp);

/* Seeded Gaussian noise (xorshift64* and Box-Muller). */
typedef struct {
    uint64_t s;
    double spare;
    int has_spare;
} fx_rng;
void fx_rng_seed(fx_rng *r, uint64_t seed);
double fx_rng_gauss(fx_rng *r);

#endif
