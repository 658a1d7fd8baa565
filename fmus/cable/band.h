/* Symmetric banded matrices with half bandwidth BW, stored as the upper band: a[i * (BW + 1) + d] = A(i, i + d). */
#ifndef FMICPEM_BAND_H
#define FMICPEM_BAND_H
#include <stddef.h>

#define BW 3 /* 2 DOFs per node, bar elements couple neighbouring nodes only */

/* Add `v` to A(i, j) (either triangle). */
void band_add(double *a, size_t i, size_t j, double v);
/* A(i, j) of the full symmetric matrix (0 outside the band). */
double band_get(const double *a, size_t n, size_t i, size_t j);
/* y = A[lo:lo+n, lo:lo+n] x, the principal sub-matrix of rows/columns lo..lo+n-1. */
void band_matvec(const double *a, size_t lo, size_t n, const double *x, double *y);
/* In-place factor of an n x n band for band_solve: Cholesky A = U^T U, stored as A = V^T D V (V unit upper
 * triangular in the off-diagonals, 1 / D(i, i) on the diagonal); returns the failing row + 1 if not positive
 * definite. */
size_t band_cholesky(double *a, size_t n);
/* Solve U^T U x = b in place (b becomes x) with a factor from band_cholesky (only). */
void band_solve(const double *u, size_t n, double *b);
#endif
