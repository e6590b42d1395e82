/* Instance data shared by the generic FMI 2 layer (fmi2_layer.c) and the model (model.c).
 * Layout constants and variable tables come from the generated mr_layout.h. */
#ifndef MR_INSTANCE_H
#define MR_INSTANCE_H

#include <stdint.h>
#include "fmi2Functions.h"
#include "mr_layout.h"

typedef enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEP, MODE_TERMINATED, MODE_ERROR } Mode;

typedef struct {
    fmi2CallbackFunctions cb;
    char name[256];
    int logging_on;
    Mode mode;
    double time;
    /* FMI variable storage, indexed by value reference (per base type). */
    double real[MR_NREAL];
    int integer[MR_NINT];
    int boolean[MR_NBOOL];
    /* Model data. */
    double P[MR_NP];
    double D[MR_ND];       /* parameter-only subexpressions (mr_derive) */
    double prox[MR_NPROX]; /* proximity terms held over the next internal step (mr_proximity) */
    double prox_next[MR_NPROX];
    double x[MR_NX];
    double x_next[MR_NX];
    double white[MR_NW];
    double noise[MR_NNOISE];
    uint64_t rng_turbulence;
    uint64_t rng_sensor;
    int params_dirty;
    /* CasADi work memory, sized once at instantiation for the largest generated function. */
    const double **arg;
    double **res;
    long long *iw;
    double *w;
} Instance;

void log_message(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...);

/* Model hooks (model.c). Each returns fmi2OK or fmi2Error after logging why. */
fmi2Status model_allocate(Instance *inst);
void model_free(Instance *inst);
void model_set_defaults(Instance *inst);
fmi2Status model_initialize(Instance *inst);
fmi2Status model_do_step(Instance *inst, double step);
fmi2Status model_after_parameter_change(Instance *inst);

#endif
