/*
 * ffb_linalg.h - small dense linear algebra for the flexible five-bar FMU runtime.
 *
 * All matrices are dense, column-major (A[i + n*j] is row i, column j), as the CasADi-generated
 * model code delivers them. The sizes are small (n = NZ = 20 by default), so straightforward
 * unblocked algorithms are the fastest choice. No allocation, no global state.
 */
#ifndef FFB_LINALG_H
#define FFB_LINALG_H

#include <stddef.h>

/* Solves L L^T x = b in place (b is overwritten by x), with the Cholesky factor L in the lower
 * triangle of the column-major n x n array (as the integrator's factorization leaves it). */
void ffb_chol_solve(const double *L, int n, double *b);

/* 1 when all n entries are finite, else 0. */
int ffb_all_finite(const double *v, size_t n);

#endif /* FFB_LINALG_H */
