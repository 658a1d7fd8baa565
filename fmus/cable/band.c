#include <math.h>
#include "band.h"

#define W (BW + 1)

void band_add(double *a, size_t i, size_t j, double v) {
    if (j < i) { size_t t = i; i = j; j = t; }
    a[i * W + (j - i)] += v;
}

double band_get(const double *a, size_t n, size_t i, size_t j) {
    if (j < i) { size_t t = i; i = j; j = t; }
    return (j - i <= BW && j < n) ? a[i * W + (j - i)] : 0.0;
}

/* Row by row (y[i] a sum of its own; no updates of other rows in memory, so the rows are independent). */
void band_matvec(const double *a, size_t lo, size_t n, const double *x, double *y) {
    const double *A = a + lo * W;
    for (size_t i = 0; i < n; i++) {
        double s = 0.0;
#if BW == 3
        if (i >= 3 && i + 3 < n) { /* interior rows written out */
            y[i] = A[(i - 3) * W + 3] * x[i - 3] + A[(i - 2) * W + 2] * x[i - 2] + A[(i - 1) * W + 1] * x[i - 1] +
                   A[i * W] * x[i] + A[i * W + 1] * x[i + 1] + A[i * W + 2] * x[i + 2] + A[i * W + 3] * x[i + 3];
            continue;
        }
#endif
        for (size_t d = (i < BW ? i : BW); d >= 1; d--) s += A[(i - d) * W + d] * x[i - d]; /* A(i-d, i) */
        s += A[i * W] * x[i];
        for (size_t d = 1; d <= BW && i + d < n; d++) s += A[i * W + d] * x[i + d];
        y[i] = s;
    }
}

/* Cholesky A = U^T U column by column, then stored as A = V^T D V with V = diag(U)^-1 U unit upper
 * triangular (its off-diagonal entries kept, the unit diagonal implied) and 1 / D = 1 / U(i, i)^2 on the
 * diagonal: band_solve's recurrences then need one multiply-subtract per row on their critical path. */
size_t band_cholesky(double *a, size_t n) {
    for (size_t j = 0; j < n; j++) {
        size_t k0 = j > BW ? j - BW : 0;
        double s = a[j * W];
        for (size_t k = k0; k < j; k++) s -= a[k * W + (j - k)] * a[k * W + (j - k)];
        if (!(s > 0.0)) return j + 1;
        a[j * W] = sqrt(s);
        for (size_t i = j + 1; i <= j + BW && i < n; i++) {
            size_t m0 = i > BW ? i - BW : 0;
            double t = a[j * W + (i - j)];
            for (size_t k = (m0 > k0 ? m0 : k0); k < j; k++) t -= a[k * W + (j - k)] * a[k * W + (i - k)];
            a[j * W + (i - j)] = t / a[j * W];
        }
    }
    for (size_t j = 0; j < n; j++) {
        double ujj = a[j * W];
        for (size_t d = 1; d <= BW && j + d < n; d++) a[j * W + d] /= ujj;
        a[j * W] = 1.0 / (ujj * ujj);
    }
    return 0;
}

/* V^T y = b (unit lower), then V x = D^-1 y (unit upper). Both are recurrences (a row needs the rows just
 * solved), so their cost is the latency of one row's chain: no division in it, and for BW = 3 the last three
 * solved values kept in variables (not re-read from b after being stored). */
void band_solve(const double *u, size_t n, double *b) {
#if BW == 3
    double y1 = 0.0, y2 = 0.0, y3 = 0.0; /* y[i-1], y[i-2], y[i-3] (0 before the first row) */
    for (size_t i = 0; i < n; i++) { /* V^T y = b */
        double s = b[i];
        if (i >= 3) s -= u[(i - 3) * W + 3] * y3;
        if (i >= 2) s -= u[(i - 2) * W + 2] * y2;
        if (i >= 1) s -= u[(i - 1) * W + 1] * y1;
        b[i] = s;
        y3 = y2; y2 = y1; y1 = s;
    }
    y1 = y2 = y3 = 0.0; /* now x[i+1], x[i+2], x[i+3] (0 past the last row) */
    for (size_t i = n; i-- > 0;) { /* V x = D^-1 y */
        double s = b[i] * u[i * W];
        if (i + 1 < n) s -= u[i * W + 1] * y1;
        if (i + 2 < n) s -= u[i * W + 2] * y2;
        if (i + 3 < n) s -= u[i * W + 3] * y3;
        b[i] = s;
        y3 = y2; y2 = y1; y1 = s;
    }
#else
    for (size_t i = 0; i < n; i++) { /* V^T y = b */
        double s = b[i];
        for (size_t k = (i > BW ? i - BW : 0); k < i; k++) s -= u[k * W + (i - k)] * b[k];
        b[i] = s;
    }
    for (size_t i = n; i-- > 0;) { /* V x = D^-1 y */
        double s = b[i] * u[i * W];
        for (size_t d = 1; d <= BW && i + d < n; d++) s -= u[i * W + d] * b[i + d];
        b[i] = s;
    }
#endif
}
