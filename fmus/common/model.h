/* Interface between the generic FMI 2.0 Co-Simulation layer (fmi2_cs.c) and one physical model.
 *
 * The generic layer owns every FMI variable: reals in `r[]` and integers in `iv[]`, indexed by value
 * reference (vars.h, generated from the model's model.toml at build time), and the first-order input
 * derivatives in `der[]` (same index as `r[]`; an input varies as r[vr] + der[vr] * (t - t_step_start)
 * over a step). The model owns its continuous state `x[0..nx)` (allocated by the model in model_init with
 * fmu_alloc_state) and any derived, parameter-only data in `model` (matrices...), rebuilt by model_init.
 * An FMU state (get/set/serialize) is therefore {time, r, iv, der, x}: derived data is not part of it,
 * because parameters cannot change after initialisation (variability "fixed").
 */
#ifndef FMICPEM_MODEL_H
#define FMICPEM_MODEL_H

#include <stddef.h>
#include "fmi2Functions.h"
#include "vars.h"

typedef struct Instance {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    int phase;           /* 0 instantiated, 1 initialisation mode, 2 stepping, 3 terminated, 4 error */
    double time;         /* current communication point [s] */
    double r[NR > 0 ? NR : 1];
    int iv[NI > 0 ? NI : 1];
    double der[NR > 0 ? NR : 1];
    double *x;           /* model state, length nx */
    size_t nx;
    int outputs_valid;   /* outputs in r[] are up to date with state and inputs */
    void *model;         /* model-private derived data */
} Instance;

/* Log a message through the master's logger (category "logError" or "logStatusWarning"/"logAll"). */
void fmu_log(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...);
/* Allocate (zeroed) the model's continuous state; returns 0 on success. */
int fmu_alloc_state(Instance *inst, size_t nx);

/* Implemented by each model. Return 0 on success; on failure log a message naming the parameter. */
int model_check_parameters(Instance *inst);        /* at fmi2ExitInitializationMode, before model_init */
int model_init(Instance *inst);                    /* build derived data, initial state */
void model_free(Instance *inst);                   /* free `model` */
int model_step(Instance *inst, double h);          /* advance state from inst->time to inst->time + h */
void model_outputs(Instance *inst);                /* compute outputs in r[] from state and inputs */

#endif
