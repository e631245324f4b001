/* The virtual rig's "reality": sim_c's rig model plus real-world effects,
 * stepped at a fixed small step by the simulated board.
 *
 * Inputs are what the Uno drives (motor PWM duties and enable, servo pulse);
 * outputs are the true physical state and what the sensors see (quadrature
 * encoder counts, force-sensor voltage). Sign convention: duty_fwd drives the
 * motor forward, which is positive torque, speed, angle and count; rotor 1
 * then turns forward too. See hil/plant/README.md.
 *
 * Compiles with either ss_real (float or SS_REAL_DOUBLE=1); the plant's own
 * states are double.
 */
#ifndef PLANT_H
#define PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "effects.h"
#include "ss_model.h"
#include "ss_params.h"

#define PLANT_DELAY_MAX 8192 /* force-sensor delay line, steps */

typedef enum {
    PLANT_OK = 0,
    PLANT_E_CONFIG = -1, /* a configuration value out of range (see err) */
    PLANT_E_MODEL = -2,  /* sim_c rejected the rig parameters or the step */
    PLANT_E_STEP = -3    /* plant_step: dt not positive, above the stable limit, or too
                            many steps of sensor delay */
} plant_err;

typedef struct {
    ss_rig_params rig;     /* base model: ss_rig_defaults, but normal_max 40 N (headroom) */
    double dt;             /* nominal fixed step, s (default 1e-4: 10 kHz) */
    uint32_t cpr_motor;    /* motor encoder, quadrature counts per revolution (x4), 2048 */
    uint32_t cpr_rotor1;   /* rotor-1 encoder, counts per revolution (x4), 2048 */
    /* brake servo and pad: pulse -> arm/pad position -> contact */
    double servo_us_released; /* pulse at the released end stop, us (1000) */
    double servo_us_full;     /* pulse at the other end stop, us (2000) */
    double pad_travel_mm;     /* pad travel between the end stops, mm (5) */
    double pad_contact_mm;    /* pad position where it touches the disc, mm (2) */
    double pad_k;             /* contact stiffness, N/mm (10): 2000 us -> 30 N */
    /* force sensor and amplifier, read by the ADC (5 V, 1024 counts) */
    double sensor_v_per_n;    /* V/N (0.09765625 = (5/1024 V/count) / 0.05 N/count) */
    double sensor_offset_v;   /* output at zero force, V (0) */
    double sensor_v_min, sensor_v_max; /* amplifier output rails, V (0, 5) */
    plant_effects fx;         /* all off by default */
} plant_config;

typedef struct {
    double duty_fwd;  /* forward PWM duty (D6, OC0A), 0..1 */
    double duty_rev;  /* reverse PWM duty (D5, OC0B), 0..1 */
    int enable;       /* H-bridge enable (D7): 0 = outputs off (high impedance) */
    double servo_us;  /* brake servo pulse width, us; <= 0: no pulse, servo holds */
} plant_inputs;

typedef struct {
    double t;               /* simulated time, s */
    double theta_motor;     /* motor output shaft angle, rad */
    double theta_rotor2;    /* rad */
    double theta_rotor1;    /* rad */
    double w_motor, w_rotor2, w_rotor1; /* rad/s */
    double current;         /* armature current, A */
    double v_motor;         /* motor terminal voltage, V */
    double normal;          /* true pad normal force, N */
    double mu_scale;        /* run-out and temperature factor on mu, - */
    double pad_temp;        /* pad temperature rise, K */
    double force_v;         /* force-sensor output voltage, V */
    int64_t count_motor;    /* floor(theta_motor / 2 pi * cpr_motor) */
    int64_t count_rotor1;   /* floor(theta_rotor1 / 2 pi * cpr_rotor1) */
    int stuck;              /* rotor 1 held by static friction */
} plant_outputs;

typedef struct {
    plant_config cfg;
    ss_model m;        /* full rig chain, or rotor 2 + rotor 1 with backlash */
    int split;         /* backlash: the motor is integrated here, not in m */
    double dt;         /* step the coefficients below are for */
    double h_max;      /* largest stable step */
    /* motor side (split only) */
    double m_phi, m_w, m_i;    /* coupling twist motor - rotor 2 (rad), speed, current */
    double m_inv_J, m_b, m_tc, m_k, m_c, m_half_gap, m_w_eps;
    double m_R, m_L, m_Ke, m_Kt;
    double m_cur_a, m_cur_b;
    double coupling;   /* coupling torque of the last step, N m */
    /* servo and contact */
    double servo_cmd_us;
    double servo_x;    /* arm position at the pad, mm */
    double servo_a;    /* lag factor for dt */
    double k_series;   /* N/mm */
    /* sensor */
    double sens_f;     /* sensor's internal force state, N */
    double sens_a;
    fx_rng rng;
    uint32_t delay_n;  /* delay in steps for dt */
    uint32_t delay_head;
    double delay_buf[PLANT_DELAY_MAX];
    /* drift */
    double temp;
    double energy;     /* friction energy dissipated at the pad, J */
    plant_outputs out;
} plant;

/* Defaults (above); all effects off. */
void plant_config_defaults(plant_config *c);

/* Validate and set up, state at rest. Returns PLANT_OK, or an error with a
 * message in err (may be NULL). */
int plant_init(plant *p, const plant_config *c, char *err, size_t err_len);

/* Advance one step of dt (s). dt may differ from cfg.dt (coefficients are
 * recomputed when it changes). Inputs are clamped to their physical ranges
 * (duties 0..1). Returns PLANT_OK or PLANT_E_STEP (state unchanged). */
int plant_step(plant *p, double dt, const plant_inputs *in);

/* Current outputs (valid after plant_init). */
const plant_outputs *plant_out(const plant *p);

/* Pad friction torque on rotor 1, N m (positive opposes forward rotation;
 * without the bearing loss of rotor 1). Computed on demand. */
double plant_pad_torque(const plant *p);

/* Normal force a pulse gives at rest with no effects, N (the ideal map). */
double plant_servo_force(const plant_config *c, double servo_us);

#endif
