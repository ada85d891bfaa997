/*
 * FMI 3.0 co-simulation interface of the smartwing FMUs: a thin layer over the shared
 * instance (smartwing_instance.c), which holds the state machine, every argument check,
 * logging, lazy outputs and the FMU state.  Here: the fmi3 types and status codes, the
 * array variables (a value reference covers the span of its array; nValues must be the
 * sum), and every other function of the FMI 3.0 API, which refuses with a message that
 * says why (no event mode, no clocks, no structural parameters, no derivatives, no model
 * exchange or scheduled execution).
 *
 * States (FMI 3.0 section 4.2, co-simulation with hasEventMode = false):
 *     Instantiated -> Initialization Mode -> Step Mode -> Terminated
 * fmi3EnterInitializationMode also takes the experiment's start and stop time;
 * fmi3Terminate is allowed in Step Mode only; fmi3Reset returns to Instantiated from any
 * state.  A refused call returns fmi3Error and changes nothing.
 * Types: Float64 (Real), Boolean, Int32 (Integer); every other type has no variable.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "smartwing_instance.h"

static const char *const STATE_NAME[] = {"Instantiated", "Initialization Mode", "Step Mode", "Terminated"};

#define C ((smw_instance *)instance)
#define STATUS(x) ((x) ? fmi3Error : fmi3OK)

static void emit(const smw_instance *c, int is_error, const char *category, const char *message)
{
    ((fmi3LogMessageCallback)c->logger)((fmi3InstanceEnvironment)c->env, is_error == 1 ? fmi3Error : is_error == 2 ? fmi3Warning : fmi3OK, category,
                                        message);
}

static void *default_calloc(size_t n, size_t s) { return calloc(n, s); }
static void default_free(void *p) { free(p); }

static fmi3Status refuse(fmi3Instance instance, const char *call, const char *why)
{
    if (!instance) return fmi3Error;
    smw_log_error(C, "%s: %s", call, why);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return instance ? STATUS(smw_set_debug_logging(C, "fmi3SetDebugLogging", loggingOn, nCategories, categories))
                    : fmi3Error;
}

static void base_args(smw_instance_args *args, const char *call, fmi3String instanceName,
                      fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, fmi3Boolean loggingOn)
{
    memset(args, 0, sizeof *args);
    args->call = call;
    args->instance_name = instanceName;
    args->emit = emit;
    args->logger = (smw_fnptr)logMessage;
    args->env = env;
    args->state_name = STATE_NAME;
    args->logging_on = loggingOn;
    args->arrays = 1;
    args->alloc.calloc_fn = default_calloc;          /* FMI 3.0 has no memory callbacks */
    args->alloc.free_fn = default_free;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    smw_instance_args args;
    (void)visible;
    (void)earlyReturnAllowed;                        /* a step never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    base_args(&args, "fmi3InstantiateCoSimulation", instanceName, instanceEnvironment, logMessage, loggingOn);
    if (eventModeUsed) {
        smw_log_error_args(&args, "fmi3InstantiateCoSimulation: eventModeUsed = true, but this FMU has no event "
                                  "mode (hasEventMode = false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        smw_log_error_args(&args, "fmi3InstantiateCoSimulation: %lu intermediate variables required, but this FMU "
                                  "provides no intermediate update", (unsigned long)nRequiredIntermediateVariables);
        return NULL;
    }
    args.token = instantiationToken;
    args.resource_dir = resourcePath;
    return smw_instance_new(&args);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    smw_instance_args args;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    base_args(&args, "fmi3InstantiateModelExchange", instanceName, instanceEnvironment, logMessage, loggingOn);
    smw_log_error_args(&args, "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    smw_instance_args args;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    base_args(&args, "fmi3InstantiateScheduledExecution", instanceName, instanceEnvironment, logMessage, loggingOn);
    smw_log_error_args(&args, "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { smw_instance_free(C); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    const char *call = "fmi3EnterInitializationMode";
    (void)toleranceDefined;
    (void)tolerance;
    if (!instance) return fmi3Error;
    if (smw_setup_experiment(C, call, startTime, stopTimeDefined, stopTime)) return fmi3Error;
    return STATUS(smw_enter_init(C, call));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return instance ? STATUS(smw_exit_init(C, "fmi3ExitInitializationMode")) : fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    return instance ? STATUS(smw_terminate(C, "fmi3Terminate", 0)) : fmi3Error;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (!instance) return fmi3Error;
    smw_reset(C);
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------ */
/* values                                                                                */
/* ------------------------------------------------------------------------------------ */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    return instance ? STATUS(smw_get_real(C, "fmi3GetFloat64", vr, nvr, values, nValues)) : fmi3Error;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    return instance ? STATUS(smw_set_real(C, "fmi3SetFloat64", vr, nvr, values, nValues)) : fmi3Error;
}

/* Booleans and Int32: the checks of the instance, the copy over each array's span. */
#define GET_TYPED(call, type, convert)                                                                  \
    size_t i, k, o = 0;                                                                                 \
    if (!instance) return fmi3Error;                                                                    \
    if (smw_check_get(C, call, vr, nvr, values, nValues, type)) return fmi3Error;                       \
    if (nvr) smw_refresh(C);                                                                            \
    for (i = 0; i < nvr; i++)                                                                           \
        for (k = 0; k < C->span[vr[i]]; k++, o++) values[o] = convert(C->values[vr[i] + k]);           \
    return fmi3OK;

#define SET_TYPED(call, type, convert)                                                                  \
    size_t i, k, o = 0;                                                                                 \
    if (!instance) return fmi3Error;                                                                    \
    if (smw_check_set(C, call, vr, nvr, values, nValues, type)) return fmi3Error;                       \
    for (i = 0; i < nvr; i++)                                                                           \
        for (k = 0; k < C->span[vr[i]]; k++, o++) C->values[vr[i] + k] = convert(values[o]);           \
    if (nvr) C->outputs_valid = 0;                                                                      \
    return fmi3OK;

#define TO_BOOL(x) ((x) != 0.0)
#define FROM_BOOL(x) ((x) ? 1.0 : 0.0)
#define TO_INT32(x) ((fmi3Int32)(x))
#define FROM_INT32(x) ((double)(x))

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues)
{
    GET_TYPED("fmi3GetBoolean", SMW_BOOLEAN, TO_BOOL)
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    SET_TYPED("fmi3SetBoolean", SMW_BOOLEAN, FROM_BOOL)
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues)
{
    GET_TYPED("fmi3GetInt32", SMW_INTEGER, TO_INT32)
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues)
{
    SET_TYPED("fmi3SetInt32", SMW_INTEGER, FROM_INT32)
}

/* The types these FMUs have no variable of: any reference is an error, none is OK. */
#define NO_SUCH_TYPE(Type, CType, Const)                                                                \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             CType values[], size_t nValues)                                            \
    {                                                                                                   \
        (void)values;                                                                                   \
        (void)nValues;                                                                                  \
        return instance ? STATUS(smw_no_such_type(C, "fmi3Get" #Type, nvr, vr)) : fmi3Error;            \
    }                                                                                                   \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             Const CType values[], size_t nValues)                                      \
    {                                                                                                   \
        (void)values;                                                                                   \
        (void)nValues;                                                                                  \
        return instance ? STATUS(smw_no_such_type(C, "fmi3Set" #Type, nvr, vr)) : fmi3Error;            \
    }

NO_SUCH_TYPE(Float32, fmi3Float32, const)
NO_SUCH_TYPE(Int8, fmi3Int8, const)
NO_SUCH_TYPE(UInt8, fmi3UInt8, const)
NO_SUCH_TYPE(Int16, fmi3Int16, const)
NO_SUCH_TYPE(UInt16, fmi3UInt16, const)
NO_SUCH_TYPE(UInt32, fmi3UInt32, const)
NO_SUCH_TYPE(Int64, fmi3Int64, const)
NO_SUCH_TYPE(UInt64, fmi3UInt64, const)
NO_SUCH_TYPE(String, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return instance ? STATUS(smw_no_such_type(C, "fmi3GetBinary", nvr, vr)) : fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return instance ? STATUS(smw_no_such_type(C, "fmi3SetBinary", nvr, vr)) : fmi3Error;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    (void)values;
    return instance ? STATUS(smw_no_such_type(C, "fmi3GetClock", nvr, vr)) : fmi3Error;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    (void)values;
    return instance ? STATUS(smw_no_such_type(C, "fmi3SetClock", nvr, vr)) : fmi3Error;
}

/* ------------------------------------------------------------------------------------ */
/* stepping                                                                              */
/* ------------------------------------------------------------------------------------ */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!instance) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        smw_log_error(C, "fmi3DoStep: eventHandlingNeeded, terminateSimulation, earlyReturn and lastSuccessfulTime "
                         "must not be NULL");
        return fmi3Error;
    }
    if (smw_do_step(C, "fmi3DoStep", currentCommunicationPoint, communicationStepSize)) return fmi3Error;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;                /* the FMU never asks to end the simulation */
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = C->time;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterStepMode", "Step Mode follows fmi3ExitInitializationMode directly "
                                                 "(hasEventMode = false)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr;
    (void)orders;
    (void)values;
    (void)nValues;
    if (!instance) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return refuse(instance, "fmi3GetOutputDerivatives", "not provided (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterEventMode", "this FMU has no event mode (hasEventMode = false)");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return refuse(instance, "fmi3EvaluateDiscreteStates", "not provided (providesEvaluateDiscreteStates = false)");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return refuse(instance, "fmi3UpdateDiscreteStates", "this FMU has no event mode (hasEventMode = false)");
}

/* ------------------------------------------------------------------------------------ */
/* FMU state                                                                             */
/* ------------------------------------------------------------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return instance ? STATUS(smw_get_state(C, "fmi3GetFMUState", FMUState)) : fmi3Error;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return instance ? STATUS(smw_set_state(C, "fmi3SetFMUState", FMUState)) : fmi3Error;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return instance ? STATUS(smw_free_state(C, "fmi3FreeFMUState", FMUState)) : fmi3Error;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return instance ? STATUS(smw_state_size(C, "fmi3SerializedFMUStateSize", FMUState, size)) : fmi3Error;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    return instance ? STATUS(smw_serialize(C, "fmi3SerializeFMUState", FMUState, serializedState, size)) : fmi3Error;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    return instance ? STATUS(smw_deserialize(C, "fmi3DeserializeFMUState", serializedState, size, FMUState))
                    : fmi3Error;
}

/* ------------------------------------------------------------------------------------ */
/* what these FMUs do not provide                                                        */
/* ------------------------------------------------------------------------------------ */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    return refuse(instance, "fmi3GetNumberOfVariableDependencies",
                  "not provided (providesPerElementDependencies = false; see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return refuse(instance, "fmi3GetVariableDependencies",
                  "not provided (providesPerElementDependencies = false; see ModelStructure)");
}

#define NO_DERIVATIVE(Name, what)                                                                       \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, \
                             const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],  \
                             size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)              \
    {                                                                                                   \
        (void)unknowns;                                                                                 \
        (void)nUnknowns;                                                                                \
        (void)knowns;                                                                                   \
        (void)nKnowns;                                                                                  \
        (void)seed;                                                                                     \
        (void)nSeed;                                                                                    \
        (void)sensitivity;                                                                              \
        (void)nSensitivity;                                                                             \
        return refuse(instance, "fmi3Get" #Name, "not provided (" what " = false)");                  \
    }

NO_DERIVATIVE(DirectionalDerivative, "providesDirectionalDerivatives")
NO_DERIVATIVE(AdjointDerivative, "providesAdjointDerivatives")

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr;
    (void)nvr;
    (void)intervals;
    (void)qualifiers;
    return refuse(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return refuse(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{
    (void)vr;
    (void)nvr;
    (void)shifts;
    return refuse(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return refuse(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{
    (void)vr;
    (void)nvr;
    (void)intervals;
    return refuse(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return refuse(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{
    (void)vr;
    (void)nvr;
    (void)shifts;
    return refuse(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return refuse(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    return refuse(instance, "fmi3ActivateModelPartition", "this FMU supports co-simulation only");
}

/* Model Exchange: these FMUs are co-simulation only (fmi3InstantiateModelExchange returns NULL). */
#define ME_ONLY "a Model Exchange function; this FMU supports co-simulation only"

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterContinuousTimeMode", ME_ONLY);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return refuse(instance, "fmi3CompletedIntegratorStep", ME_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return refuse(instance, "fmi3SetTime", ME_ONLY);
}

#define ME_ARRAY(Name, CType)                                                                           \
    fmi3Status fmi3##Name(fmi3Instance instance, CType values[], size_t n)                             \
    {                                                                                                   \
        (void)values;                                                                                   \
        (void)n;                                                                                        \
        return refuse(instance, "fmi3" #Name, ME_ONLY);                                                 \
    }

ME_ARRAY(SetContinuousStates, const fmi3Float64)
ME_ARRAY(GetContinuousStateDerivatives, fmi3Float64)
ME_ARRAY(GetEventIndicators, fmi3Float64)
ME_ARRAY(GetContinuousStates, fmi3Float64)
ME_ARRAY(GetNominalsOfContinuousStates, fmi3Float64)

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return refuse(instance, "fmi3GetNumberOfEventIndicators", ME_ONLY);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return refuse(instance, "fmi3GetNumberOfContinuousStates", ME_ONLY);
}
