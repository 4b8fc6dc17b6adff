/* fmi3_shell.c - FMI 3.0 co-simulation adapter over core.c (model-agnostic).
 * Co-simulation only, no event mode, no clocks; all variables are Float64 scalars. */
#include <stdlib.h>

#include "core.h"
#include "fmi3Functions.h"

#define INST ((Instance *)instance)
#define VR const fmi3ValueReference valueReferences[], size_t nValueReferences

/* Check the instance pointer and the call-sequence mask, or return fmi3Error. */
#define ENTER(fn, mask)                                         \
    do {                                                        \
        if (!instance) return fmi3Error;                        \
        if (!core_allowed(INST, fn, mask)) return fmi3Error;    \
    } while (0)

#define NOT_SUPPORTED(fn)                                                    \
    {                                                                        \
        if (instance) core_log(INST, CS_ERROR, "%s is not supported.", fn);  \
        return fmi3Error;                                                    \
    }

/* The models have Float64 variables only: other types exist for no value reference. */
#define NO_VARIABLES_OF_TYPE(fn)                                                        \
    {                                                                                   \
        if (!instance) return fmi3Error;                                                \
        if (nValueReferences == 0) return fmi3OK;                                       \
        core_log(INST, CS_ERROR, "%s: the model has no variables of this type.", fn);   \
        return fmi3Error;                                                               \
    }

static void log_fmi3(const Instance *S, CoreStatus status, const char *category,
                     const char *message) {
    fmi3LogMessageCallback log = (fmi3LogMessageCallback)(size_t)S->cb;
    if (log) log(S->env, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER("fmi3SetDebugLogging", ST_ANY);
    INST->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *S = core_new(instanceName, instantiationToken, log_fmi3,
                           (const void *)(size_t)logMessage, instanceEnvironment, loggingOn);
    if (S && eventModeUsed) {
        core_log(S, CS_ERROR, "Event mode is not supported (hasEventMode = false).");
        core_free(S);
        return NULL;
    }
    return S;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { core_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ENTER("fmi3EnterInitializationMode", ST_INSTANTIATED);
    return (fmi3Status)core_enter_init(INST, startTime);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER("fmi3ExitInitializationMode", ST_INIT);
    return (fmi3Status)core_exit_init(INST);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) NOT_SUPPORTED("fmi3EnterEventMode")

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER("fmi3Terminate", ST_STEP | ST_ERROR);
    INST->state = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER("fmi3Reset", ST_ANY);
    core_reset(INST);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, VR, fmi3Float64 values[], size_t nValues) {
    ENTER("fmi3GetFloat64", ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR);
    if (nValues != nValueReferences) {
        core_log(INST, CS_ERROR, "fmi3GetFloat64: nValues must equal nValueReferences.");
        return fmi3Error;
    }
    return (fmi3Status)core_get(INST, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, VR, const fmi3Float64 values[], size_t nValues) {
    ENTER("fmi3SetFloat64", ST_INSTANTIATED | ST_INIT | ST_STEP);
    if (nValues != nValueReferences) {
        core_log(INST, CS_ERROR, "fmi3SetFloat64: nValues must equal nValueReferences.");
        return fmi3Error;
    }
    return (fmi3Status)core_set(INST, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetFloat32(fmi3Instance instance, VR, fmi3Float32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetFloat32")
fmi3Status fmi3GetInt8(fmi3Instance instance, VR, fmi3Int8 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetInt8")
fmi3Status fmi3GetUInt8(fmi3Instance instance, VR, fmi3UInt8 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetUInt8")
fmi3Status fmi3GetInt16(fmi3Instance instance, VR, fmi3Int16 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetInt16")
fmi3Status fmi3GetUInt16(fmi3Instance instance, VR, fmi3UInt16 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetUInt16")
fmi3Status fmi3GetInt32(fmi3Instance instance, VR, fmi3Int32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetInt32")
fmi3Status fmi3GetUInt32(fmi3Instance instance, VR, fmi3UInt32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetUInt32")
fmi3Status fmi3GetInt64(fmi3Instance instance, VR, fmi3Int64 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetInt64")
fmi3Status fmi3GetUInt64(fmi3Instance instance, VR, fmi3UInt64 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetUInt64")
fmi3Status fmi3GetBoolean(fmi3Instance instance, VR, fmi3Boolean v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetBoolean")
fmi3Status fmi3GetString(fmi3Instance instance, VR, fmi3String v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetString")
fmi3Status fmi3GetBinary(fmi3Instance instance, VR, size_t s[], fmi3Binary v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3GetBinary")
fmi3Status fmi3GetClock(fmi3Instance instance, VR, fmi3Clock v[])
    NO_VARIABLES_OF_TYPE("fmi3GetClock")
fmi3Status fmi3SetFloat32(fmi3Instance instance, VR, const fmi3Float32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetFloat32")
fmi3Status fmi3SetInt8(fmi3Instance instance, VR, const fmi3Int8 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetInt8")
fmi3Status fmi3SetUInt8(fmi3Instance instance, VR, const fmi3UInt8 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetUInt8")
fmi3Status fmi3SetInt16(fmi3Instance instance, VR, const fmi3Int16 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetInt16")
fmi3Status fmi3SetUInt16(fmi3Instance instance, VR, const fmi3UInt16 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetUInt16")
fmi3Status fmi3SetInt32(fmi3Instance instance, VR, const fmi3Int32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetInt32")
fmi3Status fmi3SetUInt32(fmi3Instance instance, VR, const fmi3UInt32 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetUInt32")
fmi3Status fmi3SetInt64(fmi3Instance instance, VR, const fmi3Int64 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetInt64")
fmi3Status fmi3SetUInt64(fmi3Instance instance, VR, const fmi3UInt64 v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetUInt64")
fmi3Status fmi3SetBoolean(fmi3Instance instance, VR, const fmi3Boolean v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetBoolean")
fmi3Status fmi3SetString(fmi3Instance instance, VR, const fmi3String v[], size_t n)
    NO_VARIABLES_OF_TYPE("fmi3SetString")
fmi3Status fmi3SetBinary(fmi3Instance instance, VR, const size_t s[], const fmi3Binary v[],
                         size_t n) NO_VARIABLES_OF_TYPE("fmi3SetBinary")
fmi3Status fmi3SetClock(fmi3Instance instance, VR, const fmi3Clock v[])
    NO_VARIABLES_OF_TYPE("fmi3SetClock")

/* Capabilities declared false in modelDescription.xml. */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr,
                                               size_t *n)
    NOT_SUPPORTED("fmi3GetNumberOfVariableDependencies")
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t e1[], fmi3ValueReference independents[],
                                       size_t e2[], fmi3DependencyKind kinds[], size_t n)
    NOT_SUPPORTED("fmi3GetVariableDependencies")
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s)
    NOT_SUPPORTED("fmi3GetFMUState")
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s)
    NOT_SUPPORTED("fmi3SetFMUState")
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s)
    NOT_SUPPORTED("fmi3FreeFMUState")
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *size)
    NOT_SUPPORTED("fmi3SerializedFMUStateSize")
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte b[],
                                 size_t size) NOT_SUPPORTED("fmi3SerializeFMUState")
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte b[], size_t size,
                                   fmi3FMUState *s) NOT_SUPPORTED("fmi3DeserializeFMUState")
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                        size_t nu, const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sens[], size_t nsens)
    NOT_SUPPORTED("fmi3GetDirectionalDerivative")
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                    size_t nu, const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
                                    size_t nsens) NOT_SUPPORTED("fmi3GetAdjointDerivative")
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
    NOT_SUPPORTED("fmi3EnterConfigurationMode")
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
    NOT_SUPPORTED("fmi3ExitConfigurationMode")
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, VR, fmi3Float64 i[],
                                  fmi3IntervalQualifier q[]) NOT_SUPPORTED("fmi3GetIntervalDecimal")
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, VR, fmi3UInt64 c[], fmi3UInt64 r[],
                                   fmi3IntervalQualifier q[])
    NOT_SUPPORTED("fmi3GetIntervalFraction")
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, VR, fmi3Float64 s[])
    NOT_SUPPORTED("fmi3GetShiftDecimal")
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, VR, fmi3UInt64 c[], fmi3UInt64 r[])
    NOT_SUPPORTED("fmi3GetShiftFraction")
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, VR, const fmi3Float64 i[])
    NOT_SUPPORTED("fmi3SetIntervalDecimal")
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, VR, const fmi3UInt64 c[],
                                   const fmi3UInt64 r[]) NOT_SUPPORTED("fmi3SetIntervalFraction")
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, VR, const fmi3Float64 s[])
    NOT_SUPPORTED("fmi3SetShiftDecimal")
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, VR, const fmi3UInt64 c[],
                                const fmi3UInt64 r[]) NOT_SUPPORTED("fmi3SetShiftFraction")
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
    NOT_SUPPORTED("fmi3EvaluateDiscreteStates")
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *a, fmi3Boolean *b,
                                    fmi3Boolean *c, fmi3Boolean *d, fmi3Boolean *e,
                                    fmi3Float64 *f) NOT_SUPPORTED("fmi3UpdateDiscreteStates")

/* Model exchange is not provided. */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
    NOT_SUPPORTED("fmi3EnterContinuousTimeMode")
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean p, fmi3Boolean *e,
                                       fmi3Boolean *t) NOT_SUPPORTED("fmi3CompletedIntegratorStep")
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) NOT_SUPPORTED("fmi3SetTime")
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n)
    NOT_SUPPORTED("fmi3SetContinuousStates")
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 d[], size_t n)
    NOT_SUPPORTED("fmi3GetContinuousStateDerivatives")
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 e[], size_t n)
    NOT_SUPPORTED("fmi3GetEventIndicators")
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n)
    NOT_SUPPORTED("fmi3GetContinuousStates")
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n)
    NOT_SUPPORTED("fmi3GetNominalsOfContinuousStates")
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n)
    NOT_SUPPORTED("fmi3GetNumberOfEventIndicators")
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n)
    NOT_SUPPORTED("fmi3GetNumberOfContinuousStates")

/* Co-simulation. */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER("fmi3EnterStepMode", 0u); /* only reachable from event mode, which is not used */
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, VR, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
    NOT_SUPPORTED("fmi3GetOutputDerivatives")

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    CoreStatus status;
    ENTER("fmi3DoStep", ST_STEP);
    status = core_do_step(INST, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = solver_time(INST);
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
    NOT_SUPPORTED("fmi3ActivateModelPartition")
