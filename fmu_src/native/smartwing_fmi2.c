/*
 * FMI 2.0 co-simulation interface of the smartwing FMUs: the state machine, every
 * argument check, logging and the FMU state.  No physics here: the model behind it
 * (smartwing_plant.c or smartwing_controller.c, one per FMU) is reached only through the
 * smw_model_* functions of smartwing_runtime.h.
 *
 * States (FMI 2.0 section 4.2.4, co-simulation without asynchronous steps):
 *     Instantiated -> Initialization Mode -> Step Complete -> Terminated
 * fmi2Reset returns to Instantiated from any of them.  A call that is not allowed in the
 * current state, or whose arguments are wrong, returns fmi2Error with a log message
 * naming the call, and changes nothing: the instance stays in its state and may be used
 * on (or restored with fmi2SetFMUstate).  Messages of errors are always logged; info
 * messages only with loggingOn.
 *
 * Values: one double per variable (Booleans as 0/1, Integers exactly), value reference = row of the
 * variable table in the model data.  Outputs are computed when they are read after a
 * change (lazily): in Initialization Mode from the parameters and inputs set there, after
 * a step from the new state, after fmi2Terminate from the final state.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "smartwing_runtime.h"

#define MAX_STEP 10.0            /* s: a larger communication step is refused (a unit slip) */
#define DATA_FILE "smartwing_data.bin"
#define STATE_MAGIC 0x534d57535441540aULL   /* "SMWSTAT\n" */

typedef enum { ST_INSTANTIATED = 0, ST_INIT, ST_RUNNING, ST_TERMINATED } smw_state;

static const char *STATE_NAME[] = {"Instantiated", "Initialization Mode", "Step Complete", "Terminated"};

typedef struct {
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    smw_alloc alloc;
    char *name;
    int logging_on;
    smw_state state;
    double start_time, time;
    size_t nv;
    double *values, *start;
    unsigned char *type, *causality, *variability;
    char *names;                 /* the variable names, NUL-separated */
    const char **name_of;        /* name of each value reference */
    smw_data data;
    smw_model *model;
    int outputs_valid;
    unsigned long long guid_hash;
} Instance;

typedef struct {
    unsigned long long magic, guid_hash;
    unsigned long long nv, ns;
    int state, outputs_valid;
    double time, start_time;
} StateHeader;

/* ------------------------------------------------------------------------------------ */
/* logging                                                                               */
/* ------------------------------------------------------------------------------------ */

static void vlog(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name, fmi2Status status,
                 const char *category, const char *fmt, va_list ap)
{
    char raw[SMW_MSG_LEN], msg[2 * SMW_MSG_LEN];
    size_t i, o = 0;
    if (!logger) return;
    vsnprintf(raw, sizeof raw, fmt, ap);
    /* the logger's message is a printf format (FMI 2.0 2.1.5): escape '%' */
    for (i = 0; raw[i] && o + 2 < sizeof msg; i++) {
        if (raw[i] == '%') msg[o++] = '%';
        msg[o++] = raw[i];
    }
    msg[o] = '\0';
    logger(env, name ? name : "", status, category, msg);
}

static void log_error(Instance *c, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(c->logger, c->env, c->name, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
}

static void log_info(Instance *c, const char *fmt, ...)
{
    va_list ap;
    if (!c->logging_on) return;
    va_start(ap, fmt);
    vlog(c->logger, c->env, c->name, fmi2OK, "logAll", fmt, ap);
    va_end(ap);
}

static fmi2Status refuse_state(Instance *c, const char *call)
{
    log_error(c, "%s is not allowed in state %s", call, STATE_NAME[c->state]);
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* instance life cycle                                                                   */
/* ------------------------------------------------------------------------------------ */

static void *default_calloc(size_t n, size_t s) { return calloc(n, s); }
static void default_free(void *p) { free(p); }

static unsigned long long fnv1a(const char *s)
{
    unsigned long long h = 1469598103934665603ULL;
    for (; *s; s++) h = (h ^ (unsigned char)*s) * 1099511628211ULL;
    return h;
}

static void free_instance(Instance *c)
{
    const smw_alloc a = c->alloc;
    if (c->model) smw_model_free(c->model, &a);
    smw_data_free(&c->data, &a);
    a.free_fn(c->values);
    a.free_fn(c->start);
    a.free_fn(c->type);
    a.free_fn(c->causality);
    a.free_fn(c->variability);
    a.free_fn(c->names);
    a.free_fn((void *)c->name_of);
    a.free_fn(c->name);
    a.free_fn(c);
}

/* The variable table from the data file (see builder/fmu_interface.py). */
static int load_table(Instance *c, char *err, size_t errlen)
{
    size_t one = 1, nv = 0, i, k;
    const double *ty, *ca, *va, *st;
    const char *names = smw_data_text(&c->data, "var_names");
    ty = smw_data_matrix(&c->data, "var_type", &nv, &one, err, errlen);
    if (!ty) return 1;
    ca = smw_data_matrix(&c->data, "var_causality", &nv, &one, err, errlen);
    va = ca ? smw_data_matrix(&c->data, "var_variability", &nv, &one, err, errlen) : NULL;
    st = va ? smw_data_matrix(&c->data, "var_start", &nv, &one, err, errlen) : NULL;
    if (!st) return 1;
    if (!names) {
        snprintf(err, errlen, "model data: no text var_names");
        return 1;
    }
    c->nv = nv;
    c->values = (double *)c->alloc.calloc_fn(nv, sizeof(double));
    c->start = (double *)c->alloc.calloc_fn(nv, sizeof(double));
    c->type = (unsigned char *)c->alloc.calloc_fn(nv, 1);
    c->causality = (unsigned char *)c->alloc.calloc_fn(nv, 1);
    c->variability = (unsigned char *)c->alloc.calloc_fn(nv, 1);
    c->names = (char *)c->alloc.calloc_fn(strlen(names) + 1, 1);
    c->name_of = (const char **)c->alloc.calloc_fn(nv, sizeof(char *));
    if (!c->values || !c->start || !c->type || !c->causality || !c->variability || !c->names || !c->name_of) {
        snprintf(err, errlen, "out of memory for %lu variables", (unsigned long)nv);
        return 1;
    }
    for (i = 0; i < nv; i++) {
        if (!(ty[i] == SMW_REAL || ty[i] == SMW_BOOLEAN || ty[i] == SMW_INTEGER) ||
            !(ca[i] == SMW_PARAMETER || ca[i] == SMW_INPUT || ca[i] == SMW_OUTPUT) ||
            !(va[i] >= SMW_FIXED && va[i] <= SMW_CONTINUOUS) || !isfinite(st[i])) {
            snprintf(err, errlen, "model data: variable %lu has an invalid type, causality, variability or start",
                     (unsigned long)i);
            return 1;
        }
        c->type[i] = (unsigned char)ty[i];
        c->causality[i] = (unsigned char)ca[i];
        c->variability[i] = (unsigned char)va[i];
        c->start[i] = st[i];
    }
    /* names: newline-separated, one per variable */
    strcpy(c->names, names);
    for (i = 0, k = 0; i < nv; i++) {
        c->name_of[i] = c->names + k;
        while (c->names[k] && c->names[k] != '\n') k++;
        if (!c->names[k] && i + 1 < nv) {
            snprintf(err, errlen, "model data: var_names has fewer than %lu names", (unsigned long)nv);
            return 1;
        }
        if (c->names[k]) c->names[k++] = '\0';
    }
    return 0;
}

static void to_start(Instance *c)
{
    memcpy(c->values, c->start, c->nv * sizeof(double));
    c->time = c->start_time = 0.0;
    c->outputs_valid = 0;
    c->state = ST_INSTANTIATED;
    smw_model_start(c->model, c->values);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *c;
    smw_alloc a;
    char err[SMW_MSG_LEN], path[4096];
    const char *guid, *kind;
    size_t len;
    Instance tmp;
    (void)visible;

    if (!functions) return NULL;                       /* nothing to log with */
    memset(&tmp, 0, sizeof tmp);
    tmp.logger = functions->logger;
    tmp.env = functions->componentEnvironment;
    tmp.name = (char *)(instanceName ? instanceName : "");
    if (!instanceName || !instanceName[0]) {
        log_error(&tmp, "fmi2Instantiate: instanceName is NULL or empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_error(&tmp, "fmi2Instantiate: this FMU supports co-simulation only (fmuType = %d requested)",
                  (int)fmuType);
        return NULL;
    }
    if (!fmuGUID) {
        log_error(&tmp, "fmi2Instantiate: fmuGUID is NULL");
        return NULL;
    }
    if (!fmuResourceLocation || smw_uri_to_path(fmuResourceLocation, path, sizeof path - sizeof DATA_FILE - 2)) {
        log_error(&tmp, "fmi2Instantiate: fmuResourceLocation '%s' is not a file URI of a folder",
                  fmuResourceLocation ? fmuResourceLocation : "(NULL)");
        return NULL;
    }
    len = strlen(path);
    if (path[len - 1] != '/' && path[len - 1] != '\\') path[len++] = '/';
    strcpy(path + len, DATA_FILE);

    a.calloc_fn = functions->allocateMemory ? functions->allocateMemory : default_calloc;
    a.free_fn = functions->freeMemory ? functions->freeMemory : default_free;
    c = (Instance *)a.calloc_fn(1, sizeof(Instance));
    if (!c) {
        log_error(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->logger = tmp.logger;
    c->env = tmp.env;
    c->alloc = a;
    c->logging_on = loggingOn ? 1 : 0;
    c->name = (char *)a.calloc_fn(strlen(instanceName) + 1, 1);
    if (!c->name) {
        a.free_fn(c);
        log_error(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(c->name, instanceName);
    if (smw_data_read(path, &a, &c->data, err, sizeof err)) {
        log_error(c, "fmi2Instantiate: %s", err);
        free_instance(c);
        return NULL;
    }
    guid = smw_data_text(&c->data, "guid");
    kind = smw_data_text(&c->data, "kind");
    if (!kind || strcmp(kind, SMW_MODEL_KIND) != 0) {
        log_error(c, "fmi2Instantiate: the resources hold a '%s' model, this binary is the %s", kind ? kind : "?",
                  SMW_MODEL_KIND);
        free_instance(c);
        return NULL;
    }
    if (!guid || strcmp(guid, fmuGUID) != 0) {
        log_error(c, "fmi2Instantiate: fmuGUID %s does not match this FMU (%s)", fmuGUID, guid ? guid : "?");
        free_instance(c);
        return NULL;
    }
    c->guid_hash = fnv1a(guid);
    if (load_table(c, err, sizeof err) || smw_model_new(&c->model, &c->data, c->nv, &a, err, sizeof err)) {
        log_error(c, "fmi2Instantiate: %s", err);
        free_instance(c);
        return NULL;
    }
    to_start(c);
    log_info(c, "fmi2Instantiate: %s model, %lu variables, resources %s", SMW_MODEL_KIND, (unsigned long)c->nv, path);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    if (comp) free_instance((Instance *)comp);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nCategories > 0 && !categories) {
        log_error(c, "fmi2SetDebugLogging: nCategories = %lu with categories = NULL", (unsigned long)nCategories);
        return fmi2Error;
    }
    for (i = 0; i < nCategories; i++) {
        if (!categories[i] || (strcmp(categories[i], "logStatusError") && strcmp(categories[i], "logAll"))) {
            log_error(c, "fmi2SetDebugLogging: unknown log category '%s' (logStatusError, logAll)",
                      categories[i] ? categories[i] : "(NULL)");
            return fmi2Error;
        }
    }
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *c = (Instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    if (!c) return fmi2Error;
    if (c->state != ST_INSTANTIATED) return refuse_state(c, "fmi2SetupExperiment");
    if (!isfinite(startTime)) {
        log_error(c, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        log_error(c, "fmi2SetupExperiment: stopTime = %g s is before startTime = %g s", stopTime, startTime);
        return fmi2Error;
    }
    c->time = c->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (c->state != ST_INSTANTIATED) return refuse_state(c, "fmi2EnterInitializationMode");
    c->state = ST_INIT;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (c->state != ST_INIT) return refuse_state(c, "fmi2ExitInitializationMode");
    smw_model_start(c->model, c->values);
    c->state = ST_RUNNING;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (c->state != ST_RUNNING && c->state != ST_INIT) return refuse_state(c, "fmi2Terminate");
    if (c->state == ST_INIT) smw_model_start(c->model, c->values);
    c->state = ST_TERMINATED;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    to_start(c);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------ */
/* values                                                                                */
/* ------------------------------------------------------------------------------------ */

static void refresh(Instance *c)
{
    if (c->outputs_valid) return;
    if (c->state == ST_INIT) {
        smw_model_start(c->model, c->values);
        smw_model_outputs(c->model, c->values, SMW_PHASE_INIT);
    } else {
        smw_model_outputs(c->model, c->values, SMW_PHASE_RUNNING);
    }
    c->outputs_valid = 1;
}

static const char *type_name(int t) { return t == SMW_BOOLEAN ? "Boolean" : t == SMW_INTEGER ? "Integer" : "Real"; }

/* Checks shared by every get: state, arrays, references and their type. */
static int check_get(Instance *c, const char *call, const fmi2ValueReference vr[], size_t nvr, const void *value,
                     int type)
{
    size_t i;
    if (c->state == ST_INSTANTIATED) {
        refuse_state(c, call);
        return 1;
    }
    if (nvr == 0) return 0;
    if (!vr || !value) {
        log_error(c, "%s: nvr = %lu with vr or value = NULL", call, (unsigned long)nvr);
        return 1;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= c->nv || c->type[vr[i]] != type) {
            log_error(c, "%s: value reference %u is not a %s variable of this FMU (0..%lu)", call, vr[i],
                      type_name(type), (unsigned long)c->nv - 1);
            return 1;
        }
    }
    return 0;
}

/* May the variable be set now (FMI 2.0 Table 2, co-simulation)? */
static const char *why_not_settable(const Instance *c, size_t i)
{
    const int caus = c->causality[i], var = c->variability[i];
    if (caus == SMW_OUTPUT) return "it is an output";
    switch (c->state) {
    case ST_INSTANTIATED:
    case ST_INIT: return NULL;
    case ST_RUNNING:
        if (caus == SMW_INPUT || var == SMW_TUNABLE) return NULL;
        return "it is a fixed parameter (set it before fmi2ExitInitializationMode)";
    default: return "the instance is terminated";
    }
}

static int check_set(Instance *c, const char *call, const fmi2ValueReference vr[], size_t nvr, const void *value,
                     int type)
{
    size_t i;
    if (nvr == 0) return 0;
    if (c->state == ST_TERMINATED) {
        refuse_state(c, call);
        return 1;
    }
    if (!vr || !value) {
        log_error(c, "%s: nvr = %lu with vr or value = NULL", call, (unsigned long)nvr);
        return 1;
    }
    for (i = 0; i < nvr; i++) {
        const char *why;
        if (vr[i] >= c->nv || c->type[vr[i]] != type) {
            log_error(c, "%s: value reference %u is not a %s variable of this FMU (0..%lu); nothing was set", call,
                      vr[i], type_name(type), (unsigned long)c->nv - 1);
            return 1;
        }
        why = why_not_settable(c, vr[i]);
        if (why) {
            log_error(c, "%s: %s cannot be set in state %s: %s; nothing was set", call, c->name_of[vr[i]],
                      STATE_NAME[c->state], why);
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_get(c, "fmi2GetReal", vr, nvr, value, SMW_REAL)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    refresh(c);
    for (i = 0; i < nvr; i++) value[i] = c->values[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_set(c, "fmi2SetReal", vr, nvr, value, SMW_REAL)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (!isfinite(value[i])) {
            log_error(c, "fmi2SetReal at t = %.17g s: non-finite value %g for %s; nothing was set", c->time, value[i],
                      c->name_of[vr[i]]);
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; i++) c->values[vr[i]] = value[i];
    if (nvr) c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_get(c, "fmi2GetBoolean", vr, nvr, value, SMW_BOOLEAN)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    refresh(c);
    for (i = 0; i < nvr; i++) value[i] = c->values[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_set(c, "fmi2SetBoolean", vr, nvr, value, SMW_BOOLEAN)) return fmi2Error;
    for (i = 0; i < nvr; i++) c->values[vr[i]] = value[i] ? 1.0 : 0.0;
    if (nvr) c->outputs_valid = 0;
    return fmi2OK;
}

static fmi2Status no_such_type(Instance *c, const char *call, size_t nvr, const fmi2ValueReference vr[])
{
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_error(c, "%s: this FMU has no variables of that type (value reference %u)", call, vr ? vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_get(c, "fmi2GetInteger", vr, nvr, value, SMW_INTEGER)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    refresh(c);
    for (i = 0; i < nvr; i++) value[i] = (fmi2Integer)c->values[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (check_set(c, "fmi2SetInteger", vr, nvr, value, SMW_INTEGER)) return fmi2Error;
    for (i = 0; i < nvr; i++) c->values[vr[i]] = (double)value[i];
    if (nvr) c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)value;
    return no_such_type((Instance *)c, "fmi2GetString", nvr, vr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)value;
    return no_such_type((Instance *)c, "fmi2SetString", nvr, vr);
}

/* ------------------------------------------------------------------------------------ */
/* stepping                                                                              */
/* ------------------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *c = (Instance *)comp;
    char err[SMW_MSG_LEN];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (c->state != ST_RUNNING) return refuse_state(c, "fmi2DoStep");
    if (!(isfinite(h) && h > 0.0 && h <= MAX_STEP)) {
        log_error(c, "fmi2DoStep at t = %.17g s: communicationStepSize = %g s; a finite step in (0, %g] s is required",
                  t, h, MAX_STEP);
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - c->time) > 1e-9 * (fabs(c->time) > 1.0 ? fabs(c->time) : 1.0)) {
        log_error(c, "fmi2DoStep: currentCommunicationPoint = %.17g s, but this instance is at t = %.17g s", t,
                  c->time);
        return fmi2Error;
    }
    err[0] = '\0';
    if (smw_model_step(c->model, c->values, t, h, err, sizeof err)) {
        log_error(c, "fmi2DoStep at t = %.17g s, h = %g s: %s; the state is unchanged", t, h, err);
        return fmi2Error;
    }
    c->time = t + h;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    log_error(c, "fmi2CancelStep: steps are never asynchronous here (canRunAsynchronuously = false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)order;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_error(c, "fmi2SetRealInputDerivatives: inputs are held over the step (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)order;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_error(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    Instance *c = (Instance *)comp;
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!c) return fmi2Error;
    log_error(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (s == fmi2DoStepStatus && value) {
        *value = fmi2OK;                          /* the last step has always completed */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value) {
        *value = c->time;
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
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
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
/* FMU state: header + values + the model's hidden state, one contiguous block           */
/* ------------------------------------------------------------------------------------ */

static size_t state_bytes(const Instance *c)
{
    return sizeof(StateHeader) + (c->nv + smw_model_state_size(c->model)) * sizeof(double);
}

static void state_write(const Instance *c, unsigned char *blob)
{
    StateHeader h;
    const size_t ns = smw_model_state_size(c->model);
    memset(&h, 0, sizeof h);
    h.magic = STATE_MAGIC;
    h.guid_hash = c->guid_hash;
    h.nv = c->nv;
    h.ns = ns;
    h.state = (int)c->state;
    h.outputs_valid = c->outputs_valid;
    h.time = c->time;
    h.start_time = c->start_time;
    memcpy(blob, &h, sizeof h);
    memcpy(blob + sizeof h, c->values, c->nv * sizeof(double));
    if (ns) memcpy(blob + sizeof h + c->nv * sizeof(double), smw_model_state((smw_model *)c->model), ns * sizeof(double));
}

static int state_check(Instance *c, const char *call, const unsigned char *blob, size_t size)
{
    StateHeader h;
    if (!blob || size != state_bytes(c)) {
        log_error(c, "%s: the FMU state is NULL or has %lu bytes (%lu expected)", call, (unsigned long)size,
                  (unsigned long)state_bytes(c));
        return 1;
    }
    memcpy(&h, blob, sizeof h);
    if (h.magic != STATE_MAGIC || h.guid_hash != c->guid_hash || h.nv != c->nv ||
        h.ns != smw_model_state_size(c->model) || h.state < ST_INSTANTIATED || h.state > ST_TERMINATED) {
        log_error(c, "%s: the FMU state was not saved by an instance of this FMU", call);
        return 1;
    }
    return 0;
}

static void state_read(Instance *c, const unsigned char *blob)
{
    StateHeader h;
    const size_t ns = smw_model_state_size(c->model);
    memcpy(&h, blob, sizeof h);
    memcpy(c->values, blob + sizeof h, c->nv * sizeof(double));
    if (ns) memcpy(smw_model_state(c->model), blob + sizeof h + c->nv * sizeof(double), ns * sizeof(double));
    c->state = (smw_state)h.state;
    c->outputs_valid = h.outputs_valid;
    c->time = h.time;
    c->start_time = h.start_time;
}

/* An FMUstate is a block of state_bytes(c) bytes, preceded by its size.  The block in
 * *FMUstate is reused (FMI 2.0: a non-NULL *FMUstate is overwritten) or allocated. */
static size_t *state_block(Instance *c, const char *call, fmi2FMUstate *FMUstate)
{
    size_t *block;
    if (!FMUstate) {
        log_error(c, "%s: FMUstate is NULL", call);
        return NULL;
    }
    block = (size_t *)*FMUstate;
    if (block && block[0] != state_bytes(c)) {
        log_error(c, "%s: *FMUstate is not a state of this FMU", call);
        return NULL;
    }
    if (!block) {
        block = (size_t *)c->alloc.calloc_fn(1, sizeof(size_t) + state_bytes(c));
        if (!block) {
            log_error(c, "%s: out of memory", call);
            return NULL;
        }
        block[0] = state_bytes(c);
    }
    return block;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    size_t *block;
    if (!c) return fmi2Error;
    if (!(block = state_block(c, "fmi2GetFMUstate", FMUstate))) return fmi2Error;
    state_write(c, (unsigned char *)(block + 1));
    *FMUstate = block;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Instance *c = (Instance *)comp;
    const size_t *block = (const size_t *)FMUstate;
    if (!c) return fmi2Error;
    if (!block) {
        log_error(c, "fmi2SetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    if (state_check(c, "fmi2SetFMUstate", (const unsigned char *)(block + 1), block[0])) return fmi2Error;
    state_read(c, (const unsigned char *)(block + 1));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (!FMUstate) {
        log_error(c, "fmi2FreeFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    if (*FMUstate) c->alloc.free_fn(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (!FMUstate || !size) {
        log_error(c, "fmi2SerializedFMUstateSize: FMUstate or size is NULL");
        return fmi2Error;
    }
    *size = ((const size_t *)FMUstate)[0];
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Instance *c = (Instance *)comp;
    const size_t *block = (const size_t *)FMUstate;
    if (!c) return fmi2Error;
    if (!block || !serializedState || size != block[0]) {
        log_error(c, "fmi2SerializeFMUstate: FMUstate or serializedState is NULL, or size %lu is not %lu",
                  (unsigned long)size, block ? (unsigned long)block[0] : 0UL);
        return fmi2Error;
    }
    memcpy(serializedState, block + 1, size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    size_t *block;
    if (!c) return fmi2Error;
    if (state_check(c, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size)) return fmi2Error;
    if (!(block = state_block(c, "fmi2DeSerializeFMUstate", FMUstate))) return fmi2Error;
    memcpy(block + 1, serializedState, size);
    *FMUstate = block;
    return fmi2OK;
}
