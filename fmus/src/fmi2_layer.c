/* Generic FMI 2.0 Co-Simulation layer, after modelica/Reference-FMUs: each FMI 2 call translated to the
 * version-neutral core (core.c). It knows nothing about the model beyond instance.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

#define UNUSED(x) (void)(x)

/* The host's callbacks, copied (the importer need not keep its struct alive). */
static void log2_adapter(void *host, const char *name, int status, const char *category, const char *message) {
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)host;
    if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, (fmi2Status)status, category, "%s", message);
}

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
    fmi2CallbackFunctions *cb;
    Instance *inst;
    UNUSED(fmuResourceLocation);
    UNUSED(visible);
    if (!functions) return NULL;
    cb = (fmi2CallbackFunctions *)malloc(sizeof *cb);
    if (!cb) return NULL;
    *cb = *functions;
    if (fmuType != fmi2CoSimulation) {
        log2_adapter(cb, instanceName, MR_ERROR, "logStatusError", "fmi2Instantiate: this FMU supports Co-Simulation only");
        free(cb);
        return NULL;
    }
    inst = core_instantiate(instanceName, fmuGUID, loggingOn, log2_adapter, cb);
    if (!inst) free(cb);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    free(inst->host);
    core_free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    UNUSED(toleranceDefined);
    UNUSED(tolerance);
    UNUSED(stopTimeDefined);
    UNUSED(stopTime);
    if (!core_mode_ok(inst, "fmi2SetupExperiment", M(MODE_INSTANTIATED))) return fmi2Error;
    return (fmi2Status)core_setup(inst, startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return (fmi2Status)core_enter_initialization((Instance *)c, "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return (fmi2Status)core_exit_initialization((Instance *)c, "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)core_terminate((Instance *)c, "fmi2Terminate"); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)core_reset((Instance *)c); }

/* --- get / set (FMI 2 value references are the core's) ---------------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return (fmi2Status)core_get_real((Instance *)c, "fmi2GetReal", vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return (fmi2Status)core_get_int((Instance *)c, "fmi2GetInteger", vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return (fmi2Status)core_get_bool((Instance *)c, "fmi2GetBoolean", vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return (fmi2Status)core_set_real((Instance *)c, "fmi2SetReal", vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return (fmi2Status)core_set_int((Instance *)c, "fmi2SetInteger", vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return (fmi2Status)core_set_bool((Instance *)c, "fmi2SetBoolean", vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    UNUSED(vr);
    UNUSED(value);
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)core_fail((Instance *)c, "fmi2GetString", "this FMU has no String variables");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    UNUSED(vr);
    UNUSED(value);
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)core_fail((Instance *)c, "fmi2SetString", "this FMU has no String variables");
}

/* --- co-simulation ---------------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    return (fmi2Status)core_do_step((Instance *)c, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (!inst || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = inst->time;
        return fmi2OK;
    }
    return (fmi2Status)core_fail(inst, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is supported");
}

/* --- unsupported optional features (declared false in modelDescription.xml) ------------------------------- */
#define UNSUPPORTED(c, fn) return (fmi2Status)core_fail((Instance *)(c), fn, "not supported")

fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED(c, "fmi2CancelStep"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    UNUSED(s);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2GetStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    UNUSED(s);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    UNUSED(s);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    UNUSED(s);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2GetStringStatus");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    UNUSED(vr);
    UNUSED(nvr);
    UNUSED(order);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    UNUSED(vr);
    UNUSED(nvr);
    UNUSED(order);
    UNUSED(value);
    UNSUPPORTED(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    UNUSED(s);
    UNSUPPORTED(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    UNUSED(s);
    UNSUPPORTED(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    UNUSED(s);
    UNSUPPORTED(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    UNUSED(s);
    UNUSED(size);
    UNSUPPORTED(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    UNUSED(s);
    UNUSED(b);
    UNUSED(size);
    UNSUPPORTED(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    UNUSED(b);
    UNUSED(size);
    UNUSED(s);
    UNSUPPORTED(c, "fmi2DeSerializeFMUstate");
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
    UNSUPPORTED(c, "fmi2GetDirectionalDerivative");
}
