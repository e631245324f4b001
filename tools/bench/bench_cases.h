/* The benchmark matrix, shared by the native and the AVR benchmark programs:
 * every model x integrator x friction law, each at a stick-slip set-point so
 * that sticking, break-away and sliding all occur while it is measured. */
#ifndef BENCH_CASES_H
#define BENCH_CASES_H

#include "sim.h"

enum { BENCH_RIG = 0, BENCH_DS2 = 1, BENCH_DSN = 2, BENCH_N_MODELS = 3 };
/* friction variants: the four laws with the stick switch, Stribeck with tanh, LuGre */
enum { BENCH_N_LAWS = 6 };

static const char *const bench_model_names[BENCH_N_MODELS] = {"rig", "ds2", "dsn8"};
static const char *const bench_law_names[BENCH_N_LAWS] = {
    "coulomb", "stribeck", "piecewise", "viscous", "stribeck_tanh", "lugre"};
static const char *const bench_integrator_names[2] = {"euler", "rk4"};

static const uint8_t bench_law_ids[BENCH_N_LAWS] = {SS_FRIC_COULOMB,   SS_FRIC_STRIBECK,
                                                   SS_FRIC_PIECEWISE, SS_FRIC_VISCOUS,
                                                   SS_FRIC_STRIBECK,  SS_FRIC_LUGRE};

/* Build case (model, law, integrator) into m; returns the ss_err code. The step
 * is the model's usual one, or half the stable limit where that is smaller. */
static int bench_setup(ss_model *m, uint8_t model, uint8_t law, uint8_t integrator)
{
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    ss_real u, normal, h_max;
    int rc;
    ss_sim_defaults(&s);
    s.integrator = integrator;
    s.stick_mode = (law == 4) ? SS_STICK_TANH : SS_STICK_SWITCH;
    if (model == BENCH_RIG) {
        ss_rig_params p;
        ss_rig_defaults(&p);
        ss_fric_defaults(&p.fric, bench_law_ids[law]);
        if (bench_law_ids[law] == SS_FRIC_VISCOUS)
            p.fric.mu_v = (ss_real)0.05;
        rc = ss_rig_chain(&p, &c, &f);
        s.h = (ss_real)5e-4;
        u = (ss_real)0.38;
        normal = (ss_real)7.5;
    } else if (model == BENCH_DS2) {
        ss_ds2_params p;
        ss_ds2_defaults(&p);
        if (bench_law_ids[law] != SS_FRIC_STRIBECK)
            ss_fric_defaults(&p.fric, bench_law_ids[law]);
        if (bench_law_ids[law] == SS_FRIC_VISCOUS)
            p.fric.mu_v = (ss_real)0.05;
        rc = ss_ds2_chain(&p, &c, &f);
        s.h = (ss_real)4e-3;
        u = (ss_real)(40 * 0.10471975512);
        normal = (ss_real)120e3;
    } else {
        ss_dsn_params p;
        ss_dsn_defaults(&p);
        p.n_dof = 8;
        if (bench_law_ids[law] != SS_FRIC_STRIBECK)
            ss_fric_defaults(&p.fric, bench_law_ids[law]);
        if (bench_law_ids[law] == SS_FRIC_VISCOUS)
            p.fric.mu_v = (ss_real)0.05;
        rc = ss_dsn_chain(&p, &c, &f);
        s.h = (ss_real)4e-3;
        u = (ss_real)(40 * 0.10471975512);
        normal = (ss_real)120e3;
    }
    if (rc != SS_OK)
        return rc;
    h_max = ss_chain_max_stable_step(&c, &s);
    if (s.h > (ss_real)0.5 * h_max)
        s.h = (ss_real)0.5 * h_max;
    rc = ss_model_init(m, &c, &s, &f);
    if (rc != SS_OK)
        return rc;
    return ss_model_set_input(m, u, normal, &f);
}

#endif
