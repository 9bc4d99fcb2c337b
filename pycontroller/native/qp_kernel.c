/*
 * The MPC's constrained step in C: the constraint-activity gate and the exact dual active-set
 * solve of the hard-bounded QP (the method of pycontroller/active_set.py, without caches).
 *
 * Problem over the moves x (n,), P positive definite, r one-sided rows:
 *
 *     min 1/2 x' P x + q' x    subject to    A x + c <= b
 *
 * given by the unconstrained minimizer x_u = -P^-1 q and the excess e = A x_u + c - b (r,).
 * Per Hessian the caller supplies M = A P^-1 A' (r, r) and G = P^-1 A' (n, r), row-major.
 * For an active set I, M_II nu = e_I, x = x_u - G_I nu, excess e - M_I nu.
 *
 * Goldfarb-Idnani dual steps: start from the previous optimal set (shifted one step, less the
 * rows whose multiplier is negative), add the most violated row, drop a row whose multiplier
 * reaches 0 first (partial step), add rows only while independent of the set (Schur complement
 * > 1e-10 M_pp). M_II is factored (Cholesky) afresh whenever the set changes: the sets have at
 * most n rows, so a factorization is at most n^3/6 flops; the final set's optimum is one exact
 * solve with that factorization.
 *
 * Everything lives in the caller's struct (no global state): several MPCs per process are
 * independent. C99.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef struct {
    /* dimensions and settings */
    int n;          /* moves (nd) */
    int m;          /* inputs */
    int r4;         /* rows of the gate, over [dW; w(k-1)] (4 nd) */
    int r;          /* rows of the exact solve (the merged first-move rows: r4 - 2 m) */
    int npar;       /* merged row pairs (2 m) */
    int max_iter;   /* dual steps per solve */
    int use_shift;  /* warm start shifted one step (shift1, shift2) */
    int pad_;
    double tol;     /* a row is violated when its excess exceeds tol */
    /* problem data, caller-owned, row-major */
    const double *rows;    /* r4 x (n + m) */
    const double *b4;      /* r4 */
    const double *M;       /* r x r */
    const double *G;       /* n x r */
    const int *keep;       /* r: gate row of each exact row */
    const int *par_pos;    /* npar: exact row of each merged pair */
    const int *par_inc;    /* npar: its increment row (gate) */
    const int *par_tor;    /* npar: its torque row (gate) */
    const int *shift1;     /* r: source row one step earlier (r: none) */
    const int *shift2;     /* r: second source row (r: none) */
    const double *dmin, *dmax, *tmin, *tmax;   /* m: bounds of the first move */
    /* inputs */
    const double *dW;      /* n: unconstrained minimizer x_u */
    const double *w_prev;  /* m: previous torque deviation */
    /* outputs */
    double *x;             /* n: optimal moves */
    double *d0;            /* m: first move clipped to the hard bounds */
    double *e4;            /* r4: excess of the gate rows at x_u */
    double *nu;            /* r: multipliers of the active rows (first n_active) */
    int *active;           /* r: the active rows (first n_active), ascending */
    unsigned char *warm;   /* r: the last optimal set (warm start of the next solve) */
    int n_active;
    int iterations;
    /* workspace: r r + 6 r doubles, 2 r + 1 bytes */
    double *work;
    unsigned char *bwork;
} ffb_qp;

/* sizeof the struct, for the caller's layout check */
size_t ffb_qp_size(void) { return sizeof(ffb_qp); }

/* Cholesky factor L (k, k, lower, stride ld) of M_II, I = idx[0..k-1]; 0 if not positive
 * definite (dependent rows). */
static int factor(const double *M, int r, const int *idx, int k, double *L, int ld)
{
    for (int i = 0; i < k; ++i) {
        const double *Mi = M + (size_t)idx[i] * r;
        for (int j = 0; j <= i; ++j) {
            double s = Mi[idx[j]];
            for (int l = 0; l < j; ++l)
                s -= L[i * ld + l] * L[j * ld + l];
            if (i == j) {
                if (!(s > 0.0))
                    return 0;
                L[i * ld + i] = sqrt(s);
            } else {
                L[i * ld + j] = s / L[j * ld + j];
            }
        }
    }
    return 1;
}

/* y = M_II^-1 y in place, with the factor L of factor() */
static void solve_chol(const double *L, int ld, int k, double *y)
{
    for (int i = 0; i < k; ++i) {
        double s = y[i];
        for (int l = 0; l < i; ++l)
            s -= L[i * ld + l] * y[l];
        y[i] = s / L[i * ld + i];
    }
    for (int i = k - 1; i >= 0; --i) {
        double s = y[i];
        for (int l = i + 1; l < k; ++l)
            s -= L[l * ld + i] * y[l];
        y[i] = s / L[i * ld + i];
    }
}

static int gather(const unsigned char *mask, int r, int *idx)
{
    int k = 0;
    for (int i = 0; i < r; ++i)
        if (mask[i])
            idx[k++] = i;
    return k;
}

/* nu_I = M_II^-1 e_I with one step of iterative refinement (the sets' M_II are
 * ill-conditioned: the refinement brings x to the accuracy of an LU-based inverse); r (k,)
 * scratch */
static void multipliers(const double *M, int rdim, const int *idx, int k, const double *L,
                        const double *e, double *nuI, double *res)
{
    for (int j = 0; j < k; ++j)
        nuI[j] = e[idx[j]];
    solve_chol(L, rdim, k, nuI);
    for (int i = 0; i < k; ++i) {
        const double *Mi = M + (size_t)idx[i] * rdim;
        double s = e[idx[i]];
        for (int j = 0; j < k; ++j)
            s -= Mi[idx[j]] * nuI[j];
        res[i] = s;
    }
    solve_chol(L, rdim, k, res);
    for (int j = 0; j < k; ++j)
        nuI[j] += res[j];
}

/* x = x_u - G_I nu_I */
static void set_x(const ffb_qp *p, const int *idx, int k, const double *nuI)
{
    for (int i = 0; i < p->n; ++i) {
        const double *Gi = p->G + (size_t)i * p->r;
        double s = p->dW[i];
        for (int j = 0; j < k; ++j)
            s -= Gi[idx[j]] * nuI[j];
        p->x[i] = s;
    }
}

static void clip_first(const ffb_qp *p, const double *x)
{
    for (int i = 0; i < p->m; ++i) {
        double d = x[i];
        d = d > p->dmin[i] ? d : p->dmin[i];
        d = d < p->dmax[i] ? d : p->dmax[i];
        double w = p->w_prev[i] + d;
        w = w > p->tmin[i] ? w : p->tmin[i];
        w = w < p->tmax[i] ? w : p->tmax[i];
        p->d0[i] = w - p->w_prev[i];
    }
}

/* The exact solve on the excess e (r,); 1 solved, -1 infeasible rows, -2 no optimum within
 * max_iter dual steps. */
static int active_set(ffb_qp *p, const double *e)
{
    const int r = p->r;
    const double *M = p->M;
    double *L = p->work;            /* r x r */
    double *nuI = L + (size_t)r * r;
    double *rr = nuI + r;
    double *dir = rr + r;
    double *ec = dir + r;
    double *nu = ec + r;            /* full multipliers (r) */
    unsigned char *mask = p->bwork;
    int *idx = p->active;
    int k;

    if (p->use_shift) {
        unsigned char *pad = mask + r;  /* warm, with one "none" entry */
        memcpy(pad, p->warm, (size_t)r);
        pad[r] = 0;
        for (int i = 0; i < r; ++i)
            mask[i] = (unsigned char)(pad[p->shift1[i]] | pad[p->shift2[i]]);
    } else {
        memcpy(mask, p->warm, (size_t)r);
    }
    p->iterations = 0;
    /* warm start: the previous optimal set, less the rows whose multiplier turns negative */
    for (;;) {
        k = gather(mask, r, idx);
        if (k && !factor(M, r, idx, k, L, r)) {
            memset(mask, 0, (size_t)r);
            continue;
        }
        multipliers(M, r, idx, k, L, e, nuI, rr);
        int neg = 0;
        for (int j = 0; j < k; ++j)
            if (nuI[j] < 0.0) {
                mask[idx[j]] = 0;
                neg = 1;
            }
        if (!neg)
            break;
    }
    double worst = -INFINITY;
    int pmax = 0;
    for (int i = 0; i < r; ++i) {
        const double *Mi = M + (size_t)i * r;
        double s = e[i];
        for (int j = 0; j < k; ++j)
            s -= Mi[idx[j]] * nuI[j];
        ec[i] = s;
        if (s > worst) {
            worst = s;
            pmax = i;
        }
    }
    if (worst > p->tol) {
        for (int i = 0; i < r; ++i)
            nu[i] = 0.0;
        for (int j = 0; j < k; ++j)
            nu[idx[j]] = nuI[j];
        int factored = 1;   /* L holds the factor of the current set */
        for (;;) {
            if (p->iterations > 0) {
                worst = -INFINITY;
                for (int i = 0; i < r; ++i)
                    if (ec[i] > worst) {
                        worst = ec[i];
                        pmax = i;
                    }
                if (worst <= p->tol)
                    break;
            }
            if (p->iterations >= p->max_iter) {
                memset(p->warm, 0, (size_t)r);
                return -2;
            }
            p->iterations++;
            const int q = pmax;
            mask[q] = 0;
            for (;;) {  /* partial steps drop rows until q can be made active */
                if (!factored) {
                    k = gather(mask, r, idx);
                    if (k && !factor(M, r, idx, k, L, r)) {
                        memset(p->warm, 0, (size_t)r);
                        return -1;
                    }
                    factored = 1;
                }
                for (int j = 0; j < k; ++j)
                    rr[j] = M[(size_t)idx[j] * r + q];
                solve_chol(L, r, k, rr);
                for (int i = 0; i < r; ++i) {
                    const double *Mi = M + (size_t)i * r;
                    double s = Mi[q];
                    for (int j = 0; j < k; ++j)
                        s -= Mi[idx[j]] * rr[j];
                    dir[i] = s;
                }
                const double schur = dir[q];
                const double t_p = schur > 1e-10 * M[(size_t)q * r + q] ? ec[q] / schur
                                                                          : INFINITY;
                double t_d = INFINITY;
                int block = -1;
                for (int j = 0; j < k; ++j)
                    if (rr[j] > 0.0) {
                        const double ratio = nu[idx[j]] / rr[j];
                        if (ratio < t_d) {
                            t_d = ratio;
                            block = idx[j];
                        }
                    }
                const double t = t_p < t_d ? t_p : t_d;
                if (!isfinite(t)) {
                    memset(p->warm, 0, (size_t)r);
                    return -1;  /* q depends on the active rows and cannot move */
                }
                for (int j = 0; j < k; ++j)
                    nu[idx[j]] -= t * rr[j];
                nu[q] += t;
                for (int i = 0; i < r; ++i)
                    ec[i] -= t * dir[i];
                factored = 0;
                if (t_p <= t_d) {
                    mask[q] = 1;
                    break;
                }
                nu[block] = 0.0;
                mask[block] = 0;
            }
        }
        /* the optimum of the final set, in one exact solve */
        k = gather(mask, r, idx);
        if (k && !factor(M, r, idx, k, L, r)) {
            memset(p->warm, 0, (size_t)r);
            return -1;
        }
        multipliers(M, r, idx, k, L, e, nuI, rr);
    }
    memcpy(p->warm, mask, (size_t)r);
    memcpy(p->nu, nuI, (size_t)k * sizeof(double));
    p->n_active = k;
    set_x(p, idx, k, nuI);
    return 1;
}

/*
 * The gate: the gate rows' excess e4 at the unconstrained moves dW. 0 when no row is violated
 * (x = dW, d0 = dW's first move), else 1 (e4 holds the excess; ffb_qp_finish solves). The gate
 * reads neither M nor G, so a caller may install them only when it returns 1.
 */
int ffb_qp_gate(ffb_qp *p)
{
    const int n = p->n, m = p->m, nc = n + m;
    double emax = -INFINITY;
    for (int i = 0; i < p->r4; ++i) {
        const double *Ri = p->rows + (size_t)i * nc;
        double s = 0.0;
        for (int j = 0; j < n; ++j)
            s += Ri[j] * p->dW[j];
        for (int j = 0; j < m; ++j)
            s += Ri[n + j] * p->w_prev[j];
        s -= p->b4[i];
        p->e4[i] = s;
        if (s > emax)
            emax = s;
    }
    p->iterations = 0;
    if (!(emax > 0.0)) {
        memcpy(p->x, p->dW, (size_t)n * sizeof(double));
        memcpy(p->d0, p->dW, (size_t)m * sizeof(double));
        p->n_active = 0;
        return 0;
    }
    return 1;
}

/*
 * After a gate that returned 1: the exact solve on the reduced rows (x, d0 = x's first move
 * clipped to the hard bounds): 1 solved, -1 infeasible, -2 max_iter (x undefined).
 */
int ffb_qp_finish(ffb_qp *p)
{
    double *er = p->work + (size_t)p->r * p->r + 5 * (size_t)p->r;   /* r */
    for (int i = 0; i < p->r; ++i)
        er[i] = p->e4[p->keep[i]];
    for (int i = 0; i < p->npar; ++i) {
        const double a = p->e4[p->par_inc[i]], b = p->e4[p->par_tor[i]];
        er[p->par_pos[i]] = a > b ? a : b;
    }
    const int code = active_set(p, er);
    if (code == 1)
        clip_first(p, p->x);
    return code;
}

/* One step: ffb_qp_gate, then ffb_qp_finish when a row is violated (codes as there). */
int ffb_qp_step(ffb_qp *p)
{
    return ffb_qp_gate(p) ? ffb_qp_finish(p) : 0;
}

/* The exact solve alone, on a given excess e (r,) at x_u = dW (tests, other callers). */
int ffb_qp_solve(ffb_qp *p, const double *e)
{
    return active_set(p, e);
}
