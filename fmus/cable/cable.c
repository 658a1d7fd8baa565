/* CableSegment: fixed-free 2-D bar finite-element model of a taut slender marine structure (thesis Sec. 4.2.2).
 *
 * Nodes 0..n from the lower end (node 0, prescribed velocity) to the upper end (node n, prescribed force);
 * element e joins nodes e and e+1. Global DOFs g = 2 * node + {0: x, 1: z}; free DOFs are those of nodes 1..n
 * (free index j = g - 2).
 *
 * Static analysis: Newton-Raphson on the node positions of the geometrically exact bar model (linear
 * strain, tension N = EA (l - L0) / L0) under submerged weight, current drag on the static shape and the static
 * top force T0 (sin a, cos a); tangent = elastic EA/L0 e e^T + geometric N/l (I - e e^T).
 * Dynamic analysis: linear about the static equilibrium, M u'' + C u' + K u = F, with consistent structural
 * mass, consistent normal added mass rho C_m A (I - e e^T), K the static tangent, C = a1 M + a2 K, and the
 * quadratic normal drag 1/2 rho C_d d (l/2) |u_n| u_n on the half-element next to each node, u_n the normal
 * component of (current - node velocity) on the static tangent (the drag is the only nonlinearity and is
 * modelled exactly, minus its static value). Integration: generalised-alpha (Chung and Hulbert 1993; second
 * order, unconditionally stable) with spectral radius rho_inf at infinite frequency: rho_inf = 1 is the Newmark
 * average-acceleration (trapezoidal) rule, alpha_m = alpha_f = 0, without numerical damping; rho_inf < 1 uses
 * alpha_m = (2 rho - 1) / (rho + 1), alpha_f = rho / (rho + 1) and damps the stiff, overdamped modes that the
 * trapezoidal rule turns into a sign-alternating (Nyquist) oscillation. ceil(h / max_internal_step) sub-steps,
 * fixed-point iterations on the drag (weighted (1 - alpha_f) at the sub-step end, alpha_f at its start), and the
 * prescribed inputs following their linear ramps (fmi2SetRealInputDerivatives); the lower-end acceleration is
 * the slope of its velocity ramp.
 * The accelerations are recomputed from the equations of motion at the start of every communication step
 * (consistent_acceleration), so that jumps of the inputs' slopes between steps stay second-order accurate.
 * FMU state: u, v, a of the free DOFs and the lower-end displacement (3 nf + 2 values).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "model.h"
#include "band.h"

#define PI 3.14159265358979323846
#define W (BW + 1)

typedef struct {
    size_t ne, nn, ng, nf;     /* elements, nodes, global DOFs, free DOFs */
    double L0, EA, area;       /* unstretched element length, axial stiffness, cross-section */
    double *X;                 /* static node positions [ng] */
    double *N, *len, *tx, *tz; /* static tension, length, unit tangent per element [ne] */
    double *cdh;               /* drag factor 1/2 rho C_d d l/2 per element [ne] */
    double *uc;                /* current velocity (x) at each node [nn] */
    double *D0;                /* static drag per global DOF [ng] */
    double *M, *K, *C;         /* global bands [ng * W] */
    double *Keff, h_keff;      /* factor of (1-am)/(b h^2) M + (1-af) g/(b h) C + (1-af) K for sub-step h_keff */
    double am, af, g, b;       /* generalised-alpha alpha_m, alpha_f, gamma, beta */
    double *Mf;                /* Cholesky factor of the free block of M */
    double F0[2];              /* static top force */
    double Rs[2];              /* static force of the segment on its support */
    double *work;              /* scratch [7 * ng] */
} Cable;

static int bad(Instance *in, const char *name, double value, const char *rule) {
    fmu_log(in, fmi2Error, "logError", "parameter %s = %g %s", name, value, rule);
    return 1;
}

int model_check_parameters(Instance *in) {
    const double *r = in->r;
    if (in->iv[VI_n_elements] < 1) return bad(in, "n_elements", in->iv[VI_n_elements], "must be >= 1");
    if (in->iv[VI_static_max_iterations] < 1)
        return bad(in, "static_max_iterations", in->iv[VI_static_max_iterations], "must be >= 1");
    if (in->iv[VI_top_force_is_total] != 0 && in->iv[VI_top_force_is_total] != 1)
        return bad(in, "top_force_is_total", in->iv[VI_top_force_is_total], "must be 0 or 1");
    if (!(r[VR_length] > 0)) return bad(in, "length", r[VR_length], "must be > 0");
    if (!(r[VR_diameter] > 0)) return bad(in, "diameter", r[VR_diameter], "must be > 0");
    if (!(r[VR_mass_per_length] > 0)) return bad(in, "mass_per_length", r[VR_mass_per_length], "must be > 0");
    if (!(r[VR_youngs_modulus] > 0)) return bad(in, "youngs_modulus", r[VR_youngs_modulus], "must be > 0");
    if (r[VR_submerged_weight] < 0) return bad(in, "submerged_weight", r[VR_submerged_weight], "must be >= 0");
    if (r[VR_rayleigh_a1] < 0) return bad(in, "rayleigh_a1", r[VR_rayleigh_a1], "must be >= 0");
    if (r[VR_rayleigh_a2] < 0) return bad(in, "rayleigh_a2", r[VR_rayleigh_a2], "must be >= 0");
    if (r[VR_added_mass_coefficient] < 0)
        return bad(in, "added_mass_coefficient", r[VR_added_mass_coefficient], "must be >= 0");
    if (r[VR_drag_coefficient] < 0) return bad(in, "drag_coefficient", r[VR_drag_coefficient], "must be >= 0");
    if (!(r[VR_water_density] > 0)) return bad(in, "water_density", r[VR_water_density], "must be > 0");
    if (!(r[VR_water_depth] > 0)) return bad(in, "water_depth", r[VR_water_depth], "must be > 0");
    if (!(r[VR_top_tension] > 0)) return bad(in, "top_tension", r[VR_top_tension], "must be > 0");
    if (!(r[VR_max_internal_step] > 0)) return bad(in, "max_internal_step", r[VR_max_internal_step], "must be > 0");
    if (!(r[VR_rho_inf] >= 0 && r[VR_rho_inf] <= 1)) return bad(in, "rho_inf", r[VR_rho_inf], "must be in [0, 1]");
    if (!(r[VR_static_tolerance] > 0)) return bad(in, "static_tolerance", r[VR_static_tolerance], "must be > 0");
    if (r[VR_top_tension] * cos(r[VR_top_angle] * PI / 180.0) <= r[VR_submerged_weight] * r[VR_length]) {
        fmu_log(in, fmi2Error, "logError", "parameter top_tension = %g cannot hold the line: its vertical "
                "component %g N (top_angle = %g deg) does not exceed the submerged weight %g N of the segment",
                r[VR_top_tension], r[VR_top_tension] * cos(r[VR_top_angle] * PI / 180.0), r[VR_top_angle],
                r[VR_submerged_weight] * r[VR_length]);
        return 1;
    }
    return 0;
}

static double current_at(const Instance *in, double z) {
    double s = z / in->r[VR_water_depth];
    s = s < 0 ? 0 : (s > 1 ? 1 : s);
    return in->r[VR_current_seabed] + (in->r[VR_current_surface] - in->r[VR_current_seabed]) * s;
}

/* Element geometry (length, unit tangent, tension, drag factor) and nodal current of the configuration X. */
static void geometry(const Instance *in, Cable *cb, const double *X) {
    double cd = 0.5 * in->r[VR_water_density] * in->r[VR_drag_coefficient] * in->r[VR_diameter];
    for (size_t e = 0; e < cb->ne; e++) {
        double dx = X[2 * e + 2] - X[2 * e], dz = X[2 * e + 3] - X[2 * e + 1];
        double l = sqrt(dx * dx + dz * dz);
        cb->len[e] = l;
        cb->tx[e] = dx / l;
        cb->tz[e] = dz / l;
        cb->N[e] = cb->EA * (l - cb->L0) / cb->L0;
        cb->cdh[e] = cd * 0.5 * l;
    }
    for (size_t k = 0; k < cb->nn; k++) cb->uc[k] = current_at(in, X[2 * k + 1]);
}

/* Drag [N] on node k from the half of element e next to it (static tangent of e), for the node velocity
 * (vx, vz) [m/s]: 1/2 rho C_d d (l/2) |u_n| u_n, u_n the normal part of the relative velocity (current - node). */
static void node_drag(const Cable *cb, size_t e, size_t k, double vx, double vz, double *Dx, double *Dz) {
    double ux = cb->uc[k] - vx, uz = -vz;
    double ut = ux * cb->tx[e] + uz * cb->tz[e];
    double nx = ux - ut * cb->tx[e], nz = uz - ut * cb->tz[e];
    double f = cb->cdh[e] * sqrt(nx * nx + nz * nz);
    *Dx = f * nx;
    *Dz = f * nz;
}

/* Drag per global DOF on the tangents in cb, node velocities vel[ng] (NULL: at rest). */
static void drag(const Cable *cb, const double *vel, double *D) {
    memset(D, 0, cb->ng * sizeof(double));
    for (size_t e = 0; e < cb->ne; e++) {
        for (size_t k = e; k <= e + 1; k++) {
            double dx, dz;
            node_drag(cb, e, k, vel ? vel[2 * k] : 0.0, vel ? vel[2 * k + 1] : 0.0, &dx, &dz);
            D[2 * k] += dx;
            D[2 * k + 1] += dz;
        }
    }
}

static void element_block(double k[2][2], double ea_l0, double n_l, double tx, double tz) {
    double t[2] = {tx, tz};
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) k[i][j] = ea_l0 * t[i] * t[j] + n_l * ((i == j) - t[i] * t[j]);
}

/* Add the 4x4 element matrix [[k, s k], [s k, k]] to band A for element e (s = -1 stiffness, 1/2 mass). */
static void assemble(double *A, size_t e, double k[2][2], double s) {
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) {
            size_t a = 2 * e + i, b = 2 * e + j;
            if (a <= b) { band_add(A, a, b, k[i][j]); band_add(A, a + 2, b + 2, k[i][j]); }
            band_add(A, a, b + 2, s * k[i][j]);
        }
}

static void tangent(Cable *cb, double *K) {
    double k[2][2];
    memset(K, 0, cb->ng * W * sizeof(double));
    for (size_t e = 0; e < cb->ne; e++) {
        element_block(k, cb->EA / cb->L0, cb->N[e] / cb->len[e], cb->tx[e], cb->tz[e]);
        assemble(K, e, k, -1.0);
    }
}

/* Static residual f_int - f_ext on the free DOFs (written to res[nf]); returns its largest magnitude. */
static double residual(Instance *in, Cable *cb, const double *X, double *res) {
    double *D = cb->work, half_w = 0.5 * in->r[VR_submerged_weight] * cb->L0, worst = 0.0;
    geometry(in, cb, X);
    drag(cb, NULL, D);
    memset(res, 0, cb->nf * sizeof(double));
    for (size_t e = 0; e < cb->ne; e++) {
        double fx = cb->N[e] * cb->tx[e], fz = cb->N[e] * cb->tz[e];
        if (e > 0) { res[2 * e - 2] -= fx; res[2 * e - 1] -= fz; }
        res[2 * e] += fx;
        res[2 * e + 1] += fz;
    }
    for (size_t k = 1; k < cb->nn; k++) {
        double w = (k == cb->nn - 1) ? half_w : 2 * half_w;
        res[2 * k - 2] -= D[2 * k];
        res[2 * k - 1] -= D[2 * k + 1] - w;
    }
    res[cb->nf - 2] -= cb->F0[0];
    res[cb->nf - 1] -= cb->F0[1];
    for (size_t j = 0; j < cb->nf; j++) worst = fmax(worst, fabs(res[j]));
    return worst;
}

static int static_solve(Instance *in, Cable *cb) {
    double *res = cb->work + cb->ng, *dX = res + cb->ng, *trial = dX + cb->ng;
    double tol = in->r[VR_static_tolerance] * in->r[VR_top_tension];
    double stretch = cb->L0 * (1.0 + in->r[VR_top_tension] / cb->EA);
    double norm = 0.0;
    int it;
    for (size_t k = 0; k < cb->nn; k++) {
        cb->X[2 * k] = in->r[VR_x_bottom] + k * stretch * cb->F0[0] / in->r[VR_top_tension];
        cb->X[2 * k + 1] = in->r[VR_z_bottom] + k * stretch * cb->F0[1] / in->r[VR_top_tension];
    }
    for (it = 0; it < in->iv[VI_static_max_iterations]; it++) {
        double step = 1.0, trial_norm;
        norm = residual(in, cb, cb->X, res);
        if (norm <= tol) break;
        tangent(cb, cb->K);
        if (band_cholesky(cb->K + 2 * W, cb->nf)) {
            fmu_log(in, fmi2Error, "logError", "static analysis failed at Newton iteration %d: the tangent "
                    "stiffness is not positive definite (part of the line is slack; check top_tension = %g and "
                    "top_angle = %g)", it, in->r[VR_top_tension], in->r[VR_top_angle]);
            return 1;
        }
        for (size_t j = 0; j < cb->nf; j++) dX[j] = -res[j];
        band_solve(cb->K + 2 * W, cb->nf, dX);
        for (int ls = 0; ls < 30; ls++, step *= 0.5) { /* backtracking line search on the residual */
            memcpy(trial, cb->X, cb->ng * sizeof(double));
            for (size_t j = 0; j < cb->nf; j++) trial[j + 2] += step * dX[j];
            trial_norm = residual(in, cb, trial, cb->work + 4 * cb->ng);
            if (trial_norm < norm) break;
        }
        memcpy(cb->X, trial, cb->ng * sizeof(double));
    }
    norm = residual(in, cb, cb->X, res);
    if (norm > tol) {
        fmu_log(in, fmi2Error, "logError", "static analysis did not converge in static_max_iterations = %d "
                "Newton iterations (largest force residual %g N > static_tolerance * top_tension = %g N)",
                in->iv[VI_static_max_iterations], norm, tol);
        return 1;
    }
    for (size_t e = 0; e < cb->ne; e++)
        if (!(cb->N[e] > 0)) {
            fmu_log(in, fmi2Error, "logError", "static analysis: element %zu is not in tension (N = %g N); "
                    "top_tension = %g cannot keep the line taut", e, cb->N[e], in->r[VR_top_tension]);
            return 1;
        }
    return 0;
}

static void assemble_dynamics(Instance *in, Cable *cb) {
    double k[2][2];
    double m_s = in->r[VR_mass_per_length] * cb->L0 / 6.0;
    double m_a = in->r[VR_water_density] * in->r[VR_added_mass_coefficient] * cb->area / 6.0;
    tangent(cb, cb->K);
    memset(cb->M, 0, cb->ng * W * sizeof(double));
    for (size_t e = 0; e < cb->ne; e++) {
        double ma = m_a * cb->len[e];
        double t[2] = {cb->tx[e], cb->tz[e]};
        for (int i = 0; i < 2; i++)
            for (int j = 0; j < 2; j++) k[i][j] = 2.0 * (m_s * (i == j) + ma * ((i == j) - t[i] * t[j]));
        assemble(cb->M, e, k, 0.5);
    }
    for (size_t i = 0; i < cb->ng * W; i++) cb->C[i] = in->r[VR_rayleigh_a1] * cb->M[i] + in->r[VR_rayleigh_a2] * cb->K[i];
}

/* y[nf] = (A_fb) z[2]: coupling of the free DOFs to the lower-end DOFs. */
static void coupling(const Cable *cb, const double *A, const double *z, double *y, double scale) {
    for (size_t j = 0; j < 4 && j < cb->nf; j++)
        y[j] += scale * (band_get(A, cb->ng, j + 2, 0) * z[0] + band_get(A, cb->ng, j + 2, 1) * z[1]);
}

static void top_force_dynamic(const Instance *in, const Cable *cb, double s, double f[2]) {
    f[0] = in->r[VR_fx_top] + in->der[VR_fx_top] * s;
    f[1] = in->r[VR_fz_top] + in->der[VR_fz_top] * s;
    if (in->iv[VI_top_force_is_total]) { f[0] -= cb->F0[0]; f[1] -= cb->F0[1]; }
}

/* Dynamic drag increment D(v) - D0 [N] on the free DOFs into out[nf], v the free velocities [m/s]. The drag
 * on a free node k does not depend on the lower end's velocity: it is the sum of the half-elements k-1 and k
 * (in this order, as drag() sums them), written node by node without drag()'s full-size scratch vectors. */
static void drag_increment(const Cable *cb, const double *v, double *out) {
    for (size_t k = 1; k < cb->nn; k++) {
        double vx = v[2 * k - 2], vz = v[2 * k - 1], dx, dz, ex, ez;
        node_drag(cb, k - 1, k, vx, vz, &dx, &dz);
        if (k < cb->ne) {
            node_drag(cb, k, k, vx, vz, &ex, &ez);
            dx += ex;
            dz += ez;
        }
        out[2 * k - 2] = dx - cb->D0[2 * k];
        out[2 * k - 1] = dz - cb->D0[2 * k + 1];
    }
}

/* Free-DOF accelerations from the equations of motion s seconds into the communication step (inputs on their
 * ramps), with the current state:
 * M_ff a = f_top + dD - C_ff v - K_ff u - M_fb a_b - C_fb v_b - K_fb u_b. Called at the start of every
 * communication step, so that input discontinuities between steps (a new ramp slope of the lower-end
 * velocity, or inputs set by a master that does not ramp them) do not leave Newmark with an inconsistent
 * acceleration; with continuous inputs it reproduces Newmark's own end-of-step acceleration. Called at the end of
 * the step too when rho_inf < 1 (see model_step). */
static void consistent_acceleration(Instance *in, Cable *cb, double s) {
    size_t nf = cb->nf;
    double *u = in->x, *v = u + nf, *a = v + nf, *ub = a + nf, *tmp = cb->work + 4 * cb->ng;
    double ab[2] = {in->der[VR_vx_bottom], in->der[VR_vz_bottom]};
    double vb[2] = {in->r[VR_vx_bottom] + ab[0] * s, in->r[VR_vz_bottom] + ab[1] * s};
    double f[2];
    drag_increment(cb, v, a);
    top_force_dynamic(in, cb, s, f);
    a[nf - 2] += f[0];
    a[nf - 1] += f[1];
    band_matvec(cb->C, 2, nf, v, tmp);
    for (size_t j = 0; j < nf; j++) a[j] -= tmp[j];
    band_matvec(cb->K, 2, nf, u, tmp);
    for (size_t j = 0; j < nf; j++) a[j] -= tmp[j];
    coupling(cb, cb->M, ab, a, -1.0);
    coupling(cb, cb->C, vb, a, -1.0);
    coupling(cb, cb->K, ub, a, -1.0);
    band_solve(cb->Mf + 2 * W, nf, a);
}

/* Generalised-alpha parameters from rho_inf (rho_inf = 1: Newmark average acceleration, alpha_m = alpha_f = 0). */
static void set_integrator(Cable *cb, double rho) {
    cb->am = rho < 1.0 ? (2.0 * rho - 1.0) / (rho + 1.0) : 0.0;
    cb->af = rho < 1.0 ? rho / (rho + 1.0) : 0.0;
    cb->g = 0.5 - cb->am + cb->af;
    cb->b = 0.25 * (1.0 - cb->am + cb->af) * (1.0 - cb->am + cb->af);
}

int model_init(Instance *in) {
    Cable *cb = (Cable *)calloc(1, sizeof(Cable));
    size_t ne = (size_t)in->iv[VI_n_elements];
    double ang = in->r[VR_top_angle] * PI / 180.0;
    if (!cb) return 1;
    in->model = cb;
    cb->ne = ne; cb->nn = ne + 1; cb->ng = 2 * cb->nn; cb->nf = 2 * ne;
    cb->L0 = in->r[VR_length] / ne;
    cb->area = PI * in->r[VR_diameter] * in->r[VR_diameter] / 4.0;
    cb->EA = in->r[VR_youngs_modulus] * cb->area;
    cb->F0[0] = in->r[VR_top_tension] * sin(ang);
    cb->F0[1] = in->r[VR_top_tension] * cos(ang);
    cb->X = calloc(cb->ng, sizeof(double)); cb->D0 = calloc(cb->ng, sizeof(double));
    cb->N = calloc(ne, sizeof(double)); cb->len = calloc(ne, sizeof(double));
    cb->tx = calloc(ne, sizeof(double)); cb->tz = calloc(ne, sizeof(double)); cb->cdh = calloc(ne, sizeof(double));
    cb->uc = calloc(cb->nn, sizeof(double));
    cb->M = calloc(cb->ng * W, sizeof(double)); cb->K = calloc(cb->ng * W, sizeof(double));
    cb->C = calloc(cb->ng * W, sizeof(double)); cb->Keff = calloc(cb->ng * W, sizeof(double));
    cb->work = calloc(7 * cb->ng, sizeof(double));
    if (!cb->X || !cb->D0 || !cb->N || !cb->len || !cb->tx || !cb->tz || !cb->cdh || !cb->uc || !cb->M ||
        !cb->K || !cb->C || !cb->Keff || !cb->work) {
        fmu_log(in, fmi2Error, "logError", "out of memory for n_elements = %zu", ne);
        return 1;
    }
    if (static_solve(in, cb)) return 1;
    drag(cb, NULL, cb->D0);
    cb->Rs[0] = cb->N[0] * cb->tx[0] + cb->D0[0];
    cb->Rs[1] = cb->N[0] * cb->tz[0] + cb->D0[1] - 0.5 * in->r[VR_submerged_weight] * cb->L0;
    assemble_dynamics(in, cb);
    set_integrator(cb, in->r[VR_rho_inf]);
    cb->h_keff = -1.0;
    if (fmu_alloc_state(in, 3 * cb->nf + 2)) return 1;
    cb->Mf = (double *)malloc(cb->ng * W * sizeof(double));
    if (!cb->Mf) return 1;
    memcpy(cb->Mf, cb->M, cb->ng * W * sizeof(double));
    if (band_cholesky(cb->Mf + 2 * W, cb->nf)) {
        fmu_log(in, fmi2Error, "logError", "mass matrix is not positive definite");
        return 1;
    }
    consistent_acceleration(in, cb, 0.0);
    return 0;
}

void model_free(Instance *in) {
    Cable *cb = (Cable *)in->model;
    if (!cb) return;
    free(cb->X); free(cb->D0); free(cb->N); free(cb->len); free(cb->tx); free(cb->tz); free(cb->cdh);
    free(cb->uc); free(cb->M); free(cb->K); free(cb->C); free(cb->Keff); free(cb->Mf); free(cb->work);
    free(cb);
    in->model = NULL;
}

static void factor_keff(Cable *cb, double h) {
    double cm = (1.0 - cb->am) / (cb->b * h * h), cc = (1.0 - cb->af) * cb->g / (cb->b * h), ck = 1.0 - cb->af;
    for (size_t i = 0; i < cb->ng * W; i++) cb->Keff[i] = ck * cb->K[i] + cc * cb->C[i] + cm * cb->M[i];
    band_cholesky(cb->Keff + 2 * W, cb->nf); /* SPD: M, K positive definite (all elements in tension) */
    cb->h_keff = h;
}

/* One generalised-alpha sub-step of length h starting s seconds into the communication step: the equations of
 * motion hold at t_m = t + (1 - alpha_f) h for the displacements, velocities and forces, and at the
 * alpha_m-weighted mean for the accelerations; Newmark's (gamma, beta) relations link the sub-step ends. */
static int generalised_alpha(Instance *in, Cable *cb, double s, double h) {
    size_t nf = cb->nf;
    double *u = in->x, *v = u + nf, *a = v + nf, *ub = a + nf;
    double *known = cb->work + 4 * cb->ng, *sol = cb->work + 5 * cb->ng, *d0 = cb->work + 6 * cb->ng;
    double *tmp = cb->work + cb->ng, *v1 = cb->work, *w = cb->work + 2 * cb->ng;
    double am = cb->am, af = cb->af, g = cb->g, b = cb->b;
    double vb0[2], vb1[2], vbm[2], ab[2], ub1[2], ubm[2], f[2], diff = INFINITY, vmax, c1;
    int it;
    ab[0] = in->der[VR_vx_bottom]; ab[1] = in->der[VR_vz_bottom];
    for (int i = 0; i < 2; i++) {
        double r0 = in->r[i == 0 ? VR_vx_bottom : VR_vz_bottom];
        vb0[i] = r0 + ab[i] * s;
        vb1[i] = r0 + ab[i] * (s + h);
        ub1[i] = ub[i] + 0.5 * h * (vb0[i] + vb1[i]);
        vbm[i] = (1.0 - af) * vb1[i] + af * vb0[i];
        ubm[i] = (1.0 - af) * ub1[i] + af * ub[i];
    }
    if (h != cb->h_keff) factor_keff(cb, h);
    /* incremental form (less cancellation): Keff du = f_m - K u0 + M (cm1 v0 + cm2 a0) - C (cc1 v0 + cc2 a0)
     * + (1 - af) dD(v1) + af dD(v0) - couplings; then Newmark's a1 and v1 from du */
    for (size_t j = 0; j < nf; j++) tmp[j] = (1.0 - am) / (b * h) * v[j] + ((1.0 - am) * (0.5 / b - 1.0) - am) * a[j];
    band_matvec(cb->M, 2, nf, tmp, known);
    for (size_t j = 0; j < nf; j++) tmp[j] = ((1.0 - af) * (1.0 - g / b) + af) * v[j] + (1.0 - af) * h * (1.0 - 0.5 * g / b) * a[j];
    band_matvec(cb->C, 2, nf, tmp, sol);
    for (size_t j = 0; j < nf; j++) known[j] -= sol[j];
    band_matvec(cb->K, 2, nf, u, sol);
    for (size_t j = 0; j < nf; j++) known[j] -= sol[j];
    coupling(cb, cb->M, ab, known, -1.0);
    coupling(cb, cb->C, vbm, known, -1.0);
    coupling(cb, cb->K, ubm, known, -1.0);
    top_force_dynamic(in, cb, s + (1.0 - af) * h, f);
    known[nf - 2] += f[0];
    known[nf - 1] += f[1];
    if (af > 0.0) {
        drag_increment(cb, v, d0);
        for (size_t j = 0; j < nf; j++) known[j] += af * d0[j];
    }
    /* Newmark's end velocity v1 = c1 du + w with w = cv v0 + ca a0 (the known part, computed once) */
    c1 = g / (b * h);
    for (size_t j = 0; j < nf; j++) {
        w[j] = (1.0 - g / b) * v[j] + h * (1.0 - 0.5 * g / b) * a[j];
        v1[j] = v[j] + h * a[j];
    }
    for (it = 0; it < 50; it++) {
        drag_increment(cb, v1, tmp);
        for (size_t j = 0; j < nf; j++) sol[j] = known[j] + (1.0 - af) * tmp[j];
        band_solve(cb->Keff + 2 * W, nf, sol);
        diff = 0.0; vmax = 1e-3;
        for (size_t j = 0; j < nf; j++) {
            double vn = c1 * sol[j] + w[j], dv = fabs(vn - v1[j]), av = fabs(vn);
            if (dv > diff) diff = dv; /* comparisons rather than fmax calls; a NaN is skipped as by fmax */
            if (av > vmax) vmax = av;
            v1[j] = vn;
        }
        /* 1e-10 relative: far below the time-discretisation error, above the round-off floor */
        if (diff <= 1e-10 * vmax) break;
    }
    if (it == 50 || !isfinite(diff)) {
        fmu_log(in, fmi2Error, "logError", "drag iterations did not converge at t = %g (sub-step %g s): reduce "
                "max_internal_step", in->time + s + h, h);
        return 1;
    }
    for (size_t j = 0; j < nf; j++) {
        a[j] = (sol[j] - h * v[j] - h * h * (0.5 - b) * a[j]) / (b * h * h);
        v[j] = v1[j];
        u[j] += sol[j];
    }
    ub[0] = ub1[0];
    ub[1] = ub1[1];
    return 0;
}

int model_step(Instance *in, double h) {
    Cable *cb = (Cable *)in->model;
    int n = (int)ceil(h / in->r[VR_max_internal_step] - 1e-9);
    double sub;
    if (n < 1) n = 1;
    sub = h / n;
    consistent_acceleration(in, cb, 0.0);
    for (int i = 0; i < n; i++)
        if (generalised_alpha(in, cb, i * sub, sub)) return 1;
    /* generalised-alpha's acceleration satisfies the equations of motion at t + (1 - alpha_f) h, not at the step
     * end: make it consistent there, for the outputs (support force) and the state */
    if (cb->af > 0.0 || cb->am != 0.0) consistent_acceleration(in, cb, h);
    return 0;
}

void model_outputs(Instance *in) {
    Cable *cb = (Cable *)in->model;
    size_t nf = cb->nf, ne = cb->ne, top = nf - 2;
    double *u = in->x, *v = u + nf, *a = v + nf, *ub = a + nf, *r = in->r;
    double vb[2] = {r[VR_vx_bottom], r[VR_vz_bottom]}, ab[2] = {in->der[VR_vx_bottom], in->der[VR_vz_bottom]};
    double f[2], dD[2], R[2];
    top_force_dynamic(in, cb, 0.0, f);
    r[VR_x_top] = cb->X[cb->ng - 2] + u[top];
    r[VR_z_top] = cb->X[cb->ng - 1] + u[top + 1];
    r[VR_vx_top] = v[top];
    r[VR_vz_top] = v[top + 1];
    r[VR_fx_top_total] = cb->F0[0] + f[0];
    r[VR_fz_top_total] = cb->F0[1] + f[1];
    r[VR_x_bottom_out] = cb->X[0] + ub[0];
    r[VR_z_bottom_out] = cb->X[1] + ub[1];
    /* dynamic force of the support on the segment: rows of the lower-end DOFs of M a + C v + K u - dD; the
     * lower end's drag comes from element 0 only (the same sum as drag()'s, 0 + one term) */
    node_drag(cb, 0, 0, vb[0], vb[1], &dD[0], &dD[1]);
    dD[0] -= cb->D0[0];
    dD[1] -= cb->D0[1];
    for (size_t b = 0; b < 2; b++) {
        R[b] = -dD[b];
        for (size_t q = 0; q < 2; q++)
            R[b] += band_get(cb->M, cb->ng, b, q) * ab[q] + band_get(cb->C, cb->ng, b, q) * vb[q] +
                    band_get(cb->K, cb->ng, b, q) * ub[q];
        for (size_t j = 0; j < 4 && j < nf; j++)
            R[b] += band_get(cb->M, cb->ng, b, j + 2) * a[j] + band_get(cb->C, cb->ng, b, j + 2) * v[j] +
                    band_get(cb->K, cb->ng, b, j + 2) * u[j];
    }
    r[VR_fx_bottom] = cb->Rs[0] - R[0];
    r[VR_fz_bottom] = cb->Rs[1] - R[1];
    r[VR_power_top] = r[VR_fx_top_total] * v[top] + r[VR_fz_top_total] * v[top + 1];
    r[VR_power_bottom] = r[VR_fx_bottom] * vb[0] + r[VR_fz_bottom] * vb[1];
    r[VR_tension_top_static] = cb->N[ne - 1];
    r[VR_tension_bottom_static] = cb->N[0];
    r[VR_angle_bottom_static] = atan2(cb->tz[0], cb->tx[0]) * 180.0 / PI;
    r[VR_angle_top_static] = atan2(cb->tz[ne - 1], cb->tx[ne - 1]) * 180.0 / PI;
}

/* ---- extra entry points for Python-side analysis (the same assembled matrices the integrator uses) ---- */

/* Number of free DOFs (2 n_elements), or -1 before initialisation. */
int fmicpem_cable_free_dofs(fmi2Component c) {
    Instance *in = (Instance *)c;
    return (in->phase == 2 && in->model) ? (int)((Cable *)in->model)->nf : -1;
}

/* Dense row-major mass, stiffness and damping matrices of all 2 (n+1) DOFs, lower end (node 0) first; the free
 * DOFs are rows/columns 2.. . Returns 0 on success. */
int fmicpem_cable_matrices(fmi2Component c, double *M, double *K, double *C) {
    Instance *in = (Instance *)c;
    Cable *cb = (Cable *)in->model;
    if (in->phase != 2 || !cb) return 1;
    for (size_t i = 0; i < cb->ng; i++)
        for (size_t j = 0; j < cb->ng; j++) {
            M[i * cb->ng + j] = band_get(cb->M, cb->ng, i, j);
            K[i * cb->ng + j] = band_get(cb->K, cb->ng, i, j);
            C[i * cb->ng + j] = band_get(cb->C, cb->ng, i, j);
        }
    return 0;
}

/* Static node positions X[2 (n+1)] (x, z per node from the lower end) and element tensions N[n]. */
int fmicpem_cable_static(fmi2Component c, double *X, double *N) {
    Instance *in = (Instance *)c;
    Cable *cb = (Cable *)in->model;
    if (in->phase != 2 || !cb) return 1;
    memcpy(X, cb->X, cb->ng * sizeof(double));
    memcpy(N, cb->N, cb->ne * sizeof(double));
    return 0;
}
