/*
 * FMI 2.0 co-simulation interface of the smartwing FMUs: a thin layer over the shared
 * instance (smartwing_instance.c), which holds the state machine, every argument check,
 * logging, lazy outputs and the FMU state.  Here: the fmi2 types and status codes, the
 * resource URI, the logger (whose message is a printf format: '%' is escaped), and the
 * calls FMI 2.0 has and the instance does not need (SetupExperiment, the status
 * inquiries, the input and output derivatives that these FMUs do not provide).
 *
 * States: Instantiated -> Initialization Mode -> Step Complete -> Terminated; fmi2Reset
 * returns to Instantiated from any of them; fmi2Terminate is allowed in Initialization
 * Mode.  A refused call returns fmi2Error with a message naming it and changes nothing.
 * Values: value reference = row of the variable table (every variable a scalar).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "smartwing_instance.h"

static const char *const STATE_NAME[] = {"Instantiated", "Initialization Mode", "Step Complete", "Terminated"};

#define C ((smw_instance *)comp)
#define STATUS(x) ((x) ? fmi2Error : fmi2OK)

static void emit(const smw_instance *c, int is_error, const char *category, const char *message)
{
    char msg[2 * SMW_MSG_LEN];
    size_t i, o = 0;
    /* the logger's message is a printf format (FMI 2.0 2.1.5): escape '%' */
    for (i = 0; message[i] && o + 2 < sizeof msg; i++) {
        if (message[i] == '%') msg[o++] = '%';
        msg[o++] = message[i];
    }
    msg[o] = '\0';
    ((fmi2CallbackLogger)c->logger)((fmi2ComponentEnvironment)c->env, c->name, is_error == 1 ? fmi2Error : is_error == 2 ? fmi2Warning : fmi2OK,
                                    category, msg);
}

static void *default_calloc(size_t n, size_t s) { return calloc(n, s); }
static void default_free(void *p) { free(p); }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    smw_instance_args args;
    char path[4096] = "";
    (void)visible;
    if (!functions) return NULL;                       /* nothing to log with */
    memset(&args, 0, sizeof args);
    args.call = "fmi2Instantiate";
    args.instance_name = instanceName;
    args.token = fmuGUID;
    args.emit = emit;
    args.logger = (smw_fnptr)functions->logger;
    args.env = functions->componentEnvironment;
    args.state_name = STATE_NAME;
    args.logging_on = loggingOn;
    args.alloc.calloc_fn = functions->allocateMemory ? functions->allocateMemory : default_calloc;
    args.alloc.free_fn = functions->freeMemory ? functions->freeMemory : default_free;
    if (instanceName && instanceName[0] && fmuType != fmi2CoSimulation) {
        smw_log_error_args(&args, "fmi2Instantiate: this FMU supports co-simulation only (fmuType = %d requested)",
                           (int)fmuType);
        return NULL;
    }
    if (instanceName && instanceName[0] && fmuGUID &&
        (!fmuResourceLocation || smw_uri_to_path(fmuResourceLocation, path, sizeof path - 32))) {
        smw_log_error_args(&args, "fmi2Instantiate: fmuResourceLocation '%s' is not a file URI of a folder",
                           fmuResourceLocation ? fmuResourceLocation : "(NULL)");
        return NULL;
    }
    args.resource_dir = path;
    return smw_instance_new(&args);
}

void fmi2FreeInstance(fmi2Component comp) { smw_instance_free(C); }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    if (!comp) return fmi2Error;
    return STATUS(smw_set_debug_logging(C, "fmi2SetDebugLogging", loggingOn, nCategories, categories));
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    if (!comp) return fmi2Error;
    return STATUS(smw_setup_experiment(C, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    return comp ? STATUS(smw_enter_init(C, "fmi2EnterInitializationMode")) : fmi2Error;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    return comp ? STATUS(smw_exit_init(C, "fmi2ExitInitializationMode")) : fmi2Error;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    return comp ? STATUS(smw_terminate(C, "fmi2Terminate", 1)) : fmi2Error;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    if (!comp) return fmi2Error;
    smw_reset(C);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------ */
/* values                                                                                */
/* ------------------------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return comp ? STATUS(smw_get_real(C, "fmi2GetReal", vr, nvr, value, nvr)) : fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return comp ? STATUS(smw_set_real(C, "fmi2SetReal", vr, nvr, value, nvr)) : fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    size_t i;
    if (!comp) return fmi2Error;
    if (smw_check_get(C, "fmi2GetBoolean", vr, nvr, value, nvr, SMW_BOOLEAN)) return fmi2Error;
    if (nvr) smw_refresh(C);
    for (i = 0; i < nvr; i++) value[i] = C->values[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    size_t i;
    if (!comp) return fmi2Error;
    if (smw_check_set(C, "fmi2SetBoolean", vr, nvr, value, nvr, SMW_BOOLEAN)) return fmi2Error;
    for (i = 0; i < nvr; i++) C->values[vr[i]] = value[i] ? 1.0 : 0.0;
    if (nvr) C->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    size_t i;
    if (!comp) return fmi2Error;
    if (smw_check_get(C, "fmi2GetInteger", vr, nvr, value, nvr, SMW_INTEGER)) return fmi2Error;
    if (nvr) smw_refresh(C);
    for (i = 0; i < nvr; i++) value[i] = (fmi2Integer)C->values[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    size_t i;
    if (!comp) return fmi2Error;
    if (smw_check_set(C, "fmi2SetInteger", vr, nvr, value, nvr, SMW_INTEGER)) return fmi2Error;
    for (i = 0; i < nvr; i++) C->values[vr[i]] = (double)value[i];
    if (nvr) C->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)value;
    return comp ? STATUS(smw_no_such_type(C, "fmi2GetString", nvr, vr)) : fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)value;
    return comp ? STATUS(smw_no_such_type(C, "fmi2SetString", nvr, vr)) : fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* stepping                                                                              */
/* ------------------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    return comp ? STATUS(smw_do_step(C, "fmi2DoStep", t, h)) : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    if (!comp) return fmi2Error;
    smw_log_error(C, "fmi2CancelStep: steps are never asynchronous here (canRunAsynchronuously = false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    if (!comp) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    smw_log_error(C, "fmi2SetRealInputDerivatives: inputs are held over the step (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    if (!comp) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    smw_log_error(C, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!comp) return fmi2Error;
    smw_log_error(C, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    if (!comp) return fmi2Error;
    if (s == fmi2DoStepStatus && value) {
        *value = fmi2OK;                          /* the last step has always completed */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    if (!comp) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value) {
        *value = C->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return comp ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (!comp) return fmi2Error;
    if (s == fmi2Terminated && value) {
        *value = fmi2False;                       /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return comp ? fmi2Discard : fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* FMU state                                                                             */
/* ------------------------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    return comp ? STATUS(smw_get_state(C, "fmi2GetFMUstate", FMUstate)) : fmi2Error;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    return comp ? STATUS(smw_set_state(C, "fmi2SetFMUstate", FMUstate)) : fmi2Error;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    return comp ? STATUS(smw_free_state(C, "fmi2FreeFMUstate", FMUstate)) : fmi2Error;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    return comp ? STATUS(smw_state_size(C, "fmi2SerializedFMUstateSize", FMUstate, size)) : fmi2Error;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    return comp ? STATUS(smw_serialize(C, "fmi2SerializeFMUstate", FMUstate, (unsigned char *)serializedState, size))
                : fmi2Error;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    return comp ? STATUS(smw_deserialize(C, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size,
                                         FMUstate))
                : fmi2Error;
}
