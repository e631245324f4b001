/* Linear natural frequencies of the chain (Sturm bisection in sim_c) against
 * a dense Jacobi eigen-solver written here, on matrices assembled here. */
#include <math.h>
#include "sim.h"
#include "unity.h"

void setUp(void) {}
void tearDown(void) {}

#define NMAX 8
#define PI 3.14159265358979323846

/* Cyclic Jacobi rotations on a symmetric matrix; eigenvalues on the diagonal. */
static void jacobi(double a[NMAX][NMAX], int n)
{
    int sweep, p, q, k;
    for (sweep = 0; sweep < 50; sweep++) {
        double off = 0;
        for (p = 0; p < n; p++)
            for (q = p + 1; q < n; q++)
                off += a[p][q] * a[p][q];
        if (off < 1e-30)
            return;
        for (p = 0; p < n; p++)
            for (q = p + 1; q < n; q++) {
                double theta, t, cs, sn;
                if (a[p][q] == 0)
                    continue;
                theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
                t = (theta >= 0 ? 1 : -1) / (fabs(theta) + sqrt(theta * theta + 1));
                cs = 1 / sqrt(t * t + 1);
                sn = t * cs;
                for (k = 0; k < n; k++) { /* columns p, q */
                    double akp = a[k][p], akq = a[k][q];
                    a[k][p] = cs * akp - sn * akq;
                    a[k][q] = sn * akp + cs * akq;
                }
                for (k = 0; k < n; k++) { /* rows p, q */
                    double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = cs * apk - sn * aqk;
                    a[q][k] = sn * apk + cs * aqk;
                }
            }
    }
}

static void sort(double *v, int n)
{
    int i, j;
    for (i = 1; i < n; i++)
        for (j = i; j > 0 && v[j - 1] > v[j]; j--) {
            double t = v[j];
            v[j] = v[j - 1];
            v[j - 1] = t;
        }
}

/* Eigenfrequencies of M^-1/2 K M^-1/2, with K from springs between masses and
 * an optional spring to ground on mass 0. */
static void reference(const double *J, const double *k_between, double k_ground, int n,
                      double *w)
{
    double a[NMAX][NMAX] = {{0}}, kk[NMAX][NMAX] = {{0}};
    int i, j;
    kk[0][0] += k_ground;
    for (i = 1; i < n; i++) {
        kk[i - 1][i - 1] += k_between[i];
        kk[i][i] += k_between[i];
        kk[i - 1][i] -= k_between[i];
        kk[i][i - 1] -= k_between[i];
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            a[i][j] = kk[i][j] / sqrt(J[i] * J[j]);
    jacobi(a, n);
    for (i = 0; i < n; i++)
        w[i] = sqrt(fabs(a[i][i]));
    sort(w, n);
}

static void test_rig_natural_frequencies(void)
{
    ss_rig_params p;
    ss_chain_params c;
    ss_fault f;
    ss_real w[SS_MAX_DOF];
    double J[3], k[3], ref[3];
    int i;
    ss_rig_defaults(&p);
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_rig_chain(&p, &c, &f));
    TEST_ASSERT_EQUAL_INT(3, ss_chain_natural_freqs(&c, w));
    J[0] = p.J_motor;
    J[1] = p.J_rotor2;
    J[2] = p.J_rotor1;
    k[0] = 0;
    k[1] = p.k_shaft1;
    k[2] = p.k_shaft2;
    reference(J, k, 0, 3, ref); /* free-free: one rigid-body mode */
    TEST_ASSERT_TRUE(w[0] < 1e-3f * w[1]);
    for (i = 1; i < 3; i++)
        TEST_ASSERT_FLOAT_WITHIN(1e-4 * ref[i], (float)ref[i], w[i]);
}

static void test_ndof_string_natural_frequencies(void)
{
    ss_dsn_params p;
    ss_chain_params c;
    ss_fault f;
    ss_real w[SS_MAX_DOF];
    double J[NMAX], k[NMAX], ref[NMAX];
    int i;
    ss_dsn_defaults(&p);
    p.n_dof = 8;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_dsn_chain(&p, &c, &f));
    TEST_ASSERT_EQUAL_INT(8, ss_chain_natural_freqs(&c, w));
    for (i = 0; i < 8; i++) {
        J[i] = c.J[i];
        k[i] = c.k[i];
    }
    reference(J, k, c.k[0], 8, ref); /* top end held by the ideal speed source */
    for (i = 0; i < 8; i++)
        TEST_ASSERT_FLOAT_WITHIN(2e-4 * ref[i], (float)ref[i], w[i]);
}

/* The lumped inertias and stiffnesses follow from the geometry. */
static void test_ndof_lumping_conserves_inertia_and_compliance(void)
{
    ss_dsn_params p;
    ss_chain_params c;
    ss_fault f;
    double ip_pipe, ip_bha, J_sum = 0, comp = 0, J_ref, comp_ref;
    int i;
    ss_dsn_defaults(&p);
    p.n_dof = 8;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_dsn_chain(&p, &c, &f));
    ip_pipe = PI / 32 * (pow(p.od_pipe, 4) - pow(p.id_pipe, 4));
    ip_bha = PI / 32 * (pow(p.od_bha, 4) - pow(p.id_bha, 4));
    for (i = 0; i < 8; i++) {
        J_sum += c.J[i];
        comp += 1.0 / c.k[i];
    }
    /* half of the first element's inertia sits in the (kinematic) driver */
    J_ref = p.density * (ip_pipe * p.L_pipe + ip_bha * p.L_bha) -
            0.5 * p.density * ip_pipe * p.L_pipe / 7;
    comp_ref = p.L_pipe / (p.shear_modulus * ip_pipe) + p.L_bha / (p.shear_modulus * ip_bha);
    TEST_ASSERT_FLOAT_WITHIN(1e-4 * J_ref, (float)J_ref, (float)J_sum);
    TEST_ASSERT_FLOAT_WITHIN(1e-4 * comp_ref, (float)comp_ref, (float)comp);
}

static void test_stable_step_follows_the_highest_mode(void)
{
    ss_dsn_params p;
    ss_chain_params c;
    ss_sim_settings s;
    ss_fault f;
    ss_real w[SS_MAX_DOF];
    float h_euler, h_rk4, wmax;
    ss_dsn_defaults(&p);
    p.beta = 0;
    p.b_per_length = 0;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_dsn_chain(&p, &c, &f));
    ss_chain_natural_freqs(&c, w);
    wmax = w[p.n_dof - 1];
    ss_sim_defaults(&s);
    h_euler = ss_chain_max_stable_step(&c, &s);
    s.integrator = SS_INT_RK4;
    h_rk4 = ss_chain_max_stable_step(&c, &s);
    /* undamped: symplectic Euler h < 2/w_max, RK4 h < 2.6/w_max (conservative) */
    TEST_ASSERT_FLOAT_WITHIN(1e-3f * 2.0f / wmax, 2.0f / wmax, h_euler);
    TEST_ASSERT_FLOAT_WITHIN(1e-3f * 2.6f / wmax, 2.6f / wmax, h_rk4);
    /* damping only lowers the limit */
    p.beta = 0.05f;
    TEST_ASSERT_EQUAL_INT(SS_OK, ss_dsn_chain(&p, &c, &f));
    s.integrator = SS_INT_EULER;
    TEST_ASSERT_TRUE(ss_chain_max_stable_step(&c, &s) < h_euler);
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_rig_natural_frequencies);
    RUN_TEST(test_ndof_string_natural_frequencies);
    RUN_TEST(test_ndof_lumping_conserves_inertia_and_compliance);
    RUN_TEST(test_stable_step_follows_the_highest_mode);
    return UNITY_END();
}
