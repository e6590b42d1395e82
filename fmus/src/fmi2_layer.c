/* Generic FMI 2.0 Co-Simulation layer, after modelica/Reference-FMUs: the FMI state machine, value-reference
 * checked get/set over flat arrays, logging, and error statuses instead of crashes. It knows nothing about
 * the model beyond the generated tables in mr_layout.h and the hooks declared in instance.h. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

#define UNUSED(x) (void)(x)

void log_message(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!inst || !inst->cb.logger) return;
    if (status == fmi2OK && !inst->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, category, "%s", buf);
}

static fmi2Status fail(Instance *inst, const char *fn, const char *why) {
    log_message(inst, fmi2Error, "logStatusError", "%s: %s", fn, why);
    return fmi2Error;
}

/* Allowed modes per call, as a bit mask of Mode values. */
#define M(x) (1 << (x))
static int mode_ok(Instance *inst, const char *fn, int mask) {
    if (!inst) return 0;
    if (mask & M(inst->mode)) return 1;
    log_message(inst, fmi2Error, "logStatusError", "%s: not allowed in the current state (%d)", fn, inst->mode);
    return 0;
}

/* ---------------------------------------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = (Instance *)c;
    UNUSED(nCategories);
    UNUSED(categories);
    if (!inst) return fmi2Error;
    inst->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    UNUSED(fmuResourceLocation);
    UNUSED(visible);
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MR_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmi2Instantiate: GUID mismatch (expected %s)", MR_GUID);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->cb = *functions;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : "instance");
    inst->logging_on = loggingOn;
    if (model_allocate(inst) != fmi2OK) {
        model_free(inst);
        free(inst);
        return NULL;
    }
    model_set_defaults(inst);
    inst->mode = MODE_INSTANTIATED;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    model_free(inst);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    UNUSED(toleranceDefined);
    UNUSED(tolerance);
    UNUSED(stopTimeDefined);
    UNUSED(stopTime);
    if (!mode_ok(inst, "fmi2SetupExperiment", M(MODE_INSTANTIATED))) return fmi2Error;
    if (!isfinite(startTime)) return fail(inst, "fmi2SetupExperiment", "start time is not finite");
    inst->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!mode_ok(inst, "fmi2EnterInitializationMode", M(MODE_INSTANTIATED))) return fmi2Error;
    inst->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!mode_ok(inst, "fmi2ExitInitializationMode", M(MODE_INITIALIZATION))) return fmi2Error;
    if (model_initialize(inst) != fmi2OK) {
        inst->mode = MODE_ERROR;
        return fmi2Error;
    }
    inst->mode = MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!mode_ok(inst, "fmi2Terminate", M(MODE_STEP) | M(MODE_ERROR))) return fmi2Error;
    inst->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi2Error;
    model_set_defaults(inst);
    inst->time = 0.0;
    inst->mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* --- get / set -------------------------------------------------------------------------------------------- */
#define ANY_ACTIVE (M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED) | M(MODE_ERROR))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    if (!mode_ok(inst, "fmi2GetReal", ANY_ACTIVE | M(MODE_INSTANTIATED))) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2GetReal", "NULL argument");
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= MR_NREAL) return fail(inst, "fmi2GetReal", "unknown value reference");
        value[k] = inst->real[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    if (!mode_ok(inst, "fmi2GetInteger", ANY_ACTIVE | M(MODE_INSTANTIATED))) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2GetInteger", "NULL argument");
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= MR_NINT) return fail(inst, "fmi2GetInteger", "unknown value reference");
        value[k] = inst->integer[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    if (!mode_ok(inst, "fmi2GetBoolean", ANY_ACTIVE | M(MODE_INSTANTIATED))) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2GetBoolean", "NULL argument");
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= MR_NBOOL) return fail(inst, "fmi2GetBoolean", "unknown value reference");
        value[k] = inst->boolean[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    UNUSED(vr);
    UNUSED(value);
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "fmi2GetString", "this FMU has no String variables");
}

/* A variable may be set before initialization if it is a parameter or input; in step mode only if it is an
 * input or a tunable parameter (the generated tables say which). */
static int settable(Instance *inst, const char *fn, const signed char *table, size_t n, fmi2ValueReference vr) {
    int allowed;
    if (vr >= n) {
        fail(inst, fn, "unknown value reference");
        return 0;
    }
    allowed = table[vr];
    if (allowed == MR_SET_NEVER) {
        log_message(inst, fmi2Error, "logStatusError", "%s: value reference %u is an output", fn, vr);
        return 0;
    }
    if (inst->mode == MODE_STEP && allowed != MR_SET_ALWAYS) {
        log_message(inst, fmi2Error, "logStatusError",
                    "%s: value reference %u is a fixed parameter and cannot change after initialization", fn, vr);
        return 0;
    }
    return 1;
}

#define SET_MODES (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP))

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    int params_changed = 0;
    if (!mode_ok(inst, "fmi2SetReal", SET_MODES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2SetReal", "NULL argument");
    for (k = 0; k < nvr; k++) {
        if (!settable(inst, "fmi2SetReal", mr_real_settable, MR_NREAL, vr[k])) return fmi2Error;
        if (!isfinite(value[k])) {
            log_message(inst, fmi2Error, "logStatusError", "fmi2SetReal: %s = %g is not finite",
                        mr_real_names[vr[k]], value[k]);
            return fmi2Error;
        }
    }
    for (k = 0; k < nvr; k++) {
        inst->real[vr[k]] = value[k];
        if (vr[k] < MR_VR_INPUT0) params_changed = 1;
    }
    if (params_changed) inst->params_dirty = 1;
    if (params_changed && inst->mode == MODE_STEP) return model_after_parameter_change(inst);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    if (!mode_ok(inst, "fmi2SetInteger", SET_MODES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2SetInteger", "NULL argument");
    for (k = 0; k < nvr; k++)
        if (!settable(inst, "fmi2SetInteger", mr_int_settable, MR_NINT, vr[k])) return fmi2Error;
    for (k = 0; k < nvr; k++) inst->integer[vr[k]] = value[k];
    inst->params_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    size_t k;
    if (!mode_ok(inst, "fmi2SetBoolean", SET_MODES)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return fail(inst, "fmi2SetBoolean", "NULL argument");
    for (k = 0; k < nvr; k++)
        if (!settable(inst, "fmi2SetBoolean", mr_bool_settable, MR_NBOOL, vr[k])) return fmi2Error;
    for (k = 0; k < nvr; k++) inst->boolean[vr[k]] = value[k] ? 1 : 0;
    inst->params_dirty = 1;
    if (inst->mode == MODE_STEP) return model_after_parameter_change(inst);
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    UNUSED(vr);
    UNUSED(value);
    if (nvr == 0) return fmi2OK;
    return fail((Instance *)c, "fmi2SetString", "this FMU has no String variables");
}

/* --- co-simulation ---------------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    fmi2Status status;
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    if (!mode_ok(inst, "fmi2DoStep", M(MODE_STEP))) return fmi2Error;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize))
        return fail(inst, "fmi2DoStep", "communication step size must be positive and finite");
    if (fabs(currentCommunicationPoint - inst->time) > 1e-9 * (1.0 + fabs(inst->time))) {
        log_message(inst, fmi2Error, "logStatusError",
                    "fmi2DoStep: communication point %.17g does not match the FMU time %.17g",
                    currentCommunicationPoint, inst->time);
        return fmi2Error;
    }
    status = model_do_step(inst, communicationStepSize);
    if (status != fmi2OK) {
        inst->mode = MODE_ERROR;
        return status;
    }
    inst->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Instance *)c, "fmi2CancelStep", "asynchronous stepping is not supported");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    UNUSED(s);
    UNUSED(value);
    return fail((Instance *)c, "fmi2GetStatus", "not supported (steps are synchronous)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (!inst || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = inst->time;
        return fmi2OK;
    }
    return fail(inst, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is supported");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    UNUSED(s);
    UNUSED(value);
    return fail((Instance *)c, "fmi2GetIntegerStatus", "not supported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    UNUSED(s);
    UNUSED(value);
    return fail((Instance *)c, "fmi2GetBooleanStatus", "not supported");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    UNUSED(s);
    UNUSED(value);
    return fail((Instance *)c, "fmi2GetStringStatus", "not supported");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    UNUSED(vr);
    UNUSED(nvr);
    UNUSED(order);
    UNUSED(value);
    return fail((Instance *)c, "fmi2SetRealInputDerivatives", "not supported (inputs are held over a step)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    UNUSED(vr);
    UNUSED(nvr);
    UNUSED(order);
    UNUSED(value);
    return fail((Instance *)c, "fmi2GetRealOutputDerivatives", "not supported");
}

/* --- unsupported optional features (declared false in modelDescription.xml) ------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    UNUSED(s);
    return fail((Instance *)c, "fmi2GetFMUstate", "not supported");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    UNUSED(s);
    return fail((Instance *)c, "fmi2SetFMUstate", "not supported");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    UNUSED(s);
    return fail((Instance *)c, "fmi2FreeFMUstate", "not supported");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    UNUSED(s);
    UNUSED(size);
    return fail((Instance *)c, "fmi2SerializedFMUstateSize", "not supported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    UNUSED(s);
    UNUSED(b);
    UNUSED(size);
    return fail((Instance *)c, "fmi2SerializeFMUstate", "not supported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    UNUSED(b);
    UNUSED(size);
    UNUSED(s);
    return fail((Instance *)c, "fmi2DeSerializeFMUstate", "not supported");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    UNUSED(u);
    UNUSED(nu);
    UNUSED(z);
    UNUSED(nz);
    UNUSED(dv);
    UNUSED(dz);
    return fail((Instance *)c, "fmi2GetDirectionalDerivative", "not supported");
}
