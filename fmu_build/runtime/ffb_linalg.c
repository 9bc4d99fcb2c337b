/*
 * ffb_linalg.c - see ffb_linalg.h.
 */
#include "ffb_linalg.h"

#include <math.h>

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
