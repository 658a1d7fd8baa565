/* Generic FMI 2.0 Co-Simulation layer shared by the project's FMUs (see model.h).
 * Capabilities: get/set/serialise FMU state, first-order input derivatives (linear input ramps over a
 * step), variable communication step size. Variables are checked against the causality table of vars.h.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "model.h"

#define STATE_MAGIC 0x464d4943u /* "FMIC" */

typedef struct {
    unsigned magic;
    double time;
    double r[NR > 0 ? NR : 1];
    int iv[NI > 0 ? NI : 1];
    double der[NR > 0 ? NR : 1];
    size_t nx;
    double x[]; /* nx values */
} Snapshot;

void fmu_log(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!inst || !inst->cb.logger) return;
    if (status == fmi2OK && !inst->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, category, "%s", buf);
}

int fmu_alloc_state(Instance *inst, size_t nx) {
    free(inst->x);
    inst->x = (double *)calloc(nx > 0 ? nx : 1, sizeof(double));
    inst->nx = nx;
    return inst->x == NULL;
}

static fmi2Status fail(Instance *inst, const char *fmt, const char *what) {
    fmu_log(inst, fmi2Error, "logError", fmt, what);
    return fmi2Error;
}

/* Every variable back to its start value, no input derivatives. */
static void load_start_values(Instance *inst) {
    for (int i = 0; i < NR; i++) { inst->r[i] = R_START[i]; inst->der[i] = 0.0; }
    for (int i = 0; i < NI; i++) inst->iv[i] = I_START[i];
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cat[]) {
    (void)n; (void)cat;
    ((Instance *)c)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    (void)location; (void)visible;
    if (!cb || !cb->logger) return NULL;
    if (type != fmi2CoSimulation) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logError",
                   "%s supports Co-Simulation only", MODEL_IDENTIFIER);
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logError",
                   "GUID mismatch: FMU binary has %s, modelDescription.xml has %s", MODEL_GUID,
                   guid ? guid : "(null)");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->cb = *cb;
    inst->name = (char *)malloc(strlen(name ? name : "") + 1);
    strcpy(inst->name, name ? name : "");
    inst->logging = loggingOn ? 1 : 0;
    load_start_values(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    model_free(inst);
    free(inst->x);
    free(inst->name);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Instance *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Instance *)c)->phase = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    for (int i = 0; i < NR; i++) {
        if (!isfinite(inst->r[i]) && R_CAUSALITY[i] != 'o' && R_CAUSALITY[i] != 'l') {
            inst->phase = 4;
            fmu_log(inst, fmi2Error, "logError", "%s = %g is not a finite number", R_NAME[i], inst->r[i]);
            return fmi2Error;
        }
    }
    if (model_check_parameters(inst) || model_init(inst)) {
        inst->phase = 4;
        return fmi2Error;
    }
    inst->phase = 2;
    inst->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->phase = 3;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    model_free(inst);
    free(inst->x);
    inst->x = NULL;
    inst->nx = 0;
    inst->time = 0.0;
    inst->phase = 0;
    load_start_values(inst);
    return fmi2OK;
}

static void refresh_outputs(Instance *inst) {
    if (inst->phase == 2 && !inst->outputs_valid) {
        model_outputs(inst);
        inst->outputs_valid = 1;
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Instance *inst = (Instance *)c;
    refresh_outputs(inst);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NR) return fail(inst, "GetReal: unknown value reference %s", "(real)");
        v[i] = inst->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Instance *inst = (Instance *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NI) return fail(inst, "GetInteger: unknown value reference %s", "(integer)");
        v[i] = inst->iv[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? fail((Instance *)c, "GetBoolean: %s has no Boolean variables", MODEL_IDENTIFIER) : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v;
    return n ? fail((Instance *)c, "GetString: %s has no String variables", MODEL_IDENTIFIER) : fmi2OK;
}

/* Parameters are settable before the end of initialisation, inputs at any time. */
static int settable(const Instance *inst, char causality) {
    if (causality == 'i') return 1;
    if (causality == 'p') return inst->phase < 2;
    return 0;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Instance *inst = (Instance *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NR) return fail(inst, "SetReal: unknown value reference %s", "(real)");
        if (!settable(inst, R_CAUSALITY[vr[i]]))
            return fail(inst, "SetReal: %s cannot be set now (outputs never, parameters only before "
                              "initialisation ends)", R_NAME[vr[i]]);
        inst->r[vr[i]] = v[i];
    }
    inst->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Instance *inst = (Instance *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NI) return fail(inst, "SetInteger: unknown value reference %s", "(integer)");
        if (!settable(inst, I_CAUSALITY[vr[i]]))
            return fail(inst, "SetInteger: %s cannot be set after initialisation", I_NAME[vr[i]]);
        inst->iv[vr[i]] = v[i];
    }
    inst->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? fail((Instance *)c, "SetBoolean: %s has no Boolean variables", MODEL_IDENTIFIER) : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v;
    return n ? fail((Instance *)c, "SetString: %s has no String variables", MODEL_IDENTIFIER) : fmi2OK;
}

static size_t snapshot_size(const Instance *inst) { return sizeof(Snapshot) + inst->nx * sizeof(double); }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *inst = (Instance *)c;
    Snapshot *s = (Snapshot *)*state;
    if (s && s->nx != inst->nx) { free(s); s = NULL; }
    if (!s) s = (Snapshot *)malloc(snapshot_size(inst));
    if (!s) return fail(inst, "GetFMUstate: %s", "out of memory");
    s->magic = STATE_MAGIC;
    s->time = inst->time;
    memcpy(s->r, inst->r, sizeof s->r);
    memcpy(s->iv, inst->iv, sizeof s->iv);
    memcpy(s->der, inst->der, sizeof s->der);
    s->nx = inst->nx;
    if (inst->nx) memcpy(s->x, inst->x, inst->nx * sizeof(double));
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *inst = (Instance *)c;
    const Snapshot *s = (const Snapshot *)state;
    if (!s || s->magic != STATE_MAGIC) return fail(inst, "SetFMUstate: %s", "not a state of this FMU");
    if (s->nx != inst->nx)
        return fail(inst, "SetFMUstate: %s", "state size differs (different parameters or not initialised)");
    inst->time = s->time;
    memcpy(inst->r, s->r, sizeof s->r);
    memcpy(inst->iv, s->iv, sizeof s->iv);
    memcpy(inst->der, s->der, sizeof s->der);
    if (s->nx) memcpy(inst->x, s->x, s->nx * sizeof(double));
    inst->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state) { free(*state); *state = NULL; }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c;
    *size = sizeof(Snapshot) + ((const Snapshot *)state)->nx * sizeof(double);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    const Snapshot *s = (const Snapshot *)state;
    if (size < sizeof(Snapshot) + s->nx * sizeof(double))
        return fail((Instance *)c, "SerializeFMUstate: %s", "buffer too small");
    memcpy(bytes, s, sizeof(Snapshot) + s->nx * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Snapshot head;
    Snapshot *s;
    if (size < sizeof(Snapshot)) return fail((Instance *)c, "DeSerializeFMUstate: %s", "too few bytes");
    memcpy(&head, bytes, sizeof(Snapshot));
    if (head.magic != STATE_MAGIC || size != sizeof(Snapshot) + head.nx * sizeof(double))
        return fail((Instance *)c, "DeSerializeFMUstate: %s", "bytes are not a serialised state of this FMU");
    s = (Snapshot *)malloc(size);
    if (!s) return fail((Instance *)c, "DeSerializeFMUstate: %s", "out of memory");
    memcpy(s, bytes, size);
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real df[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)df;
    return fail((Instance *)c, "GetDirectionalDerivative: %s", "not provided (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    Instance *inst = (Instance *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NR || R_CAUSALITY[vr[i]] != 'i')
            return fail(inst, "SetRealInputDerivatives: value reference of %s is not a Real input",
                        vr[i] < NR ? R_NAME[vr[i]] : "(unknown)");
        if (order[i] != 1)
            return fail(inst, "SetRealInputDerivatives: only order 1 is supported (%s)", R_NAME[vr[i]]);
        inst->der[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr; (void)order; (void)v;
    return n ? fail((Instance *)c, "GetRealOutputDerivatives: %s", "not provided (MaxOutputDerivativeOrder=0)")
             : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *inst = (Instance *)c;
    (void)noSetPrior;
    if (inst->phase != 2) return fail(inst, "DoStep: %s", "called outside the stepping phase");
    if (!(h > 0.0) || !isfinite(h)) return fail(inst, "DoStep: communication step size must be > 0 (%s)", "h");
    if (fabs(t - inst->time) > 1e-9 * (1.0 + fabs(t))) {
        fmu_log(inst, fmi2Error, "logError", "DoStep: currentCommunicationPoint %.17g differs from the FMU "
                "time %.17g (use fmi2SetFMUstate to roll back)", t, inst->time);
        return fmi2Error;
    }
    for (int i = 0; i < NR; i++)
        if (R_CAUSALITY[i] == 'i' && !isfinite(inst->r[i])) {
            fmu_log(inst, fmi2Error, "logError", "DoStep: input %s = %g is not finite", R_NAME[i], inst->r[i]);
            return fmi2Error;
        }
    if (model_step(inst, h)) return fmi2Error;
    /* the inputs follow their ramps to the end of the step; the master sets new values and slopes next */
    for (int i = 0; i < NR; i++)
        if (R_CAUSALITY[i] == 'i') inst->r[i] += inst->der[i] * h;
    inst->time = t + h;
    inst->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Instance *)c, "CancelStep: %s", "doStep is synchronous, there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s; (void)v;
    return fail((Instance *)c, "GetStatus: %s", "not supported (doStep is synchronous)");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    Instance *inst = (Instance *)c;
    if (s == fmi2LastSuccessfulTime) { *v = inst->time; return fmi2OK; }
    return fail(inst, "GetRealStatus: %s", "only fmi2LastSuccessfulTime is supported");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v;
    return fail((Instance *)c, "GetIntegerStatus: %s", "not supported");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)s; (void)v;
    return fail((Instance *)c, "GetBooleanStatus: %s", "not supported");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v;
    return fail((Instance *)c, "GetStringStatus: %s", "not supported");
}
