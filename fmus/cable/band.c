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

void band_matvec(const double *a, size_t lo, size_t n, const double *x, double *y) {
    for (size_t i = 0; i < n; i++) y[i] = 0.0;
    for (size_t i = 0; i < n; i++) {
        const double *row = a + (lo + i) * W;
        y[i] += row[0] * x[i];
        for (size_t d = 1; d <= BW && i + d < n; d++) {
            y[i] += row[d] * x[i + d];
            y[i + d] += row[d] * x[i];
        }
    }
}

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
    return 0;
}

void band_solve(const double *u, size_t n, double *b) {
    for (size_t i = 0; i < n; i++) { /* U^T y = b */
        size_t k0 = i > BW ? i - BW : 0;
        double s = b[i];
        for (size_t k = k0; k < i; k++) s -= u[k * W + (i - k)] * b[k];
        b[i] = s / u[i * W];
    }
    for (size_t i = n; i-- > 0;) { /* U x = y */
        double s = b[i];
        for (size_t d = 1; d <= BW && i + d < n; d++) s -= u[i * W + d] * b[i + d];
        b[i] = s / u[i * W];
    }
}
