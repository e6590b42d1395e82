/* Instance data and the FMI-version-neutral core shared by the FMI 2 and FMI 3 layers (fmi2_layer.c,
 * fmi3_layer.c), after the Reference-FMUs' split into a model and generic layers. Nothing here includes an
 * FMI header: statuses are FMI's numeric codes (identical in FMI 2 and 3), the logger is the layer's adapter.
 * Layout constants and variable tables come from the generated mr_layout.h. */
#ifndef MR_INSTANCE_H
#define MR_INSTANCE_H

#include <stddef.h>
#include <stdint.h>

#include "mr_layout.h"

enum { MR_OK = 0, MR_WARNING = 1, MR_DISCARD = 2, MR_ERROR = 3 };

typedef enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEP, MODE_TERMINATED, MODE_ERROR } Mode;

/* The layer's adapter to its host logger (FMI 2 and 3 loggers differ in signature). */
typedef void (*mr_log_fn)(void *host, const char *instance_name, int status, const char *category,
                          const char *message);

typedef struct {
    mr_log_fn log;
    void *host; /* the layer's logger context */
    char name[256];
    int logging_on;
    Mode mode;
    double time;
    /* FMI variable storage, indexed by FMI 2 value reference (per base type). */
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
    void (*step_fn)(void); /* mr_step or its variant for n_rotors (model.c casts it back) */
    /* CasADi work memory, sized once at instantiation for the largest generated function. */
    const double **arg;
    double **res;
    long long *iw;
    double *w;
} Instance;

void log_message(Instance *inst, int status, const char *category, const char *fmt, ...);

/* Model hooks (model.c). Each returns MR_OK or MR_ERROR after logging why. */
int model_allocate(Instance *inst);
void model_free(Instance *inst);
void model_set_defaults(Instance *inst);
int model_initialize(Instance *inst);
int model_do_step(Instance *inst, double step);
int model_after_parameter_change(Instance *inst);

/* Version-neutral FMI behaviour (core.c): state machine, checked get/set, stepping. ``fn`` names the FMI
 * function for messages. Booleans and integers travel as int. */
#define M(x) (1 << (x))
Instance *core_instantiate(const char *name, const char *token, int logging_on, mr_log_fn log, void *host);
void core_free(Instance *inst);
int core_mode_ok(Instance *inst, const char *fn, int mask);
int core_fail(Instance *inst, const char *fn, const char *why);
int core_setup(Instance *inst, double start_time);
int core_enter_initialization(Instance *inst, const char *fn);
int core_exit_initialization(Instance *inst, const char *fn);
int core_terminate(Instance *inst, const char *fn);
int core_reset(Instance *inst);
int core_get_real(Instance *inst, const char *fn, const unsigned vr[], size_t n, double value[]);
int core_get_int(Instance *inst, const char *fn, const unsigned vr[], size_t n, int value[]);
int core_get_bool(Instance *inst, const char *fn, const unsigned vr[], size_t n, int value[]);
int core_set_real(Instance *inst, const char *fn, const unsigned vr[], size_t n, const double value[]);
int core_set_int(Instance *inst, const char *fn, const unsigned vr[], size_t n, const int value[]);
int core_set_bool(Instance *inst, const char *fn, const unsigned vr[], size_t n, const int value[]);
int core_do_step(Instance *inst, const char *fn, double t, double h);

#endif
