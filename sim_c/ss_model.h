/* The torsional chain: every model of this project is one.
 *
 *   driver ==k0== J0 ==k1== J1 == ... ==k(n-1)== J(n-1) ]| friction element
 *
 * n inertias in series; spring j (stiffness k[j], damping c[j]) joins inertia
 * j-1 to inertia j. Spring 0 exists only with the ideal speed drive, where it
 * joins a kinematic driver turning at the set-point speed to J0. Each inertia
 * has bearing losses (viscous b[j], Coulomb tc[j]). The last inertia carries the
 * friction element (brake pad or bit): torque r_eff * mu(w) * F_normal.
 *
 * The rig is n = 3 with a DC motor on J0; the 2-DOF drill string is n = 2 with
 * a speed PI on the top drive (or n = 1 behind an ideal speed source); the
 * N-DOF string is n lumped inertias. ss_params.h builds these from physical
 * parameter sets.
 *
 * State vector x (ss_real, length 2n + 4):
 *   x[0..n-1]   twist of spring j, rad (phi_j = theta_{j-1} - theta_j)
 *   x[n..2n-1]  speed of inertia j, rad/s
 *   x[2n]       motor current, A (DC motor drive)
 *   x[2n+1]     speed-error integral, rad (PI drive)
 *   x[2n+2]     LuGre bristle deflection, rad
 *   x[2n+3]     angle of the last inertia, rad, wrapped to [0, 2 pi); whole
 *               turns are counted in ss_model.turns
 * Twists, not absolute angles, are integrated so that float keeps its
 * precision over long runs.
 */
#ifndef SS_MODEL_H
#define SS_MODEL_H

#include "ss_config.h"
#include "ss_error.h"
#include "ss_friction.h"

typedef enum {
    SS_DRIVE_SPEED = 0,  /* ideal speed source through spring 0; input u = speed, rad/s */
    SS_DRIVE_TORQUE = 1, /* torque on J0; u = torque, N m */
    SS_DRIVE_PI = 2,     /* speed PI with torque limit and anti-windup; u = speed, rad/s */
    SS_DRIVE_DCMOTOR = 3 /* DC motor with electrics on J0; u = duty, -1..1 of the supply */
} ss_drive_kind;

typedef enum {
    SS_INT_EULER = 0, /* semi-implicit (symplectic) Euler; motor current and LuGre state implicit */
    SS_INT_RK4 = 1    /* classical Runge-Kutta 4 */
} ss_integrator;

typedef enum {
    SS_STICK_SWITCH = 0, /* exact Karnopp-type stick switch */
    SS_STICK_TANH = 1    /* tanh(w/eps) smoothing, no sticking (stiff: see ss_max_stable_step) */
} ss_stick_mode;

typedef struct {
    uint8_t n;     /* inertias, 1..SS_MAX_DOF */
    uint8_t drive; /* ss_drive_kind */
    ss_real J[SS_MAX_DOF];  /* inertias, kg m^2 */
    ss_real k[SS_MAX_DOF];  /* spring j stiffness, N m/rad (k[0]: speed drive only) */
    ss_real c[SS_MAX_DOF];  /* spring j damping, N m s/rad */
    ss_real b[SS_MAX_DOF];  /* bearing viscous loss of inertia j, N m s/rad */
    ss_real tc[SS_MAX_DOF]; /* bearing Coulomb loss of inertia j, N m */
    /* DC motor (SS_DRIVE_DCMOTOR) */
    ss_real motor_R;   /* armature resistance, ohm */
    ss_real motor_L;   /* armature inductance, H */
    ss_real motor_Ke;  /* back-EMF constant, V s/rad */
    ss_real motor_Kt;  /* torque constant, N m/A */
    ss_real v_supply;  /* H-bridge supply, V */
    /* speed PI (SS_DRIVE_PI) */
    ss_real pi_kp;     /* N m s/rad */
    ss_real pi_ki;     /* N m/rad */
    ss_real pi_tmax;   /* torque limit, N m */
    /* friction element on the last inertia */
    ss_real r_eff;      /* m: torque = r_eff * mu * F_normal */
    ss_real normal_max; /* largest normal force / weight on bit accepted, N */
    ss_real w_max;      /* largest speed the model is meant for, rad/s (stability bound) */
    ss_fric_params fric;
} ss_chain_params;

typedef struct {
    ss_real h;          /* fixed step, s */
    uint8_t integrator; /* ss_integrator */
    uint8_t stick_mode; /* ss_stick_mode (LuGre always uses its bristle state) */
    ss_real tanh_eps;   /* smoothing speed of SS_STICK_TANH, rad/s */
    ss_real w_eps;      /* bearing Coulomb losses are linear within +-w_eps, rad/s */
} ss_sim_settings;

typedef struct {
    /* compiled parameters (what the step needs, nothing else) */
    uint8_t n, drive, integrator, stick_mode;
    ss_real h;
    ss_real inv_J[SS_MAX_DOF];
    ss_real hJ[SS_MAX_DOF];    /* h / J */
    ss_real decay[SS_MAX_DOF]; /* 1 - h b / J */
    ss_real k[SS_MAX_DOF], c[SS_MAX_DOF], b[SS_MAX_DOF], tc[SS_MAX_DOF];
    ss_real tc_slope[SS_MAX_DOF]; /* tc / w_eps */
    uint8_t tc_on[SS_MAX_DOF];    /* inertia j has a bearing Coulomb loss */
    ss_real w_eps, tanh_eps;
    ss_real motor_R, motor_Ke, motor_Kt, inv_L, v_supply;
    ss_real cur_a, cur_b; /* implicit current step factors */
    ss_real pi_kp, pi_ki, pi_tmax;
    ss_real r_eff, normal_max, w_max;
    ss_real play_half; /* half the free play of spring 1, rad (0: none) */
    uint8_t play_on;   /* play_half != 0 */
    ss_fric fric;
    /* inputs */
    ss_real u;      /* drive input (see ss_drive_kind) */
    ss_real v_in;   /* motor voltage, V (DC motor drive: u * v_supply) */
    ss_real normal; /* normal force / weight on bit, N */
    ss_real rN;     /* r_eff * normal, N m */
    /* state */
    ss_real x[SS_LIMIT_NX];
    int32_t turns;  /* whole turns of the last inertia */
    uint8_t stuck;  /* last inertia held by static friction */
    int8_t slip_dir; /* stick switch mode of the step: +1/-1 slipping, 0 held */
    uint32_t steps; /* steps taken since init */
} ss_model;

/* Index of each state in x. */
#define SS_X_PHI(m, j) (j)
#define SS_X_W(m, j) ((m)->n + (j))
#define SS_X_I(m) (2 * (m)->n)
#define SS_X_INT(m) (2 * (m)->n + 1)
#define SS_X_Z(m) (2 * (m)->n + 2)
#define SS_X_THETA(m) (2 * (m)->n + 3)

void ss_sim_defaults(ss_sim_settings *s);

/* Validate the chain and the settings, compile them into m and zero the state.
 * Rejects a step above ss_chain_max_stable_step() with SS_E_STEP. On error m is
 * left unusable and fault says which field and range. */
int ss_model_init(ss_model *m, const ss_chain_params *p, const ss_sim_settings *s,
                  ss_fault *fault);

/* Largest stable step (s) for these parameters and that integrator. */
ss_real ss_chain_max_stable_step(const ss_chain_params *p, const ss_sim_settings *s);

/* Change the step without the stability check (for studies of the limit
 * itself); ss_model_init is the checked way. */
void ss_model_force_step(ss_model *m, ss_real h);

/* Set the inputs: drive u and normal force (0..normal_max). Out of range:
 * error code, inputs unchanged. Duty is -1..1; speeds within +-w_max. */
int ss_model_set_input(ss_model *m, ss_real u, ss_real normal, ss_fault *fault);

/* Free play (total, rad) in spring 1, the coupling between inertias 0 and 1:
 * the spring carries k (phi -+ play/2) + c phi' beyond the play and nothing
 * within it (the twist starts centred). A backlash in a gearbox or coupling;
 * 0 removes it. Needs n >= 2; play 0..SS_PLAY_MAX, else an error and m
 * unchanged. Linear analysis (frequencies, stable step) ignores the play. */
#define SS_PLAY_MAX ((ss_real)1.0)
int ss_model_set_play(ss_model *m, ss_real play, ss_fault *fault);

/* Advance one fixed step. */
void ss_model_step(ss_model *m);

/* Advance n steps. */
void ss_model_run(ss_model *m, uint32_t n);

/* Derivative of the state at x for the model's parameters, inputs and stick
 * switch mode dir (+1/-1 slipping, 0 held; see ss_model.slip_dir). */
void ss_model_deriv(const ss_model *m, const ss_real *x, int8_t dir, ss_real *dx);

/* Torque (N m) on the last inertia from everything but its friction element,
 * at state x. Positive drives it forward. */
ss_real ss_model_external_torque(const ss_model *m, const ss_real *x);

/* Friction-element torque (N m, opposing forward motion of the last inertia)
 * at the current state. With the stick switch it includes the last inertia's
 * bearing Coulomb loss (the switch holds both); with tanh or LuGre it does not. */
ss_real ss_model_friction_torque(const ss_model *m);

/* Absolute angle of inertia j (rad), built from the last angle and the twists. */
ss_real ss_model_angle(const ss_model *m, uint8_t j);

/* What an ideal x4 quadrature encoder with cpr counts per revolution on
 * inertia j reads (0 at the initial angle, floor-quantised): the board's
 * synthesized sensor in HIL mode and the host's replay of it. */
int32_t ss_model_encoder_count(const ss_model *m, uint8_t j, uint16_t cpr);

/* Mechanical energy: kinetic + spring potential (J). */
ss_real ss_model_energy(const ss_model *m);

/* Undamped linear natural frequencies (rad/s, ascending) of the chain, with
 * the drive as boundary: grounded through k[0] for the speed drive, through
 * the PI's ki for the PI drive, free otherwise. Returns the count (n). */
uint8_t ss_chain_natural_freqs(const ss_chain_params *p, ss_real *w_out);

#endif
