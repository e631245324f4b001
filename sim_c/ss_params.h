/* Physical parameter sets, SI units, with defaults and validation, and their
 * translation into the torsional chain (ss_model.h).
 *
 * Defaults and where they come from: docs/parameters.md. Each validator
 * returns SS_OK or an ss_err and fills ss_fault with the field and its range.
 */
#ifndef SS_PARAMS_H
#define SS_PARAMS_H

#include "ss_config.h"
#include "ss_error.h"
#include "ss_friction.h"
#include "ss_model.h"

/* The reduced-scale rig: DC motor -> shaft 1 -> rotor 2 -> shaft 2 -> rotor 1
 * with the brake pad on rotor 1. Input: duty (-1..1) and pad normal force. */
typedef struct {
    ss_real motor_R;  /* armature resistance, ohm */
    ss_real motor_L;  /* armature inductance, H */
    ss_real motor_Ke; /* back-EMF constant at the output shaft, V s/rad */
    ss_real motor_Kt; /* torque constant at the output shaft, N m/A */
    ss_real v_supply; /* H-bridge supply, V */
    ss_real J_motor;  /* motor (reflected through its gearbox) + coupling, kg m^2 */
    ss_real J_rotor2; /* intermediate rotor, kg m^2 */
    ss_real J_rotor1; /* end rotor carrying the brake disc, kg m^2 */
    ss_real k_shaft1; /* shaft segment motor -> rotor 2, N m/rad */
    ss_real c_shaft1; /* its structural damping, N m s/rad */
    ss_real k_shaft2; /* shaft segment rotor 2 -> rotor 1, N m/rad */
    ss_real c_shaft2; /* N m s/rad */
    ss_real b_motor, b_rotor2, b_rotor1;    /* bearing viscous losses, N m s/rad */
    ss_real tc_motor, tc_rotor2, tc_rotor1; /* bearing Coulomb losses, N m */
    ss_real r_brake;    /* effective pad radius, m */
    ss_real normal_max; /* largest pad normal force, N */
    ss_real w_max;      /* largest rotor speed, rad/s */
    ss_fric_params fric; /* pad friction law */
} ss_rig_params;

/* Full-scale 2-DOF drill string: top drive (rotary table) and bottom-hole
 * assembly joined by the drill pipe's torsional spring. With SS_DRIVE_SPEED
 * the top drive turns at exactly the set-point (J_td, b_td unused); with
 * SS_DRIVE_PI a speed PI drives it. Input: surface speed and weight on bit. */
typedef struct {
    uint8_t drive;   /* SS_DRIVE_SPEED or SS_DRIVE_PI */
    ss_real J_td;    /* top drive / rotary table, kg m^2 */
    ss_real J_bha;   /* bottom-hole assembly, kg m^2 */
    ss_real k;       /* drill pipe torsional stiffness, N m/rad */
    ss_real c;       /* drill pipe torsional damping, N m s/rad */
    ss_real b_td;    /* top drive viscous loss, N m s/rad */
    ss_real b_bha;   /* BHA viscous loss (mud), N m s/rad */
    ss_real r_bit;   /* bit radius, m: torque on bit = r_bit * mu * WOB */
    ss_real pi_kp, pi_ki, pi_tmax; /* N m s/rad, N m/rad, N m */
    ss_real wob_max; /* largest weight on bit, N */
    ss_real w_max;   /* largest speed, rad/s */
    ss_fric_params fric;
} ss_ds2_params;

/* Full-scale N-DOF drill string lumped from geometry: drill pipe then BHA,
 * n_dof inertias (plus the kinematic top drive with SS_DRIVE_SPEED, or with
 * SS_DRIVE_PI the top drive is inertia 0). Elements are split between pipe and
 * BHA in proportion to length (at least one each); each element's inertia is
 * shared half-and-half between its end nodes. */
typedef struct {
    uint8_t drive;   /* SS_DRIVE_SPEED or SS_DRIVE_PI */
    uint8_t n_dof;   /* lumped inertias, 2..SS_MAX_DOF */
    ss_real L_pipe, od_pipe, id_pipe; /* drill pipe length, outer and inner diameter, m */
    ss_real L_bha, od_bha, id_bha;    /* BHA, m */
    ss_real shear_modulus; /* G, Pa */
    ss_real density;       /* rho, kg/m^3 */
    ss_real beta;          /* stiffness-proportional damping c = beta k, s */
    ss_real b_per_length;  /* viscous drag of the mud on the string, N m s/rad per m */
    ss_real J_td;          /* top drive (PI drive), kg m^2 */
    ss_real b_td;          /* top drive viscous loss, N m s/rad */
    ss_real r_bit;         /* m */
    ss_real pi_kp, pi_ki, pi_tmax;
    ss_real wob_max;       /* N */
    ss_real w_max;         /* rad/s */
    ss_fric_params fric;
} ss_dsn_params;

void ss_rig_defaults(ss_rig_params *p);
void ss_ds2_defaults(ss_ds2_params *p);
void ss_dsn_defaults(ss_dsn_params *p);

int ss_rig_validate(const ss_rig_params *p, ss_fault *fault);
int ss_ds2_validate(const ss_ds2_params *p, ss_fault *fault);
int ss_dsn_validate(const ss_dsn_params *p, ss_fault *fault);

/* Validate and build the chain. */
int ss_rig_chain(const ss_rig_params *p, ss_chain_params *c, ss_fault *fault);
int ss_ds2_chain(const ss_ds2_params *p, ss_chain_params *c, ss_fault *fault);
int ss_dsn_chain(const ss_dsn_params *p, ss_chain_params *c, ss_fault *fault);

/* Validate, build the chain and initialise a model in one call. */
int ss_rig_model(ss_model *m, const ss_rig_params *p, const ss_sim_settings *s, ss_fault *fault);
int ss_ds2_model(ss_model *m, const ss_ds2_params *p, const ss_sim_settings *s, ss_fault *fault);
int ss_dsn_model(ss_model *m, const ss_dsn_params *p, const ss_sim_settings *s, ss_fault *fault);

#endif
