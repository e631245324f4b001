#include "ss_model.h"
#include "ss_check.h"
#include "ss_math.h"

void ss_sim_defaults(ss_sim_settings *s)
{
    s->h = SS_R(5e-4);
    s->integrator = SS_INT_EULER;
    s->stick_mode = SS_STICK_SWITCH;
    s->tanh_eps = SS_R(0.05);
    s->w_eps = SS_R(0.01);
}

/* ---- linear analysis: natural frequencies and the stable step ---------- */

/* Tridiagonal A = M^-1/2 K M^-1/2: diagonal a, off-diagonal e (e[j] joins j-1, j). */
static void chain_matrix(const ss_chain_params *p, ss_real k_ground_last, ss_real *a, ss_real *e)
{
    uint8_t j, n = p->n;
    for (j = 0; j < n; j++) {
        ss_real k_above = 0, k_below = (j + 1 < n) ? p->k[j + 1] : k_ground_last;
        if (j > 0)
            k_above = p->k[j];
        else if (p->drive == SS_DRIVE_SPEED)
            k_above = p->k[0];
        else if (p->drive == SS_DRIVE_PI)
            k_above = p->pi_ki;
        a[j] = (k_above + k_below) / p->J[j];
        e[j] = (j > 0) ? -p->k[j] / SS_SQRT(p->J[j - 1] * p->J[j]) : 0;
    }
}

/* Number of eigenvalues of the tridiagonal (a, e) below x (Sturm sequence). */
static uint8_t sturm_count(const ss_real *a, const ss_real *e, uint8_t n, ss_real x)
{
    uint8_t j, count = 0;
    ss_real q = 1;
    for (j = 0; j < n; j++) {
        q = a[j] - x - ((j > 0) ? e[j] * e[j] / q : 0);
        if (q == 0)
            q = SS_R(-1e-30); /* a zero pivot counts as just below x */
        if (q < 0)
            count++;
    }
    return count;
}

static ss_real gershgorin_max(const ss_real *a, const ss_real *e, uint8_t n)
{
    uint8_t j;
    ss_real g = 0;
    for (j = 0; j < n; j++) {
        ss_real r = a[j] + ((j > 0) ? SS_FABS(e[j]) : 0) + ((j + 1 < n) ? SS_FABS(e[j + 1]) : 0);
        if (r > g)
            g = r;
    }
    return g;
}

/* k-th smallest eigenvalue (0-based) by bisection. */
static ss_real eigenvalue(const ss_real *a, const ss_real *e, uint8_t n, uint8_t k, ss_real hi)
{
    ss_real lo = 0;
    uint8_t it;
    for (it = 0; it < 64; it++) {
        ss_real mid = SS_R(0.5) * (lo + hi);
        if (mid <= lo || mid >= hi)
            break;
        if (sturm_count(a, e, n, mid) > k)
            hi = mid;
        else
            lo = mid;
    }
    return SS_R(0.5) * (lo + hi);
}

uint8_t ss_chain_natural_freqs(const ss_chain_params *p, ss_real *w_out)
{
    ss_real a[SS_MAX_DOF], e[SS_MAX_DOF], hi;
    uint8_t k;
    chain_matrix(p, 0, a, e);
    hi = gershgorin_max(a, e, p->n) * SS_R(1.001) + SS_R(1e-12);
    for (k = 0; k < p->n; k++)
        w_out[k] = SS_SQRT(eigenvalue(a, e, p->n, k, hi));
    return p->n;
}

/* Upper bound (Gershgorin) of the damping rates of M^-1/2 C M^-1/2, 1/s. */
static ss_real damping_bound(const ss_chain_params *p, const ss_sim_settings *s)
{
    uint8_t j, n = p->n;
    ss_real g = 0;
    ss_real fric_d = 0; /* linearised damping of the friction element */
    ss_real rN = p->r_eff * p->normal_max;
    ss_real mu_peak = (p->fric.mu_s > p->fric.mu_c) ? p->fric.mu_s : p->fric.mu_c;
    if (p->fric.law == SS_FRIC_PIECEWISE)
        mu_peak = p->fric.pw_mu[0];
    fric_d = rN * p->fric.mu_v;
    if (SS_FRIC_HAS_STATE(p->fric.law))
        fric_d += rN * p->fric.sigma1;
    else if (s->stick_mode == SS_STICK_TANH)
        fric_d += (rN * mu_peak + p->tc[n - 1]) / s->tanh_eps;
    for (j = 0; j < n; j++) {
        ss_real c_above = (j > 0 || p->drive == SS_DRIVE_SPEED) ? p->c[j] : 0;
        ss_real c_below = (j + 1 < n) ? p->c[j + 1] : 0;
        ss_real d = c_above + c_below + p->b[j];
        /* the friction body's Coulomb loss belongs to its stick switch */
        if (j + 1 < n || s->stick_mode != SS_STICK_SWITCH || SS_FRIC_HAS_STATE(p->fric.law))
            d += p->tc[j] / s->w_eps;
        ss_real r;
        if (j == 0 && p->drive == SS_DRIVE_PI)
            d += p->pi_kp;
        if (j == 0 && p->drive == SS_DRIVE_DCMOTOR)
            d += p->motor_Kt * p->motor_Ke / p->motor_R;
        if (j + 1 == n)
            d += fric_d;
        r = d / p->J[j];
        if (j > 0)
            r += p->c[j] / SS_SQRT(p->J[j - 1] * p->J[j]);
        if (j + 1 < n)
            r += p->c[j + 1] / SS_SQRT(p->J[j] * p->J[j + 1]);
        if (r > g)
            g = r;
    }
    return g;
}

ss_real ss_chain_max_stable_step(const ss_chain_params *p, const ss_sim_settings *s)
{
    ss_real a[SS_MAX_DOF], e[SS_MAX_DOF], w2, gam, h;
    ss_real k_lugre = 0;
    if (SS_FRIC_HAS_STATE(p->fric.law))
        k_lugre = p->r_eff * p->normal_max * p->fric.sigma0;
    chain_matrix(p, k_lugre, a, e);
    w2 = eigenvalue(a, e, p->n, (uint8_t)(p->n - 1), gershgorin_max(a, e, p->n) * SS_R(1.001) +
                                                         SS_R(1e-12));
    gam = damping_bound(p, s);
    if (s->integrator == SS_INT_RK4) {
        /* RK4's stability region holds the disc of radius 2.6 about the
         * origin's left half (2.78 on the real axis, 2.83 on the imaginary). */
        ss_real rho = SS_SQRT(w2);
        if (gam > rho)
            rho = gam;
        h = SS_R(2.6) / rho;
        if (p->drive == SS_DRIVE_DCMOTOR && SS_R(2.6) * p->motor_L / p->motor_R < h)
            h = SS_R(2.6) * p->motor_L / p->motor_R;
        if (p->fric.law == SS_FRIC_LUGRE) {
            /* bristle relaxation rate sigma0 |w| / g(w) at the largest speed */
            ss_real mu_min = (p->fric.mu_c < p->fric.mu_s) ? p->fric.mu_c : p->fric.mu_s;
            ss_real hz = SS_R(2.6) * mu_min / (p->fric.sigma0 * p->w_max);
            if (hz < h)
                h = hz;
        }
        return h;
    }
    /* Symplectic Euler on x'' + 2 zeta w x' + w^2 x = 0 is stable for
     * w^2 h^2 + 2 (2 zeta w) h < 4, and 2 zeta w <= gam: the positive root,
     * written without cancellation. */
    if (gam <= 0 && w2 <= 0)
        return SS_R(1e30);
    return SS_R(4.0) / (gam + SS_SQRT(gam * gam + SS_R(4.0) * w2));
}

/* ---- set-up ----------------------------------------------------------- */

static const ss_range motor_ranges[] SS_ROM = {
    SS_RANGE(ss_chain_params, motor_R, SS_R(1e-4), SS_R(1e4), SS_E_MOTOR, SS_F_RIG_MOTOR_R),
    SS_RANGE(ss_chain_params, motor_L, SS_R(1e-7), SS_R(10), SS_E_MOTOR, SS_F_RIG_MOTOR_L),
    SS_RANGE(ss_chain_params, motor_Ke, SS_R(1e-6), SS_R(1e3), SS_E_MOTOR, SS_F_RIG_MOTOR_KE),
    SS_RANGE(ss_chain_params, motor_Kt, SS_R(1e-6), SS_R(1e3), SS_E_MOTOR, SS_F_RIG_MOTOR_KT),
    SS_RANGE(ss_chain_params, v_supply, SS_R(0.1), SS_R(1e3), SS_E_MOTOR, SS_F_RIG_V_SUPPLY),
};

static const ss_range pi_ranges[] SS_ROM = {
    SS_RANGE(ss_chain_params, pi_kp, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_KP),
    SS_RANGE(ss_chain_params, pi_ki, 0, SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_KI),
    SS_RANGE(ss_chain_params, pi_tmax, SS_R(1e-6), SS_R(1e9), SS_E_MOTOR, SS_F_DS2_PI_TMAX),
};

static const ss_range element_ranges[] SS_ROM = {
    SS_RANGE(ss_chain_params, r_eff, SS_R(1e-6), SS_R(100), SS_E_GEOMETRY, SS_F_RIG_R_BRAKE),
    SS_RANGE(ss_chain_params, normal_max, 0, SS_R(1e9), SS_E_INPUT, SS_F_RIG_NORMAL_MAX),
    SS_RANGE(ss_chain_params, w_max, SS_R(1e-3), SS_R(1e4), SS_E_INPUT, SS_F_RIG_W_MAX),
};

static const ss_range settings_ranges[] SS_ROM = {
    SS_RANGE(ss_sim_settings, tanh_eps, SS_R(1e-6), SS_R(1e3), SS_E_FRICTION, SS_F_SIM_TANH_EPS),
    SS_RANGE(ss_sim_settings, w_eps, SS_R(1e-6), SS_R(1e3), SS_E_FRICTION, SS_F_SIM_W_EPS),
};

#define N_OF(tab) (uint8_t)(sizeof tab / sizeof tab[0])

static int check_chain(const ss_chain_params *p, const ss_sim_settings *s, ss_fault *fault)
{
    uint8_t j;
    SS_CHECK(fault, p->n, 1, SS_MAX_DOF, SS_E_DOF, SS_F_CHAIN_N, 0);
    SS_CHECK(fault, p->drive, SS_DRIVE_SPEED, SS_DRIVE_DCMOTOR, SS_E_ENUM, SS_F_NONE, 0);
    for (j = 0; j < p->n; j++) {
        SS_CHECK(fault, p->J[j], SS_R(1e-9), SS_R(1e9), SS_E_INERTIA, SS_F_CHAIN_J, j);
        if (j > 0 || p->drive == SS_DRIVE_SPEED) {
            SS_CHECK(fault, p->k[j], SS_R(1e-9), SS_R(1e12), SS_E_STIFFNESS, SS_F_CHAIN_K, j);
            SS_CHECK(fault, p->c[j], 0, SS_R(1e9), SS_E_DAMPING, SS_F_CHAIN_C, j);
        }
        SS_CHECK(fault, p->b[j], 0, SS_R(1e9), SS_E_DAMPING, SS_F_CHAIN_B, j);
        SS_CHECK(fault, p->tc[j], 0, SS_R(1e9), SS_E_DAMPING, SS_F_CHAIN_TC, j);
    }
    if (p->drive == SS_DRIVE_DCMOTOR) {
        int rc = ss_check_ranges(p, motor_ranges, N_OF(motor_ranges), fault);
        if (rc != SS_OK)
            return rc;
    }
    if (p->drive == SS_DRIVE_PI) {
        int rc = ss_check_ranges(p, pi_ranges, N_OF(pi_ranges), fault);
        if (rc != SS_OK)
            return rc;
    }
    {
        int rc = ss_check_ranges(p, element_ranges, N_OF(element_ranges), fault);
        if (rc != SS_OK)
            return rc;
    }
    SS_CHECK(fault, s->integrator, SS_INT_EULER, SS_INT_RK4, SS_E_ENUM, SS_F_SIM_INTEGRATOR, 0);
    SS_CHECK(fault, s->stick_mode, SS_STICK_SWITCH, SS_STICK_TANH, SS_E_ENUM,
             SS_F_SIM_STICK_MODE, 0);
    return ss_check_ranges(s, settings_ranges, N_OF(settings_ranges), fault);
}

int ss_model_init(ss_model *m, const ss_chain_params *p, const ss_sim_settings *s,
                  ss_fault *fault)
{
    uint8_t j;
    int rc = check_chain(p, s, fault);
    if (rc != SS_OK)
        return rc;
    rc = ss_fric_init(&m->fric, &p->fric, fault);
    if (rc != SS_OK)
        return rc;
    SS_CHECK(fault, s->h, SS_R(1e-9), ss_chain_max_stable_step(p, s), SS_E_STEP, SS_F_SIM_H, 0);

    m->n = p->n;
    m->drive = p->drive;
    m->integrator = s->integrator;
    m->stick_mode = SS_FRIC_HAS_STATE(p->fric.law) ? SS_STICK_TANH : s->stick_mode;
    m->w_eps = s->w_eps;
    m->tanh_eps = s->tanh_eps;
    for (j = 0; j < SS_MAX_DOF; j++) {
        uint8_t used = j < p->n;
        uint8_t spring = used && (j > 0 || p->drive == SS_DRIVE_SPEED);
        m->inv_J[j] = used ? 1 / p->J[j] : 0;
        m->k[j] = spring ? p->k[j] : 0;
        m->c[j] = spring ? p->c[j] : 0;
        m->b[j] = used ? p->b[j] : 0;
        m->tc[j] = used ? p->tc[j] : 0;
        m->tc_slope[j] = m->tc[j] / s->w_eps;
        m->tc_on[j] = (m->tc[j] != 0);
    }
    m->motor_R = p->motor_R;
    m->motor_Ke = p->motor_Ke;
    m->motor_Kt = p->motor_Kt;
    m->inv_L = (p->drive == SS_DRIVE_DCMOTOR) ? 1 / p->motor_L : 0;
    m->v_in = 0;
    m->v_supply = p->v_supply;
    m->pi_kp = p->pi_kp;
    m->pi_ki = p->pi_ki;
    m->pi_tmax = p->pi_tmax;
    m->r_eff = p->r_eff;
    m->normal_max = p->normal_max;
    m->w_max = p->w_max;
    m->play_half = 0;
    m->play_on = 0;
    m->u = 0;
    m->normal = 0;
    m->rN = 0;
    for (j = 0; j < SS_LIMIT_NX; j++)
        m->x[j] = 0;
    ss_model_force_step(m, s->h);
    m->turns = 0;
    m->stuck = 0;
    m->slip_dir = 0;
    m->steps = 0;
    return SS_OK;
}

void ss_model_force_step(ss_model *m, ss_real h)
{
    uint8_t j;
    m->h = h;
    for (j = 0; j < SS_MAX_DOF; j++) {
        m->hJ[j] = h * m->inv_J[j];
        m->decay[j] = 1 - m->hJ[j] * m->b[j];
    }
    /* implicit current step: i' = (i + h/L (v - Ke w)) / (1 + h R / L) */
    m->cur_a = 1 / (1 + h * m->inv_L * m->motor_R);
    m->cur_b = h * m->inv_L * m->cur_a;
}

int ss_model_set_play(ss_model *m, ss_real play, ss_fault *fault)
{
    SS_CHECK(fault, m->n, 2, SS_MAX_DOF, SS_E_DOF, SS_F_CHAIN_N, 0);
    SS_CHECK(fault, play, 0, SS_PLAY_MAX, SS_E_GEOMETRY, SS_F_INPUT_PLAY, 1);
    m->play_half = SS_R(0.5) * play;
    m->play_on = (play != 0);
    return SS_OK;
}

int ss_model_set_input(ss_model *m, ss_real u, ss_real normal, ss_fault *fault)
{
    if (m->drive == SS_DRIVE_DCMOTOR)
        SS_CHECK(fault, u, -1, 1, SS_E_INPUT, SS_F_INPUT_U, 0);
    else if (m->drive == SS_DRIVE_TORQUE)
        SS_CHECK(fault, u, SS_R(-1e9), SS_R(1e9), SS_E_INPUT, SS_F_INPUT_U, 0);
    else
        SS_CHECK(fault, u, -m->w_max, m->w_max, SS_E_INPUT, SS_F_INPUT_U, 0);
    SS_CHECK(fault, normal, 0, m->normal_max, SS_E_INPUT, SS_F_INPUT_NORMAL, 0);
    m->u = u;
    m->v_in = u * m->v_supply;
    m->normal = normal;
    m->rN = m->r_eff * normal;
    return SS_OK;
}

/* ---- dynamics ---------------------------------------------------------- */

static ss_real drive_torque(const ss_model *m, const ss_real *x)
{
    switch (m->drive) {
    case SS_DRIVE_DCMOTOR:
        return m->motor_Kt * x[SS_X_I(m)];
    case SS_DRIVE_TORQUE:
        return m->u;
    case SS_DRIVE_PI: {
        ss_real t = m->pi_kp * (m->u - x[SS_X_W(m, 0)]) + m->pi_ki * x[SS_X_INT(m)];
        if (t > m->pi_tmax)
            t = m->pi_tmax;
        if (t < -m->pi_tmax)
            t = -m->pi_tmax;
        return t;
    }
    default:
        return 0;
    }
}

/* Rate of the PI's integral: frozen while the output saturates in the
 * direction the error pushes it (conditional-integration anti-windup). */
static ss_real pi_integral_rate(const ss_model *m, const ss_real *x)
{
    ss_real err = m->u - x[SS_X_W(m, 0)];
    ss_real t = m->pi_kp * err + m->pi_ki * x[SS_X_INT(m)];
    if ((t >= m->pi_tmax && err > 0) || (t <= -m->pi_tmax && err < 0))
        return 0;
    return err;
}

static ss_real bearing_coulomb(const ss_model *m, uint8_t j, ss_real w)
{
    if (SS_ABS_GT(w, m->w_eps))
        return SS_NEG(w) ? -m->tc[j] : m->tc[j];
    return m->tc_slope[j] * w;
}

/* Twist of spring j that strains it: beyond spring 1's free play. */
static ss_real strained_twist(const ss_model *m, uint8_t j, ss_real phi)
{
    if (j != 1 || !m->play_on)
        return phi;
    if (phi > m->play_half)
        return phi - m->play_half;
    if (phi < -m->play_half)
        return phi + m->play_half;
    return 0;
}

/* Spring 1 with free play: nothing within the play. */
static ss_real play_torque(const ss_model *m, ss_real phi, ss_real d)
{
    ss_real s = strained_twist(m, 1, phi);
    return (s == 0) ? 0 : m->k[1] * s + m->c[1] * d;
}

/* Torque of spring j at twist phi and twist rate d. The hot path: without play
 * it costs a byte compare over the plain spring. */
static inline ss_real spring_law(const ss_model *m, uint8_t j, ss_real phi, ss_real d)
{
    if (j == 1 && m->play_on)
        return play_torque(m, phi, d);
    return m->k[j] * phi + m->c[j] * d;
}

/* Torque of spring j on inertia j (positive forward). */
static ss_real spring_torque(const ss_model *m, const ss_real *x, uint8_t j)
{
    const ss_real *w = x + m->n;
    ss_real w_above = (j > 0) ? w[j - 1] : m->u;
    return spring_law(m, j, x[j], w_above - w[j]);
}

ss_real ss_model_external_torque(const ss_model *m, const ss_real *x)
{
    uint8_t j = (uint8_t)(m->n - 1);
    ss_real t = -m->b[j] * x[SS_X_W(m, j)];
    if (j > 0 || m->drive == SS_DRIVE_SPEED)
        t += spring_torque(m, x, j);
    if (j == 0)
        t += drive_torque(m, x);
    if (m->stick_mode != SS_STICK_SWITCH)
        t -= bearing_coulomb(m, j, x[SS_X_W(m, j)]);
    return t;
}

/* Friction element torque on the last inertia (opposes forward motion when
 * positive), given the other torques t_ext on it. With the stick switch the
 * mode dir is fixed for the whole step: +1/-1 slipping forward/backward, 0
 * held at rest. Writes the LuGre rate. */
static ss_real friction_element(const ss_model *m, const ss_real *x, int8_t dir, ss_real t_ext,
                                ss_real *dz)
{
    uint8_t j = (uint8_t)(m->n - 1);
    ss_real w = x[SS_X_W(m, j)];
    *dz = 0;
    if (m->fric.law == SS_FRIC_LUGRE)
        return m->rN * ss_fric_lugre(&m->fric, w, x[SS_X_Z(m)], dz);
    if (m->fric.law == SS_FRIC_ELASTOPLASTIC)
        return m->rN * ss_fric_elastoplastic(&m->fric, w, x[SS_X_Z(m)], dz);
    if (m->stick_mode == SS_STICK_TANH)
        return m->rN * ss_fric_mu_tanh(&m->fric, w, m->tanh_eps);
    if (dir == 0)
        return t_ext; /* the reaction that holds it */
    {
        ss_real kin = m->rN * ss_fric_curve(&m->fric, SS_FABS(w)) + m->tc[j];
        if (dir < 0)
            kin = -kin;
        return m->fric.has_mu_v ? kin + m->rN * m->fric.mu_v * w : kin;
    }
}

void ss_model_deriv(const ss_model *m, const ss_real *x, int8_t dir, ss_real *dx)
{
    uint8_t j, n = m->n, last = (uint8_t)(n - 1);
    const ss_real *w = x + n;
    ss_real s_above = 0, tdrive = drive_torque(m, x);
    if (m->drive == SS_DRIVE_SPEED) {
        s_above = spring_torque(m, x, 0);
        dx[0] = m->u - w[0];
    } else {
        dx[0] = 0;
    }
    for (j = 0; j < n; j++) {
        ss_real s_below = 0, net;
        if (j < last) {
            s_below = spring_torque(m, x, (uint8_t)(j + 1));
            dx[j + 1] = w[j] - w[j + 1];
        }
        net = s_above - s_below - m->b[j] * w[j];
        if (j == 0)
            net += tdrive;
        if (j < last || m->stick_mode != SS_STICK_SWITCH)
            net -= bearing_coulomb(m, j, w[j]);
        if (j == last) {
            ss_real dz;
            net -= friction_element(m, x, dir, net, &dz);
            dx[SS_X_Z(m)] = dz;
        }
        dx[n + j] = net * m->inv_J[j];
        s_above = s_below;
    }
    dx[SS_X_I(m)] = (m->drive == SS_DRIVE_DCMOTOR)
                        ? (m->v_in - m->motor_R * x[SS_X_I(m)] - m->motor_Ke * w[0]) *
                              m->inv_L
                        : 0;
    dx[SS_X_INT(m)] = (m->drive == SS_DRIVE_PI) ? pi_integral_rate(m, x) : 0;
    dx[SS_X_THETA(m)] = w[last];
}

/* Semi-implicit (symplectic) Euler, positions first: twists from the old
 * speeds, speeds from the new twists, then the motor current and the LuGre
 * state implicitly in the new speeds. This is the board's hot path: each
 * relative speed is formed once, bearing viscous loss is folded into the
 * decay factor a_j = 1 - h b_j / J_j, and there are no divisions. */
static void step_euler(ss_model *m)
{
    uint8_t j, n = m->n, last = (uint8_t)(n - 1);
    ss_real *x = m->x, *w = x + n;
    ss_real h = m->h;
    ss_real t_above = drive_torque(m, x);
    x[SS_X_THETA(m)] += h * w[last];
    if (m->drive == SS_DRIVE_SPEED) {
        ss_real d = m->u - w[0];
        x[0] += h * d;
        t_above = m->k[0] * x[0] + m->c[0] * d;
    }
    for (j = 0; j < n; j++) {
        ss_real wj = w[j], net, t_below = 0;
        if (j < last) {
            ss_real d = wj - w[j + 1];
            x[j + 1] += h * d;
            t_below = spring_law(m, (uint8_t)(j + 1), x[j + 1], d);
        }
        net = t_above - t_below;
        /* the friction body's bearing Coulomb loss is part of its stick switch */
        if ((j < last || m->stick_mode != SS_STICK_SWITCH) && m->tc_on[j])
            net -= bearing_coulomb(m, j, wj);
        if (j == last) {
            ss_real dz;
            /* at rest b w = 0, so net is the whole applied torque */
            net -= friction_element(m, x, m->slip_dir, net, &dz);
        }
        w[j] = m->decay[j] * wj + m->hJ[j] * net;
        t_above = t_below;
    }
    if (m->drive == SS_DRIVE_DCMOTOR)
        x[SS_X_I(m)] = m->cur_a * x[SS_X_I(m)] + m->cur_b * (m->v_in - m->motor_Ke * w[0]);
    else if (m->drive == SS_DRIVE_PI)
        x[SS_X_INT(m)] += h * pi_integral_rate(m, x);
    if (m->fric.law == SS_FRIC_LUGRE) {
        ss_real wl = w[last], wa = SS_FABS(wl);
        ss_real g = ss_fric_curve(&m->fric, wa);
        x[SS_X_Z(m)] = (x[SS_X_Z(m)] + h * wl) / (1 + h * m->fric.sigma0 * wa / g);
    } else if (m->fric.law == SS_FRIC_ELASTOPLASTIC) {
        x[SS_X_Z(m)] += h * w[last]; /* elastic; the limit is applied after the step */
    }
}

/* Elasto-plastic contact: a deflection beyond the sliding curve at the new
 * speed slips back to it (the plastic part of the step). */
static void contact_limit(ss_model *m)
{
    ss_real *z = &m->x[SS_X_Z(m)];
    ss_real limit = ss_fric_curve(&m->fric, SS_FABS(m->x[SS_X_W(m, m->n - 1)]));
    if (SS_ABS_GT(m->fric.sigma0 * *z, limit))
        *z = (SS_NEG(*z) ? -limit : limit) / m->fric.sigma0;
}

/* x + a * k into t over the first nx states */
static void axpy(ss_real *t, const ss_real *x, ss_real a, const ss_real *k, uint8_t nx)
{
    uint8_t i;
    for (i = 0; i < nx; i++)
        t[i] = x[i] + a * k[i];
}

/* gcc 12 cannot see that axpy fills t before each read. */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
static void step_rk4(ss_model *m)
{
    ss_real k1[SS_LIMIT_NX], k2[SS_LIMIT_NX], k3[SS_LIMIT_NX], k4[SS_LIMIT_NX], t[SS_LIMIT_NX];
    uint8_t i, nx = (uint8_t)(2 * m->n + 4);
    ss_real h = m->h, h2 = SS_R(0.5) * m->h;
    ss_model_deriv(m, m->x, m->slip_dir, k1);
    axpy(t, m->x, h2, k1, nx);
    ss_model_deriv(m, t, m->slip_dir, k2);
    axpy(t, m->x, h2, k2, nx);
    ss_model_deriv(m, t, m->slip_dir, k3);
    axpy(t, m->x, h, k3, nx);
    ss_model_deriv(m, t, m->slip_dir, k4);
    for (i = 0; i < nx; i++)
        m->x[i] += (h / 6) * (k1[i] + 2 * (k2[i] + k3[i]) + k4[i]);
}
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

void ss_model_step(ss_model *m)
{
    uint8_t last = (uint8_t)(m->n - 1);
    ss_real *wl = &m->x[SS_X_W(m, last)];
    ss_real w_before = *wl;
    ss_real *th = &m->x[SS_X_THETA(m)];

    /* Karnopp switch: at rest, held while the torque needed to stay at rest
     * is within the static limit, else it breaks away in the torque's
     * direction. The mode holds for the whole step. */
    if (m->stick_mode == SS_STICK_SWITCH) {
        if (SS_POS(w_before)) {
            m->slip_dir = 1;
        } else if (SS_NEG(w_before)) {
            m->slip_dir = -1;
        } else {
            ss_real t = ss_model_external_torque(m, m->x);
            ss_real limit = m->rN * m->fric.mu_static + m->tc[last];
            m->slip_dir = (t > limit) ? 1 : ((t < -limit) ? -1 : 0);
        }
        m->stuck = (m->slip_dir == 0);
    }
    if (m->integrator == SS_INT_RK4)
        step_rk4(m);
    else
        step_euler(m);
    if (m->fric.law == SS_FRIC_ELASTOPLASTIC)
        contact_limit(m);

    /* A zero crossing of the slip speed inside the step ends at rest when
     * static friction can hold the body there; otherwise it reverses. */
    if (m->stick_mode == SS_STICK_SWITCH &&
        ((m->slip_dir > 0 && !SS_POS(*wl)) || (m->slip_dir < 0 && !SS_NEG(*wl)))) {
        ss_real w_new = *wl, t, limit = m->rN * m->fric.mu_static + m->tc[last];
        *wl = 0;
        t = ss_model_external_torque(m, m->x);
        if (t > limit || t < -limit)
            *wl = w_new;
    }

    if (!SS_NEG(*th) && !SS_ABS_GT(SS_TWO_PI, *th)) { /* th >= 2 pi */
        *th -= SS_TWO_PI;
        m->turns++;
    } else if (SS_NEG(*th)) {
        *th += SS_TWO_PI;
        m->turns--;
    }
    m->steps++;
}

void ss_model_run(ss_model *m, uint32_t n)
{
    while (n--)
        ss_model_step(m);
}

ss_real ss_model_friction_torque(const ss_model *m)
{
    ss_real dz;
    return friction_element(m, m->x, m->slip_dir, ss_model_external_torque(m, m->x), &dz);
}

ss_real ss_model_angle(const ss_model *m, uint8_t j)
{
    uint8_t i;
    ss_real th = m->x[SS_X_THETA(m)] + SS_TWO_PI * (ss_real)m->turns;
    for (i = (uint8_t)(m->n - 1); i > j; i--)
        th += m->x[SS_X_PHI(m, i)];
    return th;
}

int32_t ss_model_encoder_count(const ss_model *m, uint8_t j, uint16_t cpr)
{
    uint8_t i;
    ss_real th = m->x[SS_X_THETA(m)]; /* within the current turn: keeps float's precision */
    for (i = (uint8_t)(m->n - 1); i > j; i--)
        th += m->x[SS_X_PHI(m, i)];
    return m->turns * (int32_t)cpr + (int32_t)SS_FLOOR(th * ((ss_real)cpr / SS_TWO_PI));
}

ss_real ss_model_energy(const ss_model *m)
{
    uint8_t j;
    ss_real e = 0;
    for (j = 0; j < m->n; j++) {
        ss_real w = m->x[SS_X_W(m, j)];
        ss_real s = strained_twist(m, j, m->x[j]);
        e += SS_R(0.5) * w * w / m->inv_J[j] + SS_R(0.5) * m->k[j] * s * s;
    }
    return e;
}
