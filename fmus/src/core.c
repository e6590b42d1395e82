/* The FMI-version-neutral core (see instance.h): the FMI state machine, value-reference checked get/set over
 * flat arrays, logging, and error statuses instead of crashes. Both FMI layers translate their calls to these. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

void log_message(Instance *inst, int status, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!inst || !inst->log) return;
    if (status == MR_OK && !inst->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->log(inst->host, inst->name, status, category, buf);
}

int core_fail(Instance *inst, const char *fn, const char *why) {
    log_message(inst, MR_ERROR, "logStatusError", "%s: %s", fn, why);
    return MR_ERROR;
}

int core_mode_ok(Instance *inst, const char *fn, int mask) {
    if (!inst) return 0;
    if (mask & M(inst->mode)) return 1;
    log_message(inst, MR_ERROR, "logStatusError", "%s: not allowed in the current state (%d)", fn, inst->mode);
    return 0;
}

Instance *core_instantiate(const char *name, const char *token, int logging_on, mr_log_fn log, void *host) {
    Instance *inst;
    if (!token || strcmp(token, MR_GUID) != 0) {
        if (log) log(host, name ? name : "instance", MR_ERROR, "logStatusError", "instantiate: GUID mismatch (expected " MR_GUID ")");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->log = log;
    inst->host = host;
    snprintf(inst->name, sizeof inst->name, "%s", name ? name : "instance");
    inst->logging_on = logging_on;
    if (model_allocate(inst) != MR_OK) {
        core_free(inst);
        return NULL;
    }
    model_set_defaults(inst);
    inst->mode = MODE_INSTANTIATED;
    return inst;
}

void core_free(Instance *inst) {
    if (!inst) return;
    model_free(inst);
    free(inst);
}

int core_setup(Instance *inst, double start_time) {
    if (!isfinite(start_time)) return core_fail(inst, "setup", "start time is not finite");
    inst->time = start_time;
    return MR_OK;
}

int core_enter_initialization(Instance *inst, const char *fn) {
    if (!core_mode_ok(inst, fn, M(MODE_INSTANTIATED))) return MR_ERROR;
    inst->mode = MODE_INITIALIZATION;
    return MR_OK;
}

int core_exit_initialization(Instance *inst, const char *fn) {
    if (!core_mode_ok(inst, fn, M(MODE_INITIALIZATION))) return MR_ERROR;
    if (model_initialize(inst) != MR_OK) {
        inst->mode = MODE_ERROR;
        return MR_ERROR;
    }
    inst->mode = MODE_STEP;
    return MR_OK;
}

int core_terminate(Instance *inst, const char *fn) {
    if (!core_mode_ok(inst, fn, M(MODE_STEP) | M(MODE_ERROR))) return MR_ERROR;
    inst->mode = MODE_TERMINATED;
    return MR_OK;
}

int core_reset(Instance *inst) {
    if (!inst) return MR_ERROR;
    model_set_defaults(inst);
    inst->time = 0.0;
    inst->mode = MODE_INSTANTIATED;
    return MR_OK;
}

/* --- get / set -------------------------------------------------------------------------------------------- */
#define ANY_MODE (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED) | M(MODE_ERROR))
#define SET_MODES (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP))

#define DEFINE_GET(NAME, T, STORE, COUNT)                                                                      \
    int NAME(Instance *inst, const char *fn, const unsigned vr[], size_t n, T value[]) {                       \
        size_t k;                                                                                              \
        if (!core_mode_ok(inst, fn, ANY_MODE)) return MR_ERROR;                                                \
        if (n > 0 && (!vr || !value)) return core_fail(inst, fn, "NULL argument");                            \
        for (k = 0; k < n; k++) {                                                                              \
            if (vr[k] >= COUNT) return core_fail(inst, fn, "unknown value reference");                        \
            value[k] = inst->STORE[vr[k]];                                                                     \
        }                                                                                                      \
        return MR_OK;                                                                                          \
    }
DEFINE_GET(core_get_real, double, real, MR_NREAL)
DEFINE_GET(core_get_int, int, integer, MR_NINT)
DEFINE_GET(core_get_bool, int, boolean, MR_NBOOL)

/* Settable before initialization if a parameter or input; in step mode only if an input or a tunable
 * parameter (the generated tables say which). */
static int settable(Instance *inst, const char *fn, const signed char *table, size_t n, unsigned vr) {
    int allowed;
    if (vr >= n) {
        core_fail(inst, fn, "unknown value reference");
        return 0;
    }
    allowed = table[vr];
    if (allowed == MR_SET_NEVER) {
        log_message(inst, MR_ERROR, "logStatusError", "%s: value reference %u is an output", fn, vr);
        return 0;
    }
    if (inst->mode == MODE_STEP && allowed != MR_SET_ALWAYS) {
        log_message(inst, MR_ERROR, "logStatusError",
                    "%s: value reference %u is a fixed parameter and cannot change after initialization", fn, vr);
        return 0;
    }
    return 1;
}

int core_set_real(Instance *inst, const char *fn, const unsigned vr[], size_t n, const double value[]) {
    size_t k;
    int params_changed = 0;
    if (!core_mode_ok(inst, fn, SET_MODES)) return MR_ERROR;
    if (n > 0 && (!vr || !value)) return core_fail(inst, fn, "NULL argument");
    for (k = 0; k < n; k++) {
        if (!settable(inst, fn, mr_real_settable, MR_NREAL, vr[k])) return MR_ERROR;
        if (!isfinite(value[k])) {
            log_message(inst, MR_ERROR, "logStatusError", "%s: %s = %g is not finite", fn, mr_real_names[vr[k]],
                        value[k]);
            return MR_ERROR;
        }
    }
    for (k = 0; k < n; k++) {
        inst->real[vr[k]] = value[k];
        if (vr[k] < MR_VR_INPUT0) params_changed = 1;
    }
    if (params_changed) inst->params_dirty = 1;
    if (params_changed && inst->mode == MODE_STEP) return model_after_parameter_change(inst);
    return MR_OK;
}

int core_set_int(Instance *inst, const char *fn, const unsigned vr[], size_t n, const int value[]) {
    size_t k;
    if (!core_mode_ok(inst, fn, SET_MODES)) return MR_ERROR;
    if (n > 0 && (!vr || !value)) return core_fail(inst, fn, "NULL argument");
    for (k = 0; k < n; k++)
        if (!settable(inst, fn, mr_int_settable, MR_NINT, vr[k])) return MR_ERROR;
    for (k = 0; k < n; k++) inst->integer[vr[k]] = value[k];
    inst->params_dirty = 1;
    return MR_OK;
}

int core_set_bool(Instance *inst, const char *fn, const unsigned vr[], size_t n, const int value[]) {
    size_t k;
    if (!core_mode_ok(inst, fn, SET_MODES)) return MR_ERROR;
    if (n > 0 && (!vr || !value)) return core_fail(inst, fn, "NULL argument");
    for (k = 0; k < n; k++)
        if (!settable(inst, fn, mr_bool_settable, MR_NBOOL, vr[k])) return MR_ERROR;
    for (k = 0; k < n; k++) inst->boolean[vr[k]] = value[k] ? 1 : 0;
    inst->params_dirty = 1;
    if (inst->mode == MODE_STEP) return model_after_parameter_change(inst);
    return MR_OK;
}

int core_do_step(Instance *inst, const char *fn, double t, double h) {
    int status;
    if (!core_mode_ok(inst, fn, M(MODE_STEP))) return MR_ERROR;
    if (!(h > 0.0) || !isfinite(h)) return core_fail(inst, fn, "communication step size must be positive and finite");
    if (fabs(t - inst->time) > 1e-9 * (1.0 + fabs(inst->time))) {
        log_message(inst, MR_ERROR, "logStatusError", "%s: communication point %.17g does not match the FMU time %.17g",
                    fn, t, inst->time);
        return MR_ERROR;
    }
    status = model_do_step(inst, h);
    if (status != MR_OK) {
        inst->mode = MODE_ERROR;
        return status;
    }
    inst->time = t + h;
    return MR_OK;
}
