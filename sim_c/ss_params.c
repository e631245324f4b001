#include "ss_params.h"
#include "ss_check.h"
#include "ss_math.h"

#define SS_PI SS_R(3.14159265358979323846)

static void chain_clear(ss_chain_params *c)
{
    uint8_t j;
    for (j = 0; j < SS_MAX_DOF; j++) {
        c->J[j] = 0;
        c->k[j] = 0;
        c->c[j] = 0;
        c->b[j] = 0;
        c->tc[j] = 0;
    }
    c->motor_R = c->motor_L = c->motor_Ke = c->motor_Kt = c->v_supply = 0;
    c->pi_kp = c->pi_ki = c->pi_tmax = 0;
}

/* ---- the reduced-scale rig ------------------------------------------- */

void ss_rig_defaults(ss_rig_params *p)
{
    /* Representative 12 V gear-motor and a soft steel shaft with two steel
     * discs; the reference rig's values are not available (docs/parameters.md). */
    p->motor_R = SS_R(2.5);
    p->motor_L = SS_R(2.5e-3);
    p->motor_Ke = SS_R(0.7);
    p->motor_Kt = SS_R(0.7);
    p->v_supply = SS_R(12.0);
    p->J_motor = SS_R(0.05);    /* gear-motor rotor reflected through ~30:1, plus coupling */
    p->J_rotor2 = SS_R(3.9e-3); /* steel disc 150 mm x 10 mm */
    p->J_rotor1 = SS_R(3.9e-3);
    p->k_shaft1 = SS_R(6.6);    /* 4 mm steel rod, 0.30 m */
    p->c_shaft1 = SS_R(2.0e-3);
    p->k_shaft2 = SS_R(3.95);   /* 4 mm steel rod, 0.50 m */
    p->c_shaft2 = SS_R(1.5e-3);
    p->b_motor = SS_R(1.0e-3);
    p->b_rotor2 = SS_R(2.0e-4);
    p->b_rotor1 = SS_R(2.0e-4);
    p->tc_motor = SS_R(0.02);
    p->tc_rotor2 = SS_R(2.0e-3);
    p->tc_rotor1 = SS_R(2.0e-3);
    p->r_brake = SS_R(0.05);
    p->normal_max = SS_R(30.0); /* reference experiments: 0.75 .. 25 N */
    p->w_max = SS_R(30.0);
    ss_fric_defaults(&p->fric, SS_FRIC_STRIBECK);
}

static const ss_range rig_ranges[] SS_ROM = {
    SS_RANGE(ss_rig_params, motor_R, SS_R(1e-3), SS_R(1e3), SS_E_MOTOR, SS_F_RIG_MOTOR_R),
    SS_RANGE(ss_rig_params, motor_L, SS_R(1e-6), SS_R(1.0), SS_E_MOTOR, SS_F_RIG_MOTOR_L),
    SS_RANGE(ss_rig_params, motor_Ke, SS_R(1e-4), SS_R(100), SS_E_MOTOR, SS_F_RIG_MOTOR_KE),
    SS_RANGE(ss_rig_params, motor_Kt, SS_R(1e-4), SS_R(100), SS_E_MOTOR, SS_F_RIG_MOTOR_KT),
    SS_RANGE(ss_rig_params, v_supply, SS_R(0.5), SS_R(100), SS_E_MOTOR, SS_F_RIG_V_SUPPLY),
    SS_RANGE(ss_rig_params, J_motor, SS_R(1e-7), SS_R(10), SS_E_INERTIA, SS_F_RIG_J_MOTOR),
    SS_RANGE(ss_rig_params, J_rotor2, SS_R(1e-7), SS_R(10), SS_E_INERTIA, SS_F_RIG_J_ROTOR2),
    SS_RANGE(ss_rig_params, J_rotor1, SS_R(1e-7), SS_R(10), SS_E_INERTIA, SS_F_RIG_J_ROTOR1),
    SS_RANGE(ss_rig_params, k_shaft1, SS_R(1e-3), SS_R(1e6), SS_E_STIFFNESS, SS_F_RIG_K_SHAFT1),
    SS_RANGE(ss_rig_params, c_shaft1, 0, SS_R(1e3), SS_E_DAMPING, SS_F_RIG_C_SHAFT1),
    SS_RANGE(ss_rig_params, k_shaft2, SS_R(1e-3), SS_R(1e6), SS_E_STIFFNESS, SS_F_RIG_K_SHAFT2),
    SS_RANGE(ss_rig_params, c_shaft2, 0, SS_R(1e3), SS_E_DAMPING, SS_F_RIG_C_SHAFT2),
    SS_RANGE(ss_rig_params, b_motor, 0, SS_R(1e3), SS_E_DAMPING, SS_F_RIG_B_MOTOR),
    SS_RANGE(ss_rig_params, b_rotor2, 0, SS_R(1e3), SS_E_DAMPING, SS_F_RIG_B_ROTOR2),
    SS_RANGE(ss_rig_params, b_rotor1, 0, SS_R(1e3), SS_E_DAMPING, SS_F_RIG_B_ROTOR1),
    SS_RANGE(ss_rig_params, tc_motor, 0, SS_R(100), SS_E_DAMPING, SS_F_RIG_TC_MOTOR),
    SS_RANGE(ss_rig_params, tc_rotor2, 0, SS_R(100), SS_E_DAMPING, SS_F_RIG_TC_ROTOR2),
    SS_RANGE(ss_rig_params, tc_rotor1, 0, SS_R(100), SS_E_DAMPING, SS_F_RIG_TC_ROTOR1),
    SS_RANGE(ss_rig_params, r_brake, SS_R(1e-3), SS_R(1.0), SS_E_GEOMETRY, SS_F_RIG_R_BRAKE),
    SS_RANGE(ss_rig_params, normal_max, SS_R(0.1), SS_R(1e4), SS_E_INPUT, SS_F_RIG_NORMAL_MAX),
    SS_RANGE(ss_rig_params, w_max, SS_R(0.1), SS_R(1e4), SS_E_INPUT, SS_F_RIG_W_MAX),
};

int ss_rig_validate(const ss_rig_params *p, ss_fault *f)
{
    int rc = ss_check_ranges(p, rig_ranges, sizeof rig_ranges / sizeof rig_ranges[0], f);
    return (rc != SS_OK) ? rc : ss_fric_validate(&p->fric, f);
}

int ss_rig_chain(const ss_rig_params *p, ss_chain_params *c, ss_fault *f)
{
    int rc = ss_rig_validate(p, f);
    if (rc != SS_OK)
        return rc;
    chain_clear(c);
    c->n = 3;
    c->drive = SS_DRIVE_DCMOTOR;
    c->J[0] = p->J_motor;
    c->J[1] = p->J_rotor2;
    c->J[2] = p->J_rotor1;
    c->k[1] = p->k_shaft1;
    c->c[1] = p->c_shaft1;
    c->k[2] = p->k_shaft2;
    c->c[2] = p->c_shaft2;
    c->b[0] = p->b_motor;
    c->b[1] = p->b_rotor2;
    c->b[2] = p->b_rotor1;
    c->tc[0] = p->tc_motor;
    c->tc[1] = p->tc_rotor2;
    c->tc[2] = p->tc_rotor1;
    c->motor_R = p->motor_R;
    c->motor_L = p->motor_L;
    c->motor_Ke = p->motor_Ke;
    c->motor_Kt = p->motor_Kt;
    c->v_supply = p->v_supply;
    c->r_eff = p->r_brake;
    c->normal_max = p->normal_max;
    c->w_max = p->w_max;
    c->fric = p->fric;
    return SS_OK;
}

/* ---- 2-DOF drill string ---------------------------------------------- */

/* Shared by both drill strings: top drive, bit and bit friction after
 * Navarro-Lopez and Cortes (2007); PI gains representative (critically damped
 * top drive near 1 rad/s). */
#define DS_J_TD SS_R(2122.0)
#define DS_B_TD SS_R(425.0)
#define DS_R_BIT SS_R(0.155)
#define DS_PI_KP SS_R(3800.0)
#define DS_PI_KI SS_R(2100.0)
#define DS_PI_TMAX SS_R(5.0e4)
#define DS_WOB_MAX SS_R(3.0e5)
#define DS_W_MAX SS_R(30.0)

static void bit_friction_defaults(ss_fric_params *f)
{
    ss_fric_defaults(f, SS_FRIC_STRIBECK);
    f->mu_s = SS_R(0.8);
    f->mu_c = SS_R(0.5);
    f->w_s = SS_R(1.0) / SS_R(0.9); /* exp(-gamma_b |w| / nu_f), gamma_b = 0.9, nu_f = 1 rad/s */
    f->delta = SS_R(1.0);
}

void ss_ds2_defaults(ss_ds2_params *p)
{
    p->drive = SS_DRIVE_PI;
    p->J_td = DS_J_TD;
    p->J_bha = SS_R(374.0);
    p->k = SS_R(473.0);
    p->c = SS_R(23.2);
    p->b_td = DS_B_TD;
    p->b_bha = SS_R(50.0);
    p->r_bit = DS_R_BIT;
    p->pi_kp = DS_PI_KP;
    p->pi_ki = DS_PI_KI;
    p->pi_tmax = DS_PI_TMAX;
    p->wob_max = DS_WOB_MAX;
    p->w_max = DS_W_MAX;
    bit_friction_defaults(&p->fric);
}

static int check_drive(uint8_t drive, int field, ss_fault *f)
{
    /* allowed: SS_DRIVE_SPEED (0) or SS_DRIVE_PI (2) */
    if (drive == SS_DRIVE_SPEED || drive == SS_DRIVE_PI)
        return SS_OK;
    if (f) {
        f->code = SS_E_ENUM;
        f->field = (uint8_t)field;
        f->index = 0;
        f->lo = SS_DRIVE_SPEED;
        f->hi = SS_DRIVE_PI;
    }
    return SS_E_ENUM;
}

static const ss_range ds2_pi_ranges[] SS_ROM = {
    SS_RANGE(ss_ds2_params, J_td, SS_R(1e-3), SS_R(1e7), SS_E_INERTIA, SS_F_DS2_J_TD),
    SS_RANGE(ss_ds2_params, b_td, 0, SS_R(1e7), SS_E_DAMPING, SS_F_DS2_B_TD),
    SS_RANGE(ss_ds2_params, pi_kp, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_KP),
    SS_RANGE(ss_ds2_params, pi_ki, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_KI),
    SS_RANGE(ss_ds2_params, pi_tmax, SS_R(1e-3), SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_TMAX),
};

static const ss_range ds2_ranges[] SS_ROM = {
    SS_RANGE(ss_ds2_params, J_bha, SS_R(1e-3), SS_R(1e7), SS_E_INERTIA, SS_F_DS2_J_BHA),
    SS_RANGE(ss_ds2_params, k, SS_R(1e-3), SS_R(1e9), SS_E_STIFFNESS, SS_F_DS2_K),
    SS_RANGE(ss_ds2_params, c, 0, SS_R(1e7), SS_E_DAMPING, SS_F_DS2_C),
    SS_RANGE(ss_ds2_params, b_bha, 0, SS_R(1e7), SS_E_DAMPING, SS_F_DS2_B_BHA),
    SS_RANGE(ss_ds2_params, r_bit, SS_R(1e-3), SS_R(2.0), SS_E_GEOMETRY, SS_F_DS2_R_BIT),
    SS_RANGE(ss_ds2_params, wob_max, SS_R(1.0), SS_R(1e8), SS_E_INPUT, SS_F_DS2_WOB_MAX),
    SS_RANGE(ss_ds2_params, w_max, SS_R(0.1), SS_R(1e3), SS_E_INPUT, SS_F_DS2_W_MAX),
};

#define N_OF(tab) (uint8_t)(sizeof tab / sizeof tab[0])

int ss_ds2_validate(const ss_ds2_params *p, ss_fault *f)
{
    int rc = check_drive(p->drive, SS_F_DS2_DRIVE, f);
    if (rc == SS_OK && p->drive == SS_DRIVE_PI)
        rc = ss_check_ranges(p, ds2_pi_ranges, N_OF(ds2_pi_ranges), f);
    if (rc == SS_OK)
        rc = ss_check_ranges(p, ds2_ranges, N_OF(ds2_ranges), f);
    return (rc != SS_OK) ? rc : ss_fric_validate(&p->fric, f);
}

int ss_ds2_chain(const ss_ds2_params *p, ss_chain_params *c, ss_fault *f)
{
    uint8_t bha;
    int rc = ss_ds2_validate(p, f);
    if (rc != SS_OK)
        return rc;
    chain_clear(c);
    c->drive = p->drive;
    if (p->drive == SS_DRIVE_PI) {
        c->n = 2;
        c->J[0] = p->J_td;
        c->b[0] = p->b_td;
        c->pi_kp = p->pi_kp;
        c->pi_ki = p->pi_ki;
        c->pi_tmax = p->pi_tmax;
    } else {
        c->n = 1;
    }
    bha = (uint8_t)(c->n - 1);
    c->J[bha] = p->J_bha;
    c->k[bha] = p->k;
    c->c[bha] = p->c;
    c->b[bha] = p->b_bha;
    c->r_eff = p->r_bit;
    c->normal_max = p->wob_max;
    c->w_max = p->w_max;
    c->fric = p->fric;
    return SS_OK;
}

/* ---- N-DOF drill string ---------------------------------------------- */

void ss_dsn_defaults(ss_dsn_params *p)
{
    /* Lengths from the reference dissertation (2780 m pipe, 400 m BHA); the
     * cross-sections (5" x 4.276" drill pipe, 8" x 2 13/16" collars) and
     * damping are representative. */
    p->drive = SS_DRIVE_SPEED;
    p->n_dof = 8;
    p->L_pipe = SS_R(2780.0);
    p->od_pipe = SS_R(0.127);
    p->id_pipe = SS_R(0.1086);
    p->L_bha = SS_R(400.0);
    p->od_bha = SS_R(0.2032);
    p->id_bha = SS_R(0.0714);
    p->shear_modulus = SS_R(79.3e9);
    p->density = SS_R(7850.0);
    p->beta = SS_R(0.05);
    p->b_per_length = SS_R(0.01);
    p->J_td = DS_J_TD;
    p->b_td = DS_B_TD;
    p->r_bit = DS_R_BIT;
    p->pi_kp = DS_PI_KP;
    p->pi_ki = DS_PI_KI;
    p->pi_tmax = DS_PI_TMAX;
    p->wob_max = DS_WOB_MAX;
    p->w_max = DS_W_MAX;
    bit_friction_defaults(&p->fric);
}

static const ss_range dsn_pi_ranges[] SS_ROM = {
    SS_RANGE(ss_dsn_params, J_td, SS_R(1e-3), SS_R(1e7), SS_E_INERTIA, SS_F_DSN_J_TD),
    SS_RANGE(ss_dsn_params, b_td, 0, SS_R(1e7), SS_E_DAMPING, SS_F_DSN_B_TD),
    SS_RANGE(ss_dsn_params, pi_kp, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DSN_PI_KP),
    SS_RANGE(ss_dsn_params, pi_ki, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DSN_PI_KI),
    SS_RANGE(ss_dsn_params, pi_tmax, SS_R(1e-3), SS_R(1e9), SS_E_MOTOR, SS_F_DSN_PI_TMAX),
};

static const ss_range dsn_ranges[] SS_ROM = {
    SS_RANGE(ss_dsn_params, L_pipe, SS_R(1.0), SS_R(2e4), SS_E_GEOMETRY, SS_F_DSN_L_PIPE),
    SS_RANGE(ss_dsn_params, od_pipe, SS_R(0.01), SS_R(1.0), SS_E_GEOMETRY, SS_F_DSN_OD_PIPE),
    SS_RANGE(ss_dsn_params, L_bha, SS_R(1.0), SS_R(2e4), SS_E_GEOMETRY, SS_F_DSN_L_BHA),
    SS_RANGE(ss_dsn_params, od_bha, SS_R(0.01), SS_R(1.0), SS_E_GEOMETRY, SS_F_DSN_OD_BHA),
    SS_RANGE(ss_dsn_params, shear_modulus, SS_R(1e8), SS_R(1e12), SS_E_GEOMETRY, SS_F_DSN_SHEAR_MODULUS),
    SS_RANGE(ss_dsn_params, density, SS_R(100), SS_R(3e4), SS_E_GEOMETRY, SS_F_DSN_DENSITY),
    SS_RANGE(ss_dsn_params, beta, 0, SS_R(10), SS_E_DAMPING, SS_F_DSN_BETA),
    SS_RANGE(ss_dsn_params, b_per_length, 0, SS_R(1e3), SS_E_DAMPING, SS_F_DSN_B_PER_LENGTH),
    SS_RANGE(ss_dsn_params, r_bit, SS_R(1e-3), SS_R(2.0), SS_E_GEOMETRY, SS_F_DSN_R_BIT),
    SS_RANGE(ss_dsn_params, wob_max, SS_R(1.0), SS_R(1e8), SS_E_INPUT, SS_F_DSN_WOB_MAX),
    SS_RANGE(ss_dsn_params, w_max, SS_R(0.1), SS_R(1e3), SS_E_INPUT, SS_F_DSN_W_MAX),
};

int ss_dsn_validate(const ss_dsn_params *p, ss_fault *f)
{
    int rc = check_drive(p->drive, SS_F_DSN_DRIVE, f);
    if (rc != SS_OK)
        return rc;
    /* at least one pipe and one BHA element */
    SS_CHECK(f, p->n_dof, (p->drive == SS_DRIVE_PI) ? 3 : 2, SS_MAX_DOF, SS_E_DOF, SS_F_DSN_N_DOF,
             0);
    rc = ss_check_ranges(p, dsn_ranges, N_OF(dsn_ranges), f);
    if (rc != SS_OK)
        return rc;
    /* the bores must leave a wall */
    SS_CHECK(f, p->id_pipe, 0, p->od_pipe * SS_R(0.99), SS_E_GEOMETRY, SS_F_DSN_ID_PIPE, 0);
    SS_CHECK(f, p->id_bha, 0, p->od_bha * SS_R(0.99), SS_E_GEOMETRY, SS_F_DSN_ID_BHA, 0);
    if (p->drive == SS_DRIVE_PI) {
        rc = ss_check_ranges(p, dsn_pi_ranges, N_OF(dsn_pi_ranges), f);
        if (rc != SS_OK)
            return rc;
    }
    return ss_fric_validate(&p->fric, f);
}

int ss_dsn_chain(const ss_dsn_params *p, ss_chain_params *c, ss_fault *f)
{
    uint8_t e, n_el, n_bha, first;
    ss_real ip_pipe, ip_bha;
    int rc = ss_dsn_validate(p, f);
    if (rc != SS_OK)
        return rc;
    chain_clear(c);
    c->n = p->n_dof;
    c->drive = p->drive;
    /* element e joins node e-1 (the kinematic driver for e = 0) to node e;
     * with the PI drive node 0 is the top drive and elements start at 1. */
    first = (p->drive == SS_DRIVE_PI) ? 1 : 0;
    n_el = (uint8_t)(p->n_dof - first);
    n_bha = (uint8_t)(n_el * p->L_bha / (p->L_pipe + p->L_bha) + SS_R(0.5));
    if (n_bha < 1)
        n_bha = 1;
    if (n_bha > n_el - 1)
        n_bha = (uint8_t)(n_el - 1);
    ip_pipe = SS_PI / 32 * (p->od_pipe * p->od_pipe * p->od_pipe * p->od_pipe -
                            p->id_pipe * p->id_pipe * p->id_pipe * p->id_pipe);
    ip_bha = SS_PI / 32 * (p->od_bha * p->od_bha * p->od_bha * p->od_bha -
                           p->id_bha * p->id_bha * p->id_bha * p->id_bha);
    for (e = 0; e < n_el; e++) {
        uint8_t bha = e >= n_el - n_bha;
        ss_real len = bha ? p->L_bha / n_bha : p->L_pipe / (n_el - n_bha);
        ss_real ip = bha ? ip_bha : ip_pipe;
        ss_real j_half = SS_R(0.5) * p->density * ip * len;
        ss_real b_half = SS_R(0.5) * p->b_per_length * len;
        uint8_t node = (uint8_t)(e + first);
        c->k[node] = p->shear_modulus * ip / len;
        c->c[node] = p->beta * c->k[node];
        c->J[node] += j_half;
        c->b[node] += b_half;
        if (node > 0) {
            c->J[node - 1] += j_half;
            c->b[node - 1] += b_half;
        }
    }
    if (p->drive == SS_DRIVE_PI) {
        c->J[0] += p->J_td;
        c->b[0] += p->b_td;
        c->pi_kp = p->pi_kp;
        c->pi_ki = p->pi_ki;
        c->pi_tmax = p->pi_tmax;
    }
    c->r_eff = p->r_bit;
    c->normal_max = p->wob_max;
    c->w_max = p->w_max;
    c->fric = p->fric;
    return SS_OK;
}

/* ---- one-call model set-up ------------------------------------------- */

#define SS_MODEL_FROM(name, ptype)                                                         \
    int ss_##name##_model(ss_model *m, const ptype *p, const ss_sim_settings *s,          \
                          ss_fault *f)                                                     \
    {                                                                                      \
        ss_chain_params c;                                                                 \
        int rc = ss_##name##_chain(p, &c, f);                                              \
        return (rc != SS_OK) ? rc : ss_model_init(m, &c, s, f);                            \
    }

SS_MODEL_FROM(rig, ss_rig_params)
SS_MODEL_FROM(ds2, ss_ds2_params)
SS_MODEL_FROM(dsn, ss_dsn_params)
