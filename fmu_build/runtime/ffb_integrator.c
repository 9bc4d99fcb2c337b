/*
 * ffb_integrator.c - see ffb_integrator.h for the method and the reduced stage solve.
 *
 * Coefficient sources (tests/test_fmu_integrator_tables.py reads the tables below from this
 * file and checks the Rosenbrock order conditions up to order 4):
 *   ROS34PW2: J. Rang, L. Angermann, BIT 45 (2005) 761-787, Table (alpha, gamma, b).
 *   SHAMP4:   L. F. Shampine, ACM TOMS 8 (1982), transformed form as in Hairer & Wanner ROS4.
 *   RODAS4:   Hairer & Wanner, Solving ODEs II, sec. VI.4 (code RODAS), transformed form.
 *   RODAS5P:  G. Steinebach, "Construction of Rosenbrock-Wanner methods for non-linear
 *             partial differential equations" (2023), transformed form; stages 7 and 8 and the
 *             solution continue the stage-6 argument with U6, U7, U8 (stiffly accurate).
 */
#include "ffb_integrator.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ffb_linalg.h"

/* Fixed-size (NZ known at compile time) kernels for the hot loops of the stage solve: with
 * constant trip counts the compiler unrolls and vectorizes them. Same arithmetic, in the same
 * order, as the straightforward loops over n would. */
static void nz_matvec_add(const double *A, double alpha, const double *x, double *y)
{
    int i, j;
    for (j = 0; j < FFB_N_Z; j++) {
        const double xj = alpha * x[j];
        const double *a = A + (size_t)FFB_N_Z * j;
        for (i = 0; i < FFB_N_Z; i++) y[i] += a[i] * xj;
    }
}

static void nz_matvec(const double *A, const double *x, double *y)
{
    int i;
    for (i = 0; i < FFB_N_Z; i++) y[i] = 0.0;
    nz_matvec_add(A, 1.0, x, y);
}

/* Fixed-size LU with partial pivoting (P A = L U, unit lower L; piv[k] is the row swapped with
 * row k; returns k+1 for a zero or non-finite k-th pivot) and in-place Cholesky A = L L^T (lower
 * triangle; returns j+1 when the j-th pivot is not positive). */
static int nz_lu_factor(double *A, int *piv)
{
    int i, j, k;
    for (k = 0; k < FFB_N_Z; k++) {
        double *ck = A + (size_t)FFB_N_Z * k;
        int p = k;
        double amax = fabs(ck[k]);
        for (i = k + 1; i < FFB_N_Z; i++) {
            const double a = fabs(ck[i]);
            if (a > amax) {
                amax = a;
                p = i;
            }
        }
        piv[k] = p;
        if (!(amax > 0.0) || !isfinite(amax)) return k + 1;
        if (p != k) {
            for (j = 0; j < FFB_N_Z; j++) {
                double *cj = A + (size_t)FFB_N_Z * j;
                const double t = cj[k];
                cj[k] = cj[p];
                cj[p] = t;
            }
        }
        {
            const double inv = 1.0 / ck[k];
            for (i = k + 1; i < FFB_N_Z; i++) ck[i] *= inv;
        }
        for (j = k + 1; j < FFB_N_Z; j++) {
            double *cj = A + (size_t)FFB_N_Z * j;
            const double akj = cj[k];
            if (akj != 0.0) {
                for (i = k + 1; i < FFB_N_Z; i++) cj[i] -= ck[i] * akj;
            }
        }
    }
    return 0;
}

static int nz_chol_factor(double *A)
{
    int i, j, k;
    for (j = 0; j < FFB_N_Z; j++) {
        double *cj = A + (size_t)FFB_N_Z * j;
        double d = cj[j], inv;
        if (!(d > 0.0) || !isfinite(d)) return j + 1;
        d = sqrt(d);
        cj[j] = d;
        inv = 1.0 / d;
        for (i = j + 1; i < FFB_N_Z; i++) cj[i] *= inv;
        for (k = j + 1; k < FFB_N_Z; k++) {
            double *ck = A + (size_t)FFB_N_Z * k;
            const double lkj = cj[k];
            for (i = k; i < FFB_N_Z; i++) ck[i] -= cj[i] * lkj;
        }
    }
    return 0;
}

static void nz_lu_solve(const double *LU, const int *piv, double *b)
{
    int i, k;
    for (k = 0; k < FFB_N_Z; k++) {
        const int p = piv[k];
        const double t = b[k];
        b[k] = b[p];
        b[p] = t;
    }
    for (k = 0; k < FFB_N_Z; k++) {
        const double bk = b[k];
        const double *c = LU + (size_t)FFB_N_Z * k;
        for (i = k + 1; i < FFB_N_Z; i++) b[i] -= c[i] * bk;
    }
    for (k = FFB_N_Z - 1; k >= 0; k--) {
        const double *c = LU + (size_t)FFB_N_Z * k;
        const double xk = b[k] / c[k];
        b[k] = xk;
        for (i = 0; i < k; i++) b[i] -= c[i] * xk;
    }
}

/* ---------------------------------------------------------------- coefficient tables */

static const double ros34pw2_gamma = 4.3586652150845900e-01;
static const double ros34pw2_alpha[4][4] = {
    {0.0, 0.0, 0.0, 0.0},
    {8.7173304301691801e-01, 0.0, 0.0, 0.0},
    {8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0},
    {0.0, 0.0, 1.0, 0.0},
};
static const double ros34pw2_Gamma[4][4] = {
    {4.3586652150845900e-01, 0.0, 0.0, 0.0},
    {-8.7173304301691801e-01, 4.3586652150845900e-01, 0.0, 0.0},
    {-9.0338057013044082e-01, 5.4180672388095326e-02, 4.3586652150845900e-01, 0.0},
    {2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01,
     4.3586652150845900e-01},
};
static const double ros34pw2_b[4] = {2.4212380706095346e-01, -1.2232505839045147e+00,
                                     1.5452602553351020e+00, 4.3586652150845900e-01};

static const double shamp4_gamma = 0.5;
static const double shamp4_a[4][4] = {
    {0.0, 0.0, 0.0, 0.0},
    {2.0, 0.0, 0.0, 0.0},
    {48.0 / 25.0, 6.0 / 25.0, 0.0, 0.0},
    {48.0 / 25.0, 6.0 / 25.0, 0.0, 0.0},
};
static const double shamp4_c[4][4] = {
    {0.0, 0.0, 0.0, 0.0},
    {-8.0, 0.0, 0.0, 0.0},
    {372.0 / 25.0, 12.0 / 5.0, 0.0, 0.0},
    {-112.0 / 125.0, -54.0 / 125.0, -2.0 / 5.0, 0.0},
};
static const double shamp4_m[4] = {19.0 / 9.0, 1.0 / 2.0, 25.0 / 108.0, 125.0 / 108.0};

static const double rodas4_gamma = 0.25;
static const double rodas4_a[6][6] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {1.544, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.9466785280815826, 0.2557011698983284, 0.0, 0.0, 0.0, 0.0},
    {3.314825187068521, 2.896124015972201, 0.9986419139977817, 0.0, 0.0, 0.0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0.0, 0.0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 0.0},
};
static const double rodas4_c[6][6] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-5.6688, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-2.430093356833875, -0.2063599157091915, 0.0, 0.0, 0.0, 0.0},
    {-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0.0, 0.0, 0.0},
    {7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0.0, 0.0},
    {8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054, 0.0},
};
static const double rodas4_m[6] = {1.221224509226641, 6.019134481288629, 12.53708332932087,
                                   -0.6878860361058950, 1.0, 1.0};

static const double rodas5p_gamma = 0.21193756319429014;
static const double rodas5p_a6[5] = {-7.502846399306121, 2.561846144803919, -11.627539656261098,
                                     -0.18268767659942256, 0.030198172008377946};
static const double rodas5p_a[8][8] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {2.849394379747939, 0.45842242204463923, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-6.954028509809101, 2.489845061869568, -10.358996098473584, 0.0, 0.0, 0.0, 0.0, 0.0},
    {2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641, 0.0, 0.0,
     0.0, 0.0},
    {-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946, 0.0, 0.0, 0.0},
    {-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946, 1.0, 0.0, 0.0},
    {-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946, 1.0, 1.0, 0.0},
};
static const double rodas5p_c[8][8] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-14.155112264123755, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {-17.97296035885952, -2.859693295451294, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {147.12150275711716, -1.41221402718213, 71.68940251302358, 0.0, 0.0, 0.0, 0.0, 0.0},
    {165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306, 0.0, 0.0,
     0.0, 0.0},
    {24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125,
     -0.6610691825249471, 0.0, 0.0, 0.0},
    {30.91273214028599, -3.1208243349937974, 77.79954646070892, 34.28646028294783,
     -19.097331116725623, -28.087943162872662, 0.0, 0.0},
    {37.80277123390563, -3.2571969029072276, 112.26918849496327, 66.9347231244047,
     -40.06618937091002, -54.66780262877968, -9.48861652309627, 0.0},
};

const char *ffb_method_name(int method)
{
    static const char *const names[FFB_N_METHODS] = FFB_METHOD_NAMES;
    return (method >= 0 && method < FFB_N_METHODS) ? names[method] : NULL;
}

int ffb_method_has_error_estimate(int method)
{
    return method == FFB_METHOD_RODAS4 || method == FFB_METHOD_RODAS5P ||
           method == FFB_METHOD_RODAS4_DAE || method == FFB_METHOD_RODAS5P_DAE;
}

/* Transformed coefficients from (alpha, Gamma, b): a = alpha Gamma^-1, c = -Gamma^-1 (strictly
 * lower), m = b Gamma^-1. */
static void ffb_tableau_from_agb(ffb_tableau *t, int s, double gamma, const double alpha[4][4],
                                 const double Gam[4][4], const double *b)
{
    double Gi[FFB_MAX_STAGES][FFB_MAX_STAGES];
    int i, j, k;
    memset(Gi, 0, sizeof(Gi));
    /* inverse of the lower triangular Gamma, column by column */
    for (j = 0; j < s; j++) {
        for (i = j; i < s; i++) {
            double v = (i == j) ? 1.0 : 0.0;
            for (k = j; k < i; k++) {
                v -= Gam[i][k] * Gi[k][j];
            }
            Gi[i][j] = v / Gam[i][i];
        }
    }
    t->stages = s;
    t->gamma = gamma;
    for (i = 0; i < s; i++) {
        for (j = 0; j < s; j++) {
            double v = 0.0;
            for (k = 0; k < s; k++) {
                v += alpha[i][k] * Gi[k][j];
            }
            t->a[i][j] = (j < i) ? v : 0.0;
            t->c[i][j] = (j < i) ? -Gi[i][j] : 0.0;
        }
        {
            double v = 0.0;
            for (k = 0; k < s; k++) {
                v += b[k] * Gi[k][i];
            }
            t->m[i] = v;
        }
    }
}

static void ffb_tableau_copy(ffb_tableau *t, int s, double gamma, const double *a,
                             const double *c, const double *m)
{
    int i, j;
    t->stages = s;
    t->gamma = gamma;
    for (i = 0; i < s; i++) {
        for (j = 0; j < s; j++) {
            t->a[i][j] = a[i * s + j];
            t->c[i][j] = c[i * s + j];
        }
        t->m[i] = m[i];
    }
}

static int ffb_tableau_init(ffb_tableau *t, int method)
{
    int i, j;
    memset(t, 0, sizeof(*t));
    t->method = method;
    switch (method) {
    case FFB_METHOD_ROS34PW2:
        ffb_tableau_from_agb(t, 4, ros34pw2_gamma, ros34pw2_alpha, ros34pw2_Gamma, ros34pw2_b);
        t->order = 3;
        break;
    case FFB_METHOD_SHAMP4:
        ffb_tableau_copy(t, 4, shamp4_gamma, &shamp4_a[0][0], &shamp4_c[0][0], shamp4_m);
        t->order = 4;
        break;
    case FFB_METHOD_RODAS4:
    case FFB_METHOD_RODAS4_DAE:
        ffb_tableau_copy(t, 6, rodas4_gamma, &rodas4_a[0][0], &rodas4_c[0][0], rodas4_m);
        t->order = 4;
        break;
    case FFB_METHOD_RODAS5P:
    case FFB_METHOD_RODAS5P_DAE: {
        double m[8];
        int k;
        for (k = 0; k < 5; k++) m[k] = rodas5p_a6[k];
        m[5] = m[6] = m[7] = 1.0;
        ffb_tableau_copy(t, 8, rodas5p_gamma, &rodas5p_a[0][0], &rodas5p_c[0][0], m);
        t->order = 5;
        break;
    }
    default:
        return -1;
    }
    t->name = ffb_method_name(method);
    t->dae = (method == FFB_METHOD_RODAS4_DAE || method == FFB_METHOD_RODAS5P_DAE);
    for (i = 1; i < t->stages; i++) {
        int same = 1;
        for (j = 0; j < t->stages; j++) {
            if (t->a[i][j] != t->a[i - 1][j]) {
                same = 0;
                break;
            }
        }
        t->reuse_prev[i] = same;
    }
    return 0;
}

/* ---------------------------------------------------------------- state */

const char *ffb_integ_state_check(const ffb_integ_state *st, char *buf, size_t n)
{
    const double stats[6] = {st->n_steps, st->n_feval, st->n_jac,
                             st->n_lu,    st->n_restarts, st->n_rejected};
    const size_t nm = (size_t)FFB_N_Z * FFB_N_Z;
    int k;
    if ((st->jac_valid != 0 && st->jac_valid != 1) || (st->w_valid != 0 && st->w_valid != 1) ||
        (st->error_control != 0 && st->error_control != 1) || st->error_norm < 0 ||
        st->error_norm >= FFB_N_ERRNORMS ||
        st->jac_age < 0) {
        snprintf(buf, n,
                 "integrator flags out of range (jacobian %d, factorization %d, age %d, error "
                 "norm %d)",
                 st->jac_valid, st->w_valid, st->jac_age, st->error_norm);
        return buf;
    }
    if (!ffb_all_finite(st->tau_prev, 2) || !isfinite(st->h_next) || !(st->h_next >= 0.0) ||
        !isfinite(st->h_jump) || !(st->h_jump >= 0.0) || !isfinite(st->w_h) ||
        !(st->w_h >= 0.0) || (st->w_valid && !(st->w_h > 0.0))) {
        snprintf(buf, n, "integrator memory out of range (h_next %g, h_jump %g, w_h %g)",
                 st->h_next, st->h_jump, st->w_h);
        return buf;
    }
    if (!ffb_all_finite(st->M0, nm) || !ffb_all_finite(st->C0, nm) ||
        !ffb_all_finite(st->K0, nm) || !ffb_all_finite(st->W, nm)) {
        snprintf(buf, n, "the frozen Jacobian or its factorization is not finite");
        return buf;
    }
    for (k = 0; k < 6; k++) {
        if (!isfinite(stats[k]) || !(stats[k] >= 0.0)) {
            snprintf(buf, n, "integrator statistic %d = %g is not a count", k, stats[k]);
            return buf;
        }
    }
    for (k = 0; k < FFB_N_Z; k++) {
        const int lo = st->w_valid ? k : 0;
        if (st->piv[k] < lo || st->piv[k] >= FFB_N_Z) {
            snprintf(buf, n, "pivot index %d of row %d is outside %d..%d", st->piv[k], k, lo,
                     FFB_N_Z - 1);
            return buf;
        }
    }
    for (k = FFB_N_Z; k < (int)(sizeof(st->piv) / sizeof(st->piv[0])); k++) {
        if (st->piv[k] != 0) {
            snprintf(buf, n, "spare pivot slot is %d, not 0", st->piv[k]);
            return buf;
        }
    }
    return NULL;
}

void ffb_integ_invalidate(ffb_integ_state *st)
{
    st->jac_valid = 0;
    st->w_valid = 0;
}

int ffb_accelerations(ffb_model_work *mw, int form, const double *x, const double *tau,
                      const double *p, double *Ms, double *zdd)
{
    if (ffb_eval_mass(mw, form, x, p, Ms) != 0) return FFB_INTEG_MODEL;
    if (ffb_eval_force(mw, form, x, tau, p, zdd) != 0) return FFB_INTEG_MODEL;
    if (!ffb_all_finite(zdd, FFB_N_Z)) return FFB_INTEG_NONFINITE;
    if (nz_chol_factor(Ms) != 0) return FFB_INTEG_MASS_NOT_SPD;
    ffb_chol_solve(Ms, FFB_N_Z, zdd);
    if (!ffb_all_finite(zdd, FFB_N_Z)) return FFB_INTEG_NONFINITE;
    return FFB_INTEG_OK;
}

/* F(x) = [M^-1 f; z'] into Fx. */
static int ffb_rhs(ffb_integ_scratch *sc, ffb_model_work *mw, int form, const double *x,
                   const double *tau, const double *p, double *Fx)
{
    int rc = ffb_accelerations(mw, form, x, tau, p, sc->Ms, Fx);
    if (rc != FFB_INTEG_OK) return rc;
    memcpy(Fx + FFB_N_Z, x, sizeof(double) * FFB_N_Z);
    return FFB_INTEG_OK;
}

/* Jacobian at x: M0 = M(x), [C0 | K0] = d(M a - f)/dx at a = M^-1 f. */
static int ffb_refresh_jacobian(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw,
                                int form, const double *p, const double *tau, const double *x)
{
    if (ffb_eval_mass(mw, form, x, p, st->M0) != 0) return FFB_INTEG_MODEL;
    if (ffb_eval_force(mw, form, x, tau, p, sc->acc) != 0) return FFB_INTEG_MODEL;
    if (!ffb_all_finite(sc->acc, FFB_N_Z)) return FFB_INTEG_NONFINITE;
    memcpy(sc->Ms, st->M0, sizeof(double) * FFB_N_Z * FFB_N_Z);
    if (nz_chol_factor(sc->Ms) != 0) return FFB_INTEG_MASS_NOT_SPD;
    ffb_chol_solve(sc->Ms, FFB_N_Z, sc->acc);
    if (!ffb_all_finite(sc->acc, FFB_N_Z)) return FFB_INTEG_NONFINITE;
    /* F(x) is a by-product: the first stage of the next substep from x reuses it */
    memcpy(sc->F0, sc->acc, sizeof(double) * FFB_N_Z);
    memcpy(sc->F0 + FFB_N_Z, x, sizeof(double) * FFB_N_Z);
    sc->f0_valid = 1;
    if (ffb_eval_resjac(mw, form, x, tau, sc->acc, p, sc->J) != 0) return FFB_INTEG_MODEL;
    if (!ffb_all_finite(sc->J, (size_t)FFB_N_Z * FFB_N_X)) return FFB_INTEG_NONFINITE;
    memcpy(st->C0, sc->J, sizeof(double) * FFB_N_Z * FFB_N_Z);
    memcpy(st->K0, sc->J + FFB_N_Z * FFB_N_Z, sizeof(double) * FFB_N_Z * FFB_N_Z);
    st->jac_valid = 1;
    st->jac_age = 0;
    st->w_valid = 0;
    st->n_jac += 1.0;
    return FFB_INTEG_OK;
}

static int ffb_factor_w(ffb_integ_state *st, double hg, double h)
{
    int k;
    const double hg2 = hg * hg;
    for (k = 0; k < FFB_N_Z * FFB_N_Z; k++) {
        st->W[k] = st->M0[k] + hg * st->C0[k] + hg2 * st->K0[k];
    }
    st->n_lu += 1.0;
    if (nz_lu_factor(st->W, st->piv) != 0) {
        st->w_valid = 0;
        return FFB_INTEG_SINGULAR;
    }
    st->w_valid = 1;
    st->w_h = h;
    return FFB_INTEG_OK;
}

/* One substep of size h from x into sc->xnew. */
static int ffb_substep(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw, int form,
                       const double *p, const double *tau, const double *x, double h)
{
    const ffb_tableau *t = &sc->tab;
    const double hg = h * t->gamma;
    const double inv_h = 1.0 / h;
    int i, j, k, rc;

    for (i = 0; i < t->stages; i++) {
        double *Ui = sc->U[i];
        double *Rv = sc->R;
        double *Rz = sc->R + FFB_N_Z;
        /* stage argument and F */
        if (i == 0 && sc->f0_valid) {
            memcpy(sc->F, sc->F0, sizeof(double) * FFB_N_X);
            sc->f0_valid = 0;
        } else if (i == 0 || !t->reuse_prev[i]) {
            memcpy(sc->Y, x, sizeof(double) * FFB_N_X);
            for (j = 0; j < i; j++) {
                const double aij = t->a[i][j];
                if (aij != 0.0) {
                    for (k = 0; k < FFB_N_X; k++) sc->Y[k] += aij * sc->U[j][k];
                }
            }
            rc = ffb_rhs(sc, mw, form, sc->Y, tau, p, sc->F);
            if (rc != FFB_INTEG_OK) return rc;
            st->n_feval += 1.0;
        }
        /* R = F + sum c_ij / h U_j */
        memcpy(sc->R, sc->F, sizeof(double) * FFB_N_X);
        for (j = 0; j < i; j++) {
            const double cij = t->c[i][j] * inv_h;
            if (cij != 0.0) {
                for (k = 0; k < FFB_N_X; k++) sc->R[k] += cij * sc->U[j][k];
            }
        }
        /* reduced solve: W U_v = hg (M0 R_v - hg K0 R_z), U_z = hg (R_z + U_v) */
        nz_matvec(st->M0, Rv, sc->rhs);
        nz_matvec_add(st->K0, -hg, Rz, sc->rhs);
        for (k = 0; k < FFB_N_Z; k++) sc->rhs[k] *= hg;
        nz_lu_solve(st->W, st->piv, sc->rhs);
        for (k = 0; k < FFB_N_Z; k++) {
            Ui[k] = sc->rhs[k];
            Ui[FFB_N_Z + k] = hg * (Rz[k] + sc->rhs[k]);
        }
    }
    memcpy(sc->xnew, x, sizeof(double) * FFB_N_X);
    for (i = 0; i < t->stages; i++) {
        const double mi = t->m[i];
        for (k = 0; k < FFB_N_X; k++) sc->xnew[k] += mi * sc->U[i][k];
    }
    if (!ffb_all_finite(sc->xnew, FFB_N_X)) return FFB_INTEG_NONFINITE;
    for (k = 0; k < FFB_N_U; k++) {
        if (fabs(sc->xnew[FFB_X_U + k]) > FFB_U_LIMIT) return FFB_INTEG_OUT_OF_RANGE;
    }
    st->n_steps += 1.0;
    return FFB_INTEG_OK;
}

/* One substep in the DAE form. Unknowns y = (z, v, a) with a = M^-1 f consistent at x (taken
 * from sc->F0, which the caller guarantees). Stage equation (transformed, B = diag(I, I, 0)):
 *   (B/(hg) - G_y) U_i = G(Y_i) + B sum_j (c_ij/h) U_j,   G = (v, a, f - M a),
 * reduced with the same W = M0 + hg C0 + hg^2 K0:
 *   W U_a = R_a - hg K0 R_z - hg (C0 + hg K0) R_v,  U_v = hg (R_v + U_a),  U_z = hg (R_z + U_v). */
static int ffb_substep_dae(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw,
                           int form, const double *p, const double *tau, const double *x,
                           double h)
{
    const ffb_tableau *t = &sc->tab;
    const int nz = FFB_N_Z;
    const double hg = h * t->gamma;
    const double inv_h = 1.0 / h;
    double y0[3 * FFB_N_Z];
    int i, j, k;

    /* y0 = (z, v, a) */
    memcpy(y0, x + nz, sizeof(double) * nz);
    memcpy(y0 + nz, x, sizeof(double) * nz);
    memcpy(y0 + 2 * nz, sc->F0, sizeof(double) * nz);
    sc->f0_valid = 0;
    for (k = 0; k < nz * nz; k++) sc->P[k] = st->C0[k] + hg * st->K0[k];

    for (i = 0; i < t->stages; i++) {
        double *Ui = sc->Ud[i];
        double Rz[FFB_N_Z], Rv[FFB_N_Z];
        /* stage argument Y_i = y0 + sum a_ij U_j */
        memcpy(sc->Yd, y0, sizeof(y0));
        for (j = 0; j < i; j++) {
            const double aij = t->a[i][j];
            if (aij != 0.0) {
                for (k = 0; k < 3 * nz; k++) sc->Yd[k] += aij * sc->Ud[j][k];
            }
        }
        /* residual of the algebraic equation: ra = f(Y) - M(Y) a_Y; the state layout of the
         * generated functions is x = [v; z] */
        if (i == 0) {
            /* consistent start: f - M a = 0 up to round-off, by construction of a */
            for (k = 0; k < nz; k++) sc->ra[k] = 0.0;
        } else if (!t->reuse_prev[i]) {
            double xs[FFB_N_X];
            memcpy(xs, sc->Yd + nz, sizeof(double) * nz);
            memcpy(xs + nz, sc->Yd, sizeof(double) * nz);
            if (ffb_eval_residual(mw, form, xs, tau, sc->Yd + 2 * nz, p, sc->ra) != 0) {
                return FFB_INTEG_MODEL;
            }
            if (!ffb_all_finite(sc->ra, FFB_N_Z)) return FFB_INTEG_NONFINITE;
            st->n_feval += 1.0;
        }
        /* differential rows: R_z = v_Y + sum c_ij/h U_z,j ; R_v = a_Y + sum c_ij/h U_v,j */
        for (k = 0; k < nz; k++) {
            Rz[k] = sc->Yd[nz + k];
            Rv[k] = sc->Yd[2 * nz + k];
        }
        for (j = 0; j < i; j++) {
            const double cij = t->c[i][j] * inv_h;
            if (cij != 0.0) {
                for (k = 0; k < nz; k++) {
                    Rz[k] += cij * sc->Ud[j][k];
                    Rv[k] += cij * sc->Ud[j][nz + k];
                }
            }
        }
        memcpy(sc->rhs, sc->ra, sizeof(double) * nz);
        nz_matvec_add(st->K0, -hg, Rz, sc->rhs);
        nz_matvec_add(sc->P, -hg, Rv, sc->rhs);
        nz_lu_solve(st->W, st->piv, sc->rhs);
        for (k = 0; k < nz; k++) {
            const double ua = sc->rhs[k];
            const double uv = hg * (Rv[k] + ua);
            Ui[2 * nz + k] = ua;
            Ui[nz + k] = uv;
            Ui[k] = hg * (Rz[k] + uv);
        }
    }
    /* x_new = [v; z] of y0 + sum m_i U_i (the new a is recomputed consistently next time) */
    for (k = 0; k < nz; k++) {
        double zk = y0[k], vk = y0[nz + k];
        for (i = 0; i < t->stages; i++) {
            zk += t->m[i] * sc->Ud[i][k];
            vk += t->m[i] * sc->Ud[i][nz + k];
        }
        sc->xnew[nz + k] = zk;
        sc->xnew[k] = vk;
    }
    if (!ffb_all_finite(sc->xnew, FFB_N_X)) return FFB_INTEG_NONFINITE;
    for (k = 0; k < FFB_N_U; k++) {
        if (fabs(sc->xnew[FFB_X_U + k]) > FFB_U_LIMIT) return FFB_INTEG_OUT_OF_RANGE;
    }
    st->n_steps += 1.0;
    return FFB_INTEG_OK;
}

static const char *ffb_integ_reason(int rc)
{
    switch (rc) {
    case FFB_INTEG_MASS_NOT_SPD: return "mass matrix not positive definite";
    case FFB_INTEG_NONFINITE: return "non-finite state, force or Jacobian (divergence)";
    case FFB_INTEG_SINGULAR: return "singular Newton matrix M + hgC + (hg)^2 K";
    case FFB_INTEG_MODEL: return "a generated model function failed";
    case FFB_INTEG_BAD_SETTINGS: return "invalid integrator settings";
    case FFB_INTEG_OUT_OF_RANGE:
        return "an elastic displacement exceeds 1 m or 1 rad (outside the model's validity: "
               "divergence or absurd load)";
    case FFB_INTEG_WORK_LIMIT: return "maximum work per step reached";
    case FFB_INTEG_WORKING_MODE:
        return "the mechanism left the elbow-out working mode (sB <= 0 or sD >= 0, or B = D: "
               "the cranks passed a singular pose)";
    default: return "unknown failure";
    }
}

/* The crank angles of x still describe the elbow-out working mode the run started in (the
 * assembly indicators of the rigid kinematics: h2 > 0, sB > 0, sD < 0; see
 * fmu_build/model/kinematics.py). Leaving it means passing a singular pose (B = D or the
 * links 2-3 stretched), where the model's kinematics change branch. */
static int ffb_check_working_mode(ffb_model_work *mw, const double *p, const double *x)
{
    double chk[3];
    if (ffb_eval_assembly(mw, x + FFB_X_Q, p, chk) != 0) return FFB_INTEG_MODEL;
    if (!(chk[0] > 0.0) || !(chk[1] > 0.0) || !(chk[2] < 0.0)) return FFB_INTEG_WORKING_MODE;
    return FFB_INTEG_OK;
}

/* One substep of size h from x (Jacobian refresh and W factorization as configured); on
 * success x is advanced. jac_at_x: the frozen Jacobian and sc->F0 already belong to this x and
 * tau (a retry after a rejected substep from the same point), so a refresh would recompute the
 * same numbers: it is skipped. */
static int ffb_one_substep(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw,
                           int form, const double *p, const double *tau, double *x, double h,
                           int jac_at_x)
{
    int rc;
    if (jac_at_x && st->jac_valid) {
        sc->f0_valid = 1; /* F0 is F(x): the substep only read it */
    } else if (st->jac_interval == 0) {
        rc = ffb_refresh_jacobian(st, sc, mw, form, p, tau, x);
        if (rc != FFB_INTEG_OK) return rc;
    }
    if (!st->w_valid || st->w_h != h) {
        rc = ffb_factor_w(st, h * sc->tab.gamma, h);
        if (rc != FFB_INTEG_OK) return rc;
    }
    if (sc->tab.dae) {
        if (!sc->f0_valid) {
            /* consistent accelerations at the substep start */
            rc = ffb_accelerations(mw, form, x, tau, p, sc->Ms, sc->F0);
            if (rc != FFB_INTEG_OK) return rc;
            st->n_feval += 1.0;
        }
        rc = ffb_substep_dae(st, sc, mw, form, p, tau, x, h);
    } else {
        rc = ffb_substep(st, sc, mw, form, p, tau, x, h);
    }
    if (rc != FFB_INTEG_OK) return rc;
    rc = ffb_check_working_mode(mw, p, sc->xnew);
    if (rc != FFB_INTEG_OK) return rc;
    memcpy(x, sc->xnew, sizeof(double) * FFB_N_X);
    return FFB_INTEG_OK;
}

/* Weighted RMS norm of the embedded error estimate of a stiffly accurate method (the last
 * stage increment), positions against tol, velocities against tol * FFB_ERR_OMEGA. With
 * FFB_ERRNORM_FILTERED the estimate e is first replaced by w = (I - hg A)^-1 e, reduced like a
 * stage: W w_v = M0 e_v - hg K0 e_z, w_z = e_z + hg w_v (W of the substep just taken). */
static double ffb_err_norm(const ffb_integ_state *st, ffb_integ_scratch *sc, double h)
{
    const int s = sc->tab.stages - 1;
    const double tol = st->tol;
    double acc = 0.0, ez[FFB_N_Z], ev[FFB_N_Z];
    int k;
    for (k = 0; k < FFB_N_Z; k++) {
        if (sc->tab.dae) {
            ez[k] = sc->Ud[s][k];
            ev[k] = sc->Ud[s][FFB_N_Z + k];
        } else {
            ev[k] = sc->U[s][k];
            ez[k] = sc->U[s][FFB_N_Z + k];
        }
    }
    if (st->error_norm == FFB_ERRNORM_FILTERED) {
        const double hg = h * sc->tab.gamma;
        nz_matvec(st->M0, ev, sc->rhs);
        nz_matvec_add(st->K0, -hg, ez, sc->rhs);
        nz_lu_solve(st->W, st->piv, sc->rhs);
        for (k = 0; k < FFB_N_Z; k++) {
            ev[k] = sc->rhs[k];
            ez[k] += hg * sc->rhs[k];
        }
    }
    for (k = 0; k < FFB_N_Z; k++) {
        const double pz = ez[k] / tol, pv = ev[k] / (tol * FFB_ERR_OMEGA);
        acc += pz * pz + pv * pv;
    }
    return sqrt(acc / (2.0 * FFB_N_Z));
}

/* Error-controlled substeps over H (RODAS methods, stiffly accurate: err = last stage).
 * restart: the input jumped by more than restart_dtau (graded start from hmax / 2^L); changed:
 * it changed by less. A changed input starts a transient again, so its first substep starts
 * from h_jump, what the first substep after the previous small change proposed for itself,
 * instead of from the step the quiet end of the last call proposed (which the new transient
 * would reject). */
static int ffb_advance_adaptive(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw,
                                int form, const double *p, const double *tau, double *x,
                                double H, int restart, int changed, long *n_tried,
                                double *t_done, char *msg, size_t msg_len)
{
    const double expo = 1.0 / (double)sc->tab.order; /* embedded order + 1 */
    const double hmin = fmin(st->hmin, st->hmax);
    double t = 0.0, h, hprop;
    int rc = FFB_INTEG_OK, nrej = 0, retry = 0, first = 1;
    double xsave[FFB_N_X];
    h = (st->h_next > 0.0) ? st->h_next : st->hmax;
    if (changed && st->h_jump > 0.0 && st->h_jump < h) h = st->h_jump;
    if (restart) h = ldexp(st->hmax, -st->restart_levels);
    if (h > st->hmax) h = st->hmax;
    if (h < hmin) h = hmin;
    while (t < H) {
        double hk = h, err;
        int last = 0;
        if (++*n_tried > FFB_MAX_SUBSTEPS) {
            rc = FFB_INTEG_WORK_LIMIT;
            break;
        }
        if (t + hk >= H * (1.0 - 1e-12)) {
            hk = H - t;
            last = 1;
        } else if (t + 1.5 * hk > H) {
            hk = 0.5 * (H - t); /* avoid a sliver at the end */
        }
        memcpy(xsave, x, sizeof(xsave));
        rc = ffb_one_substep(st, sc, mw, form, p, tau, x, hk, retry && st->jac_interval == 0);
        if (rc != FFB_INTEG_OK) {
            memcpy(x, xsave, sizeof(xsave));
            break;
        }
        err = ffb_err_norm(st, sc, hk);
        if (!(err <= 1.0) && isfinite(err) && hk <= hmin * (1.0 + 1e-12)) {
            err = 1.0; /* at the floor: accept (bounded cost after input jumps) */
        }
        if (!(err <= 1.0)) {
            /* reject: restore and shrink; the retry starts from the same point */
            memcpy(x, xsave, sizeof(xsave));
            st->n_rejected += 1.0;
            retry = 1;
            if (!isfinite(err)) err = 1e6;
            h = hk * fmax(0.2, 0.9 * pow(err, -expo));
            if (h < hmin) h = hmin;
            if (++nrej > 50 || h < 1e-12 * H || h < FFB_MIN_STEP) {
                snprintf(msg, msg_len, "error control failed: step size %g too small at t + %g",
                         h, t);
                *t_done = t;
                return FFB_INTEG_NONFINITE;
            }
            continue;
        }
        nrej = 0; /* consecutive rejections */
        retry = 0;
        t = last ? H : t + hk;
        *t_done = t;
        hprop = hk * fmin(4.0, fmax(0.2, 0.9 * pow(fmax(err, 1e-10), -expo)));
        if (first && changed && !restart) st->h_jump = hprop;
        first = 0;
        if (!last || hprop < h) h = hprop;
        if (h > st->hmax) h = st->hmax;
    }
    if (rc == FFB_INTEG_WORK_LIMIT) {
        snprintf(msg, msg_len,
                 "%s: %ld substeps (the maximum per call) advanced only to t + %g of H = %g; "
                 "use a shorter communication step",
                 ffb_integ_reason(rc), FFB_MAX_SUBSTEPS, t, H);
        return rc;
    }
    if (rc != FFB_INTEG_OK) {
        snprintf(msg, msg_len, "%s at t + %g (h = %g)", ffb_integ_reason(rc), t, h);
        return rc;
    }
    st->h_next = h;
    return FFB_INTEG_OK;
}

int ffb_integ_advance(ffb_integ_state *st, ffb_integ_scratch *sc, ffb_model_work *mw, int form,
                      const double *p, const double *tau, double *x, double H, double *t_done,
                      char *msg, size_t msg_len)
{
    long n, k;
    double h, hk = 0.0, done = 0.0;
    int rc = FFB_INTEG_OK, restart, changed, lev, nsub = 0;

    *t_done = 0.0;
    if (msg_len > 0) msg[0] = '\0';
    if (H > 0.0 && H < FFB_MIN_STEP) {
        if (H < DBL_MIN) {
            snprintf(msg, msg_len,
                     "step size H = %g s is subnormal: too small to integrate (the smallest "
                     "step is %g s)",
                     H, FFB_MIN_STEP);
        } else {
            snprintf(msg, msg_len, "step size H = %g s is below the smallest step %g s", H,
                     FFB_MIN_STEP);
        }
        return FFB_INTEG_BAD_SETTINGS;
    }
    if (!(H > 0.0) || !isfinite(H) || !(st->hmax >= FFB_MIN_STEP) || !isfinite(st->hmax) ||
        st->jac_interval < 0 || st->restart_levels < 0 ||
        st->restart_levels > FFB_MAX_RESTART_LEVELS || !(st->restart_dtau >= 0.0) ||
        (st->error_control && !(st->tol > 0.0)) || !isfinite(st->tol) || !(st->hmin >= 0.0) ||
        !isfinite(st->hmin)) {
        snprintf(msg, msg_len,
                 "%s (H = %g, hmax = %g, jacobian_interval = %d, restart_levels = %d, "
                 "restart_dtau = %g, tol = %g, hmin = %g)",
                 ffb_integ_reason(FFB_INTEG_BAD_SETTINGS), H, st->hmax, st->jac_interval,
                 st->restart_levels, st->restart_dtau, st->tol, st->hmin);
        return FFB_INTEG_BAD_SETTINGS;
    }
    if (sc->tab_method != st->method) {
        if (ffb_tableau_init(&sc->tab, st->method) != 0) {
            sc->tab_method = -1;
            snprintf(msg, msg_len, "unknown integrator method %d", st->method);
            return FFB_INTEG_BAD_SETTINGS;
        }
        sc->tab_method = st->method;
    }
    {
        /* equal substeps no longer than hmax (a relative slack avoids an extra step from
         * round-off, e.g. 1e-3 / 2.5e-4) */
        const double r = ceil((H / st->hmax) * (1.0 - 1e-12));
        /* compared as a double: the cast to long is done only once it is known to fit */
        if (!(r <= (double)FFB_MAX_SUBSTEPS)) {
            snprintf(msg, msg_len,
                     "the step H = %g s needs %g substeps of integrator_hmax = %g s, more than "
                     "the maximum of %ld per doStep: use a shorter communication step",
                     H, r, st->hmax, FFB_MAX_SUBSTEPS);
            return FFB_INTEG_BAD_SETTINGS;
        }
        n = (long)r;
        if (n < 1) n = 1;
        h = H / (double)n;
    }
    /* A jump of the input excites the fast (1-8 kHz) modes; a transient that the regular
     * substep does not resolve leaves a rigid-body rate error behind. After a jump larger than
     * restart_dtau, the first regular substep is replaced by graded ones:
     * h/2^L, h/2^L, h/2^(L-1), ..., h/2 (same total). */
    restart = st->restart_levels > 0 &&
              (fabs(tau[0] - st->tau_prev[0]) > st->restart_dtau ||
               fabs(tau[1] - st->tau_prev[1]) > st->restart_dtau);
    sc->f0_valid = 0;
    if (st->jac_interval >= 1 && (!st->jac_valid || st->jac_age >= st->jac_interval)) {
        rc = ffb_refresh_jacobian(st, sc, mw, form, p, tau, x);
    }
    if (st->error_control && rc == FFB_INTEG_OK) {
        if (!ffb_method_has_error_estimate(sc->tab.method)) {
            snprintf(msg, msg_len,
                     "error control (integrator_error_control = 1) needs a RODAS method");
            return FFB_INTEG_BAD_SETTINGS;
        }
        if (restart) st->n_restarts += 1.0;
        long n_tried = 0;
        changed = tau[0] != st->tau_prev[0] || tau[1] != st->tau_prev[1];
        rc = ffb_advance_adaptive(st, sc, mw, form, p, tau, x, H, restart, changed, &n_tried,
                                  t_done, msg, msg_len);
        if (rc != FFB_INTEG_OK) {
            ffb_integ_invalidate(st);
            return rc;
        }
        st->tau_prev[0] = tau[0];
        st->tau_prev[1] = tau[1];
        st->jac_age += 1;
        *t_done = H;
        return FFB_INTEG_OK;
    }
    for (k = 0; k < n && rc == FFB_INTEG_OK; k++) {
        if (k == 0 && restart) {
            for (lev = st->restart_levels; lev >= 1 && rc == FFB_INTEG_OK; lev--) {
                const int reps = (lev == st->restart_levels) ? 2 : 1;
                int r;
                hk = ldexp(h, -lev);
                for (r = 0; r < reps && rc == FFB_INTEG_OK; r++) {
                    rc = ffb_one_substep(st, sc, mw, form, p, tau, x, hk, 0);
                    if (rc == FFB_INTEG_OK) {
                        done += hk;
                        nsub++;
                    }
                }
            }
            st->n_restarts += 1.0;
        } else {
            hk = h;
            rc = ffb_one_substep(st, sc, mw, form, p, tau, x, h, 0);
            if (rc == FFB_INTEG_OK) {
                done = (double)(k + 1) * h;
                nsub++;
            }
        }
        *t_done = done;
    }
    if (rc != FFB_INTEG_OK) {
        ffb_integ_invalidate(st);
        snprintf(msg, msg_len, "%s in substep %d (h = %g) of the step H = %g",
                 ffb_integ_reason(rc), nsub + 1, hk, H);
        return rc;
    }
    st->tau_prev[0] = tau[0];
    st->tau_prev[1] = tau[1];
    st->jac_age += 1;
    *t_done = H;
    return FFB_INTEG_OK;
}
