/* Error codes and the fields they name.
 *
 * Validation never asserts: it returns a code and fills an ss_fault with the
 * offending field and its allowed range, so a caller (the firmware's NACK, the
 * host's exception) can say exactly what was wrong. The host derives field
 * names from this enum (SS_F_RIG_J_MOTOR -> "rig.J_motor"), so keep the
 * SS_F_<SET>_<NAME> pattern with NAME spelled as the struct member.
 */
#ifndef SS_ERROR_H
#define SS_ERROR_H

#include "ss_config.h"

typedef enum {
    SS_OK = 0,
    SS_E_INERTIA = 1,   /* an inertia is not positive or not finite */
    SS_E_STIFFNESS = 2, /* a stiffness is not positive */
    SS_E_DAMPING = 3,   /* a damping or loss coefficient is negative */
    SS_E_MOTOR = 4,     /* DC motor or drive constants out of range */
    SS_E_FRICTION = 5,  /* friction law parameters out of range */
    SS_E_GEOMETRY = 6,  /* drill-string lengths/diameters/material out of range */
    SS_E_DOF = 7,       /* number of degrees of freedom out of range */
    SS_E_STEP = 8,      /* time step not positive or above the stable limit */
    SS_E_INPUT = 9,     /* an input (duty, speed, normal force) out of range */
    SS_E_ENUM = 10      /* unknown drive, law, integrator or stick mode */
} ss_err;

typedef enum {
    SS_F_NONE = 0,
    /* rig (ss_rig_params) */
    SS_F_RIG_MOTOR_R, SS_F_RIG_MOTOR_L, SS_F_RIG_MOTOR_KE, SS_F_RIG_MOTOR_KT, SS_F_RIG_V_SUPPLY,
    SS_F_RIG_J_MOTOR, SS_F_RIG_J_ROTOR2, SS_F_RIG_J_ROTOR1,
    SS_F_RIG_K_SHAFT1, SS_F_RIG_C_SHAFT1, SS_F_RIG_K_SHAFT2, SS_F_RIG_C_SHAFT2,
    SS_F_RIG_B_MOTOR, SS_F_RIG_B_ROTOR2, SS_F_RIG_B_ROTOR1,
    SS_F_RIG_TC_MOTOR, SS_F_RIG_TC_ROTOR2, SS_F_RIG_TC_ROTOR1,
    SS_F_RIG_R_BRAKE, SS_F_RIG_NORMAL_MAX, SS_F_RIG_W_MAX,
    /* 2-DOF drill string (ss_ds2_params) */
    SS_F_DS2_DRIVE, SS_F_DS2_J_TD, SS_F_DS2_J_BHA, SS_F_DS2_K, SS_F_DS2_C,
    SS_F_DS2_B_TD, SS_F_DS2_B_BHA, SS_F_DS2_R_BIT, SS_F_DS2_PI_KP, SS_F_DS2_PI_KI,
    SS_F_DS2_PI_TMAX, SS_F_DS2_WOB_MAX, SS_F_DS2_W_MAX,
    /* N-DOF drill string (ss_dsn_params) */
    SS_F_DSN_DRIVE, SS_F_DSN_N_DOF, SS_F_DSN_L_PIPE, SS_F_DSN_OD_PIPE, SS_F_DSN_ID_PIPE,
    SS_F_DSN_L_BHA, SS_F_DSN_OD_BHA, SS_F_DSN_ID_BHA, SS_F_DSN_SHEAR_MODULUS, SS_F_DSN_DENSITY,
    SS_F_DSN_BETA, SS_F_DSN_B_PER_LENGTH, SS_F_DSN_J_TD, SS_F_DSN_B_TD, SS_F_DSN_R_BIT,
    SS_F_DSN_PI_KP, SS_F_DSN_PI_KI, SS_F_DSN_PI_TMAX, SS_F_DSN_WOB_MAX, SS_F_DSN_W_MAX,
    /* friction law (ss_fric_params) */
    SS_F_FRIC_LAW, SS_F_FRIC_MU_S, SS_F_FRIC_MU_C, SS_F_FRIC_W_S, SS_F_FRIC_DELTA,
    SS_F_FRIC_MU_V, SS_F_FRIC_N_POINTS, SS_F_FRIC_PW_W, SS_F_FRIC_PW_MU,
    SS_F_FRIC_SIGMA0, SS_F_FRIC_SIGMA1,
    /* chain / simulation settings (ss_chain_params, ss_sim_settings) */
    SS_F_CHAIN_N, SS_F_CHAIN_J, SS_F_CHAIN_K, SS_F_CHAIN_C, SS_F_CHAIN_B, SS_F_CHAIN_TC,
    SS_F_SIM_H, SS_F_SIM_INTEGRATOR, SS_F_SIM_STICK_MODE, SS_F_SIM_TANH_EPS, SS_F_SIM_W_EPS,
    /* inputs (ss_model_set_input) */
    SS_F_INPUT_U, SS_F_INPUT_NORMAL,
    /* set on a built model: the coupling's free play (ss_model_set_play) */
    SS_F_INPUT_PLAY,
    SS_F_COUNT
} ss_field;

typedef struct {
    int16_t code;  /* ss_err */
    uint8_t field; /* ss_field */
    uint8_t index; /* element index for array fields (inertia, spring, table point) */
    ss_real lo;    /* allowed range of the field: lo <= value <= hi */
    ss_real hi;
} ss_fault;

#endif
