/* Parameter and input validation: the right code, the field, its range, and
 * nothing changed on rejection. */
#include <math.h>
#include "sim.h"
#include "unity.h"

/* One model for all tests: it takes ~800 bytes of the AVR's 2 KB of RAM. */
static ss_model g_model;

void setUp(void) {}
void tearDown(void) {}

static void test_negative_inertia_is_rejected_with_field_and_range(void)
{
    ss_rig_params p;
    ss_chain_params c;
    ss_fault f;
    ss_rig_defaults(&p);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_validate(&p, &f));
    p.J_rotor2 = -1e-3f;
    TEST_ASSERT_EQUAL_INT(SS_E_INERTIA, ss_rig_chain(&p, &c, &f));
    TEST_ASSERT_EQUAL_INT(SS_E_INERTIA, f.code);
    TEST_ASSERT_EQUAL_INT(SS_F_RIG_J_ROTOR2, f.field);
    TEST_ASSERT_TRUE(f.lo > 0.0f && f.hi >= 1.0f);
}

static void test_zero_stiffness_is_rejected(void)
{
    ss_rig_params p;
    ss_ds2_params d;
    ss_fault f;
    ss_rig_defaults(&p);
    p.k_shaft2 = 0;
    TEST_ASSERT_EQUAL_INT(SS_E_STIFFNESS, ss_rig_validate(&p, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_RIG_K_SHAFT2, f.field);
    ss_ds2_defaults(&d);
    d.k = 0;
    TEST_ASSERT_EQUAL_INT(SS_E_STIFFNESS, ss_ds2_validate(&d, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_DS2_K, f.field);
}

static void test_step_above_stable_limit_is_rejected(void)
{
    ss_rig_params p;
    ss_chain_params c;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    float h_max;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    s.integrator = SS_INT_RK4;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_chain(&p, &c, &f));
    h_max = ss_chain_max_stable_step(&c, &s);
    s.h = 0.99f * h_max;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_init(m, &c, &s, &f));
    s.h = 1.01f * h_max;
    TEST_ASSERT_EQUAL_INT(SS_E_STEP, ss_model_init(m, &c, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_SIM_H, f.field);
    TEST_ASSERT_FLOAT_WITHIN(1e-6f * h_max, h_max, f.hi);
    s.h = 0;
    TEST_ASSERT_EQUAL_INT(SS_E_STEP, ss_model_init(m, &c, &s, &f));
}

/* The reported limit is real: an undamped chain just below it stays bounded,
 * just above it grows without bound. */
static float growth(uint8_t integrator, float factor)
{
    ss_dsn_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    uint32_t i;
    float peak = 0;
    ss_dsn_defaults(&p);
    p.beta = 0;
    p.b_per_length = 0;
    ss_sim_defaults(&s);
    s.integrator = integrator;
    s.h = 1e-4f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_dsn_model(m, &p, &s, &f));
    {
        ss_chain_params c;
        ss_dsn_chain(&p, &c, &f);
        ss_model_force_step(m, factor * ss_chain_max_stable_step(&c, &s)); /* past the check */
    }
    m->x[SS_X_PHI(m, 3)] = 1e-3f;
    for (i = 0; i < 3000; i++) {
        ss_model_step(m);
        if (fabsf((float)m->x[SS_X_PHI(m, 3)]) > peak)
            peak = fabsf((float)m->x[SS_X_PHI(m, 3)]);
    }
    return peak;
}

static void test_reported_stable_step_separates_bounded_from_unbounded(void)
{
    TEST_ASSERT_TRUE(growth(SS_INT_EULER, 0.98f) < 1e-2f);
    TEST_ASSERT_TRUE(growth(SS_INT_EULER, 1.05f) > 1.0f);
    TEST_ASSERT_TRUE(growth(SS_INT_RK4, 0.98f) < 1e-2f);
}

static void test_bad_input_changes_nothing(void)
{
    ss_rig_params p;
    ss_sim_settings s;
    ss_model *m = &g_model;
    ss_fault f;
    ss_rig_defaults(&p);
    ss_sim_defaults(&s);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_model(m, &p, &s, &f));
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_model_set_input(m, 0.5f, 10.0f, &f));
    TEST_ASSERT_EQUAL_INT(SS_E_INPUT, ss_model_set_input(m, 1.5f, 5.0f, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_INPUT_U, f.field);
    TEST_ASSERT_FLOAT_WITHIN(0, 1.0f, f.hi);
    TEST_ASSERT_EQUAL_INT(SS_E_INPUT, ss_model_set_input(m, 0.2f, -1.0f, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_INPUT_NORMAL, f.field);
    TEST_ASSERT_FLOAT_WITHIN(0, p.normal_max, f.hi);
    TEST_ASSERT_FLOAT_WITHIN(0, 0.5f, m->u);
    TEST_ASSERT_FLOAT_WITHIN(0, 10.0f, m->normal);
}

static void test_other_sets_reject_their_bad_values(void)
{
    ss_dsn_params d;
    ss_ds2_params t;
    ss_fault f;
    ss_dsn_defaults(&d);
    d.n_dof = SS_MAX_DOF + 1;
    TEST_ASSERT_EQUAL_INT(SS_E_DOF, ss_dsn_validate(&d, &f));
    ss_dsn_defaults(&d);
    d.id_pipe = d.od_pipe;
    TEST_ASSERT_EQUAL_INT(SS_E_GEOMETRY, ss_dsn_validate(&d, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_DSN_ID_PIPE, f.field);
    ss_ds2_defaults(&t);
    t.drive = SS_DRIVE_DCMOTOR;
    TEST_ASSERT_EQUAL_INT(SS_E_ENUM, ss_ds2_validate(&t, &f));
    ss_ds2_defaults(&t);
    t.c = -1;
    TEST_ASSERT_EQUAL_INT(SS_E_DAMPING, ss_ds2_validate(&t, &f));
    ss_ds2_defaults(&t);
    t.fric.mu_s = 3;
    TEST_ASSERT_EQUAL_INT(SS_E_FRICTION, ss_ds2_validate(&t, &f));
    TEST_ASSERT_EQUAL_INT(SS_F_FRIC_MU_S, f.field);
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_negative_inertia_is_rejected_with_field_and_range);
    RUN_TEST(test_zero_stiffness_is_rejected);
    RUN_TEST(test_step_above_stable_limit_is_rejected);
    RUN_TEST(test_reported_stable_step_separates_bounded_from_unbounded);
    RUN_TEST(test_bad_input_changes_nothing);
    RUN_TEST(test_other_sets_reject_their_bad_values);
    return UNITY_END();
}
