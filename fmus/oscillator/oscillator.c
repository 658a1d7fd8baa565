/* Mass-spring-damper with a velocity-driven left end (model.toml documents the variables and signs).
 * State x = [position of the mass, velocity of the mass, position of the left end].
 * Integrator: classical RK4 with ceil(h / max_internal_step) equal sub-steps per communication step; the
 * inputs follow their linear ramps (fmi2SetRealInputDerivatives) inside the step.
 */
#include <math.h>
#include "model.h"

static double spring_force(const Instance *in, double e, double edot) {
    return in->r[VR_k] * e + in->r[VR_k3] * e * e * e + in->r[VR_c] * edot;
}

static void rhs(const Instance *in, double s, const double *x, double *dx) {
    double F = in->r[VR_F] + in->der[VR_F] * s;
    double vl = in->r[VR_v_left] + in->der[VR_v_left] * s;
    double f = spring_force(in, x[0] - x[2], x[1] - vl);
    dx[0] = x[1];
    dx[1] = (F - f) / in->r[VR_m];
    dx[2] = vl;
}

int model_check_parameters(Instance *in) {
    if (!(in->r[VR_m] > 0)) { fmu_log(in, fmi2Error, "logError", "parameter m = %g must be > 0", in->r[VR_m]); return 1; }
    if (in->r[VR_k] < 0) { fmu_log(in, fmi2Error, "logError", "parameter k = %g must be >= 0", in->r[VR_k]); return 1; }
    if (in->r[VR_c] < 0) { fmu_log(in, fmi2Error, "logError", "parameter c = %g must be >= 0", in->r[VR_c]); return 1; }
    if (!(in->r[VR_max_internal_step] > 0)) {
        fmu_log(in, fmi2Error, "logError", "parameter max_internal_step = %g must be > 0", in->r[VR_max_internal_step]);
        return 1;
    }
    return 0;
}

int model_init(Instance *in) {
    if (fmu_alloc_state(in, 3)) return 1;
    in->x[0] = in->r[VR_x0];
    in->x[1] = in->r[VR_v0];
    in->x[2] = in->r[VR_x_left0];
    return 0;
}

void model_free(Instance *in) { (void)in; }

int model_step(Instance *in, double h) {
    int n = (int)ceil(h / in->r[VR_max_internal_step] - 1e-9);
    double dt, s = 0.0, k1[3], k2[3], k3[3], k4[3], y[3];
    if (n < 1) n = 1;
    dt = h / n;
    for (int step = 0; step < n; step++, s += dt) {
        rhs(in, s, in->x, k1);
        for (int i = 0; i < 3; i++) y[i] = in->x[i] + 0.5 * dt * k1[i];
        rhs(in, s + 0.5 * dt, y, k2);
        for (int i = 0; i < 3; i++) y[i] = in->x[i] + 0.5 * dt * k2[i];
        rhs(in, s + 0.5 * dt, y, k3);
        for (int i = 0; i < 3; i++) y[i] = in->x[i] + dt * k3[i];
        rhs(in, s + dt, y, k4);
        for (int i = 0; i < 3; i++) in->x[i] += dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    if (!isfinite(in->x[0]) || !isfinite(in->x[1])) {
        fmu_log(in, fmi2Error, "logError", "state became non-finite at t = %g", in->time + h);
        return 1;
    }
    return 0;
}

void model_outputs(Instance *in) {
    double dx[3];
    double vl = in->r[VR_v_left];
    rhs(in, 0.0, in->x, dx);
    in->r[VR_x] = in->x[0];
    in->r[VR_v] = in->x[1];
    in->r[VR_a] = dx[1];
    in->r[VR_x_left] = in->x[2];
    in->r[VR_f_left] = spring_force(in, in->x[0] - in->x[2], in->x[1] - vl);
    in->r[VR_power_left] = -in->r[VR_f_left] * vl;
}
