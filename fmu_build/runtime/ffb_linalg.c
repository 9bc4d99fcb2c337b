/*
 * ffb_linalg.c - see ffb_linalg.h.
 */
#include "ffb_linalg.h"

#include <math.h>

int ffb_chol_factor(double *A, int n)
{
    /* right-looking, column oriented: every inner loop runs down a contiguous column */
    int i, j, k;
    for (j = 0; j < n; j++) {
        double *cj = A + (size_t)n * j;
        double d = cj[j];
        double inv;
        if (!(d > 0.0) || !isfinite(d)) {
            return j + 1;
        }
        d = sqrt(d);
        cj[j] = d;
        inv = 1.0 / d;
        for (i = j + 1; i < n; i++) {
            cj[i] *= inv;
        }
        for (k = j + 1; k < n; k++) {
            double *ck = A + (size_t)n * k;
            const double lkj = cj[k];
            for (i = k; i < n; i++) {
                ck[i] -= cj[i] * lkj;
            }
        }
    }
    return 0;
}

void ffb_chol_solve(const double *L, int n, double *b)
{
    int i, k;
    /* forward: L y = b, column oriented */
    for (k = 0; k < n; k++) {
        const double *ck = L + (size_t)n * k;
        const double yk = b[k] / ck[k];
        b[k] = yk;
        for (i = k + 1; i < n; i++) {
            b[i] -= ck[i] * yk;
        }
    }
    /* backward: L^T x = y, dot products down the columns of L */
    for (i = n - 1; i >= 0; i--) {
        const double *ci = L + (size_t)n * i;
        double s = b[i];
        for (k = i + 1; k < n; k++) {
            s -= ci[k] * b[k];
        }
        b[i] = s / ci[i];
    }
}

int ffb_lu_factor(double *A, int n, int *piv)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        double amax = fabs(A[k + (size_t)n * k]);
        for (i = k + 1; i < n; i++) {
            const double a = fabs(A[i + (size_t)n * k]);
            if (a > amax) {
                amax = a;
                p = i;
            }
        }
        piv[k] = p;
        if (!(amax > 0.0) || !isfinite(amax)) {
            return k + 1;
        }
        if (p != k) {
            for (j = 0; j < n; j++) {
                const double t = A[k + (size_t)n * j];
                A[k + (size_t)n * j] = A[p + (size_t)n * j];
                A[p + (size_t)n * j] = t;
            }
        }
        {
            const double inv = 1.0 / A[k + (size_t)n * k];
            for (i = k + 1; i < n; i++) {
                A[i + (size_t)n * k] *= inv;
            }
        }
        for (j = k + 1; j < n; j++) {
            const double akj = A[k + (size_t)n * j];
            if (akj != 0.0) {
                for (i = k + 1; i < n; i++) {
                    A[i + (size_t)n * j] -= A[i + (size_t)n * k] * akj;
                }
            }
        }
    }
    return 0;
}

void ffb_lu_solve(const double *LU, const int *piv, int n, double *b)
{
    int i, k;
    for (k = 0; k < n; k++) {
        const int p = piv[k];
        if (p != k) {
            const double t = b[k];
            b[k] = b[p];
            b[p] = t;
        }
    }
    /* L y = P b, column oriented */
    for (k = 0; k < n; k++) {
        const double bk = b[k];
        if (bk != 0.0) {
            for (i = k + 1; i < n; i++) {
                b[i] -= LU[i + (size_t)n * k] * bk;
            }
        }
    }
    /* U x = y, column oriented */
    for (k = n - 1; k >= 0; k--) {
        const double xk = b[k] / LU[k + (size_t)n * k];
        b[k] = xk;
        if (xk != 0.0) {
            for (i = 0; i < k; i++) {
                b[i] -= LU[i + (size_t)n * k] * xk;
            }
        }
    }
}

void ffb_matvec(const double *A, int n, const double *x, double *y)
{
    int i, j;
    for (i = 0; i < n; i++) {
        y[i] = 0.0;
    }
    for (j = 0; j < n; j++) {
        const double xj = x[j];
        for (i = 0; i < n; i++) {
            y[i] += A[i + (size_t)n * j] * xj;
        }
    }
}

void ffb_matvec_add(const double *A, int n, double alpha, const double *x, double *y)
{
    int i, j;
    for (j = 0; j < n; j++) {
        const double xj = alpha * x[j];
        for (i = 0; i < n; i++) {
            y[i] += A[i + (size_t)n * j] * xj;
        }
    }
}

int ffb_all_finite(const double *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}
