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

/* In-place Cholesky factorization A = L L^T of a symmetric positive definite n x n matrix.
 * Only the lower triangle of A is read; on return it holds L (the strict upper triangle is
 * left untouched). Returns 0 on success, or k+1 when the k-th pivot is not positive or not
 * finite (A is then not positive definite). */
int ffb_chol_factor(double *A, int n);

/* Solves L L^T x = b in place (b is overwritten by x), L from ffb_chol_factor. */
void ffb_chol_solve(const double *L, int n, double *b);

/* In-place LU factorization with partial pivoting, P A = L U (unit lower L). piv[k] is the row
 * swapped with row k at step k. Returns 0 on success, or k+1 when the k-th pivot is zero or not
 * finite (A singular to working precision). */
int ffb_lu_factor(double *A, int n, int *piv);

/* Solves A x = b in place using the factors of ffb_lu_factor. */
void ffb_lu_solve(const double *LU, const int *piv, int n, double *b);

/* y = A x for an n x n column-major matrix (y and x must not alias). */
void ffb_matvec(const double *A, int n, const double *x, double *y);

/* y += alpha * A x for an n x n column-major matrix (y and x must not alias). */
void ffb_matvec_add(const double *A, int n, double alpha, const double *x, double *y);

/* 1 when all n entries are finite, else 0. */
int ffb_all_finite(const double *v, size_t n);

#endif /* FFB_LINALG_H */
