/* Generic FMI 3.0 Co-Simulation layer over the same version-neutral core as the FMI 2 layer (core.c), after
 * modelica/Reference-FMUs' src/fmi3Functions.c. FMI 3 value references are unique across types and may name
 * arrays: the generated tables mr3_kind / mr3_first / mr3_length map each to a run of the core's per-type
 * value references. Every FMI 3 function is exported (importers bind them all); the ones this Co-Simulation
 * FMU does not support log why and return fmi3Error. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"

#define UNUSED(x) (void)(x)
#define MR3_KIND_TIME 3

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Host3;

static void log3_adapter(void *host, const char *name, int status, const char *category, const char *message) {
    const Host3 *h = (const Host3 *)host;
    UNUSED(name);
    if (h && h->log) h->log(h->env, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Instance *inst = (Instance *)instance;
    UNUSED(nCategories);
    UNUSED(categories);
    if (!inst) return fmi3Error;
    inst->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Host3 *host;
    Instance *inst;
    UNUSED(resourcePath);
    UNUSED(visible);
    UNUSED(earlyReturnAllowed);
    UNUSED(requiredIntermediateVariables);
    UNUSED(nRequiredIntermediateVariables);
    UNUSED(intermediateUpdate);
    host = (Host3 *)malloc(sizeof *host);
    if (!host) return NULL;
    host->env = instanceEnvironment;
    host->log = logMessage;
    if (eventModeUsed) {
        log3_adapter(host, instanceName, MR_ERROR, "logStatusError", "fmi3InstantiateCoSimulation: no event mode");
        free(host);
        return NULL;
    }
    inst = core_instantiate(instanceName, instantiationToken, loggingOn, log3_adapter, host);
    if (!inst) free(host);
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    UNUSED(instantiationToken);
    UNUSED(resourcePath);
    UNUSED(visible);
    UNUSED(loggingOn);
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "Co-Simulation only");
    UNUSED(instanceName);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    UNUSED(clockUpdate);
    UNUSED(lockPreemption);
    UNUSED(unlockPreemption);
    return fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible, loggingOn,
                                        instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (!inst) return;
    free(inst->host);
    core_free(inst);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance *inst = (Instance *)instance;
    UNUSED(toleranceDefined);
    UNUSED(tolerance);
    UNUSED(stopTimeDefined);
    UNUSED(stopTime);
    if (!core_mode_ok(inst, "fmi3EnterInitializationMode", M(MODE_INSTANTIATED))) return fmi3Error;
    if (core_setup(inst, startTime) != MR_OK) return fmi3Error;
    return (fmi3Status)core_enter_initialization(inst, "fmi3EnterInitializationMode");
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)core_exit_initialization((Instance *)instance, "fmi3ExitInitializationMode");
}
fmi3Status fmi3Terminate(fmi3Instance instance) {
    return (fmi3Status)core_terminate((Instance *)instance, "fmi3Terminate");
}
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)core_reset((Instance *)instance); }

/* --- get / set: FMI 3 value reference -> run of core value references ------------------------------------ */
static int expand(Instance *inst, const char *fn, int kind, fmi3ValueReference vr, size_t pos, size_t n_values) {
    if (vr >= MR3_NVR || mr3_kind[vr] != kind) {
        log_message(inst, MR_ERROR, "logStatusError", "%s: unknown value reference %u for this type", fn, vr);
        return 0;
    }
    if (pos + (size_t)mr3_length[vr] > n_values) {
        log_message(inst, MR_ERROR, "logStatusError", "%s: nValues %zu is too small", fn, n_values);
        return 0;
    }
    return 1;
}

#define CHECK_TOTAL(fn, pos, nValues) \
    if ((pos) != (nValues)) return (fmi3Status)core_fail(inst, fn, "nValues does not match the variables' sizes")

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t k, pos = 0;
    if (nValueReferences > 0 && (!valueReferences || !values)) return (fmi3Status)core_fail(inst, "fmi3GetFloat64", "NULL argument");
    for (k = 0; k < nValueReferences; k++) {
        fmi3ValueReference vr = valueReferences[k];
        if (vr < MR3_NVR && mr3_kind[vr] == MR3_KIND_TIME && pos < nValues && inst) {
            values[pos++] = inst->time; /* the independent variable */
            continue;
        }
        if (!expand(inst, "fmi3GetFloat64", 0, vr, pos, nValues)) return fmi3Error;
        if (core_get_real(inst, "fmi3GetFloat64", &mr_identity[mr3_first[vr]], (size_t)mr3_length[vr], &values[pos]))
            return fmi3Error;
        pos += (size_t)mr3_length[vr];
    }
    CHECK_TOTAL("fmi3GetFloat64", pos, nValues);
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t k, pos = 0;
    if (nValueReferences > 0 && (!valueReferences || !values)) return (fmi3Status)core_fail(inst, "fmi3SetFloat64", "NULL argument");
    for (k = 0; k < nValueReferences; k++) {
        fmi3ValueReference vr = valueReferences[k];
        if (!expand(inst, "fmi3SetFloat64", 0, vr, pos, nValues)) return fmi3Error;
        if (core_set_real(inst, "fmi3SetFloat64", &mr_identity[mr3_first[vr]], (size_t)mr3_length[vr], &values[pos]))
            return fmi3Error;
        pos += (size_t)mr3_length[vr];
    }
    CHECK_TOTAL("fmi3SetFloat64", pos, nValues);
    return fmi3OK;
}

/* Int32 and Boolean variables are scalars; Booleans convert between fmi3Boolean and the core's int. */
#define DEFINE_SCALAR_IO(NAME, T, KIND, CORE, CONST, TO_CORE, FROM_CORE)                                      \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                    CONST T values[], size_t nValues) {                                                        \
        Instance *inst = (Instance *)instance;                                                                 \
        size_t k;                                                                                              \
        if (nValueReferences > 0 && (!valueReferences || !values)) return (fmi3Status)core_fail(inst, #NAME, "NULL argument"); \
        if (nValues != nValueReferences) return (fmi3Status)core_fail(inst, #NAME, "nValues must equal nValueReferences"); \
        for (k = 0; k < nValueReferences; k++) {                                                               \
            fmi3ValueReference vr = valueReferences[k];                                                        \
            int v = 0;                                                                                         \
            unsigned core_vr;                                                                                  \
            if (!expand(inst, #NAME, KIND, vr, k, nValues)) return fmi3Error;                                  \
            core_vr = (unsigned)mr3_first[vr];                                                                 \
            TO_CORE;                                                                                           \
            if (CORE(inst, #NAME, &core_vr, 1, &v)) return fmi3Error;                                          \
            FROM_CORE;                                                                                         \
        }                                                                                                      \
        return fmi3OK;                                                                                         \
    }
DEFINE_SCALAR_IO(fmi3GetInt32, fmi3Int32, 1, core_get_int, , (void)0, values[k] = (fmi3Int32)v)
DEFINE_SCALAR_IO(fmi3SetInt32, fmi3Int32, 1, core_set_int, const, v = (int)values[k], (void)0)
DEFINE_SCALAR_IO(fmi3GetBoolean, fmi3Boolean, 2, core_get_bool, , (void)0, values[k] = v ? fmi3True : fmi3False)
DEFINE_SCALAR_IO(fmi3SetBoolean, fmi3Boolean, 2, core_set_bool, const, v = values[k] ? 1 : 0, (void)0)

/* Types this FMU has no variables of: only an empty call succeeds. */
#define DEFINE_NO_VARIABLES(NAME, T, CONST)                                                                     \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                    CONST T values[], size_t nValues) {                                                        \
        UNUSED(valueReferences);                                                                               \
        UNUSED(values);                                                                                        \
        UNUSED(nValues);                                                                                       \
        if (nValueReferences == 0) return fmi3OK;                                                              \
        return (fmi3Status)core_fail((Instance *)instance, #NAME, "this FMU has no variables of this type");    \
    }
DEFINE_NO_VARIABLES(fmi3GetFloat32, fmi3Float32, )
DEFINE_NO_VARIABLES(fmi3GetInt8, fmi3Int8, )
DEFINE_NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, )
DEFINE_NO_VARIABLES(fmi3GetInt16, fmi3Int16, )
DEFINE_NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, )
DEFINE_NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, )
DEFINE_NO_VARIABLES(fmi3GetInt64, fmi3Int64, )
DEFINE_NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, )
DEFINE_NO_VARIABLES(fmi3GetString, fmi3String, )
DEFINE_NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
DEFINE_NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
DEFINE_NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
DEFINE_NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
DEFINE_NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
DEFINE_NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
DEFINE_NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
DEFINE_NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
DEFINE_NO_VARIABLES(fmi3SetString, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    UNUSED(valueReferences);
    UNUSED(valueSizes);
    UNUSED(values);
    UNUSED(nValues);
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)core_fail((Instance *)instance, "fmi3GetBinary", "this FMU has no Binary variables");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    UNUSED(valueReferences);
    UNUSED(valueSizes);
    UNUSED(values);
    UNUSED(nValues);
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)core_fail((Instance *)instance, "fmi3SetBinary", "this FMU has no Binary variables");
}

/* --- co-simulation ---------------------------------------------------------------------------------------- */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *inst = (Instance *)instance;
    int status;
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    status = core_do_step(inst, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime && inst) *lastSuccessfulTime = inst->time;
    return (fmi3Status)status;
}


