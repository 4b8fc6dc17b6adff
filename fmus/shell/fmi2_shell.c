/* fmi2_shell.c - FMI 2.0 co-simulation adapter over core.c (model-agnostic). */
#include <stdlib.h>

#include "core.h"
#include "fmi2Functions.h"

#define INST ((Instance *)c)

/* Check the instance pointer and the call-sequence mask, or return fmi2Error. */
#define ENTER(fn, mask)                                  \
    do {                                                 \
        if (!c) return fmi2Error;                        \
        if (!core_allowed(INST, fn, mask)) return fmi2Error; \
    } while (0)

#define NOT_SUPPORTED(fn)                                             \
    do {                                                              \
        if (c) core_log(INST, CS_ERROR, "%s is not supported.", fn);  \
        return fmi2Error;                                             \
    } while (0)

static void log_fmi2(const Instance *S, CoreStatus status, const char *category,
                     const char *message) {
    const fmi2CallbackFunctions *f = S->cb;
    if (f && f->logger) f->logger(S->env, S->name, (fmi2Status)status, category, "%s", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ENTER("fmi2SetDebugLogging", ST_ANY);
    INST->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance *S;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    S = core_new(instanceName, fmuGUID, log_fmi2, functions, functions->componentEnvironment,
                 loggingOn != fmi2False);
    if (S && fmuType != fmi2CoSimulation) {
        core_log(S, CS_ERROR, "Only co-simulation is supported.");
        core_free(S);
        return NULL;
    }
    return S;
}

void fmi2FreeInstance(fmi2Component c) { core_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    ENTER("fmi2SetupExperiment", ST_INSTANTIATED);
    INST->t0 = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", ST_INSTANTIATED);
    return (fmi2Status)core_enter_init(INST, INST->t0);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER("fmi2ExitInitializationMode", ST_INIT);
    return (fmi2Status)core_exit_init(INST);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", ST_STEP | ST_ERROR);
    INST->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", ST_ANY);
    core_reset(INST);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    ENTER("fmi2GetReal", ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR);
    return (fmi2Status)core_get(INST, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    ENTER("fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP);
    return (fmi2Status)core_set(INST, vr, nvr, value);
}

/* The models have Real variables only: other types exist for no value reference. */
#define NO_VARIABLES_OF_TYPE(fn)                                                     \
    do {                                                                             \
        if (!c) return fmi2Error;                                                    \
        if (nvr == 0) return fmi2OK;                                                 \
        core_log(INST, CS_ERROR, "%s: the model has no variables of this type.", fn); \
        return fmi2Error;                                                            \
    } while (0)

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2GetString");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2SetInteger");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr, (void)value;
    NO_VARIABLES_OF_TYPE("fmi2SetString");
}

/* Capabilities declared false in modelDescription.xml. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    NOT_SUPPORTED("fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    NOT_SUPPORTED("fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    NOT_SUPPORTED("fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s, (void)size;
    NOT_SUPPORTED("fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)s, (void)b, (void)size;
    NOT_SUPPORTED("fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s) {
    (void)s, (void)b, (void)size;
    NOT_SUPPORTED("fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown, (void)nUnknown, (void)vKnown, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    NOT_SUPPORTED("fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    NOT_SUPPORTED("fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    NOT_SUPPORTED("fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER("fmi2DoStep", ST_STEP);
    return (fmi2Status)core_do_step(INST, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) { NOT_SUPPORTED("fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    NOT_SUPPORTED("fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (c && s == fmi2LastSuccessfulTime && value) {
        *value = solver_time(INST);
        return fmi2OK;
    }
    NOT_SUPPORTED("fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    NOT_SUPPORTED("fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    NOT_SUPPORTED("fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    NOT_SUPPORTED("fmi2GetStringStatus");
}
