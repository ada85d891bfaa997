/*
 * The FMI-version-independent instance (smartwing_instance.h): state machine, argument
 * checks, logging, lazy outputs, stepping, FMU state.  No physics here: the model behind
 * it (smartwing_plant.c or smartwing_controller.c, one per FMU) is reached only through
 * the smw_model_* functions of smartwing_runtime.h.  No FMI types either: the layers
 * (smartwing_fmi2.c, smartwing_fmi3.c) convert.
 *
 * A call that is not allowed in the current state, or whose arguments are wrong, logs an
 * error naming the call and returns nonzero, and changes nothing: the instance stays in
 * its state and may be used on (or restored from an FMU state).
 *
 * Outputs are computed when they are read after a change (lazily): in Initialization
 * Mode from the parameters and inputs set there, after a step from the new state, after
 * Terminate from the final state.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "smartwing_instance.h"

#define MAX_STEP 10.0            /* s: a larger communication step is refused (a unit slip) */
#define DATA_FILE "smartwing_data.bin"
#define STATE_MAGIC 0x534d57535441540aULL   /* "SMWSTAT\n" */

typedef struct {
    unsigned long long magic, guid_hash;
    unsigned long long nv, ns;
    int state, outputs_valid;
    double time, start_time;
} StateHeader;

/* ------------------------------------------------------------------------------------ */
/* logging                                                                               */
/* ------------------------------------------------------------------------------------ */

static void vlog(const smw_instance *c, int is_error, const char *fmt, va_list ap)
{
    char msg[SMW_MSG_LEN];
    if (!c->emit || !c->logger) return;
    vsnprintf(msg, sizeof msg, fmt, ap);
    c->emit(c, is_error, is_error == 1 ? "logStatusError" : is_error == 2 ? "logStatusWarning" : "logAll", msg);
}

void smw_log_error(const smw_instance *c, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(c, 1, fmt, ap);
    va_end(ap);
}

void smw_log_warning(const smw_instance *c, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(c, 2, fmt, ap);
    va_end(ap);
}

void smw_log_info(const smw_instance *c, const char *fmt, ...)
{
    va_list ap;
    if (!c->logging_on) return;
    va_start(ap, fmt);
    vlog(c, 0, fmt, ap);
    va_end(ap);
}

/* an instance shell carrying the layer's logger */
static void shell_of(const smw_instance_args *args, smw_instance *shell)
{
    memset(shell, 0, sizeof *shell);
    shell->emit = args->emit;
    shell->logger = args->logger;
    shell->env = args->env;
    shell->name = (char *)(args->instance_name ? args->instance_name : "");
}

void smw_log_error_args(const smw_instance_args *args, const char *fmt, ...)
{
    smw_instance shell;
    va_list ap;
    shell_of(args, &shell);
    va_start(ap, fmt);
    vlog(&shell, 1, fmt, ap);
    va_end(ap);
}

int smw_refuse_state(const smw_instance *c, const char *call)
{
    smw_log_error(c, "%s is not allowed in state %s", call, c->state_name[c->state]);
    return 1;
}

/* ------------------------------------------------------------------------------------ */
/* instance life cycle                                                                   */
/* ------------------------------------------------------------------------------------ */

static unsigned long long fnv1a(const char *s)
{
    unsigned long long h = 1469598103934665603ULL;
    for (; *s; s++) h = (h ^ (unsigned char)*s) * 1099511628211ULL;
    return h;
}

void smw_instance_free(smw_instance *c)
{
    smw_alloc a;
    if (!c) return;
    a = c->alloc;
    if (c->model) smw_model_free(c->model, &a);
    smw_data_free(&c->data, &a);
    a.free_fn(c->values);
    a.free_fn(c->start);
    a.free_fn(c->type);
    a.free_fn(c->causality);
    a.free_fn(c->variability);
    a.free_fn(c->span);
    a.free_fn(c->names);
    a.free_fn((void *)c->name_of);
    a.free_fn(c->name);
    a.free_fn(c);
}

/* The variable table from the data file (see builder/fmi/interface.py). */
static int load_table(smw_instance *c, int arrays, char *err, size_t errlen)
{
    size_t one = 1, nv = 0, i, k;
    const double *ty, *ca, *va, *st, *sp = NULL;
    const char *names = smw_data_text(&c->data, "var_names");
    ty = smw_data_matrix(&c->data, "var_type", &nv, &one, err, errlen);
    if (!ty) return 1;
    ca = smw_data_matrix(&c->data, "var_causality", &nv, &one, err, errlen);
    va = ca ? smw_data_matrix(&c->data, "var_variability", &nv, &one, err, errlen) : NULL;
    st = va ? smw_data_matrix(&c->data, "var_start", &nv, &one, err, errlen) : NULL;
    if (!st) return 1;
    if (arrays && !(sp = smw_data_matrix(&c->data, "var_span", &nv, &one, err, errlen))) return 1;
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
    c->span = (size_t *)c->alloc.calloc_fn(nv, sizeof(size_t));
    c->names = (char *)c->alloc.calloc_fn(strlen(names) + 1, 1);
    c->name_of = (const char **)c->alloc.calloc_fn(nv, sizeof(char *));
    if (!c->values || !c->start || !c->type || !c->causality || !c->variability || !c->span || !c->names ||
        !c->name_of) {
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
        c->span[i] = 1;
    }
    if (sp) {
        /* an array: span rows from its first, all of the first's type, causality, variability */
        for (i = 0; i < nv;) {
            if (!(sp[i] >= 1.0 && sp[i] <= (double)(nv - i) && sp[i] == floor(sp[i]))) {
                snprintf(err, errlen, "model data: var_span of variable %lu is invalid", (unsigned long)i);
                return 1;
            }
            c->span[i] = (size_t)sp[i];
            for (k = i + 1; k < i + c->span[i]; k++) {
                if (sp[k] != 0.0 || c->type[k] != c->type[i] || c->causality[k] != c->causality[i] ||
                    c->variability[k] != c->variability[i]) {
                    snprintf(err, errlen, "model data: var_span: row %lu does not continue the array at %lu",
                             (unsigned long)k, (unsigned long)i);
                    return 1;
                }
                c->span[k] = 0;
            }
            i += c->span[i];
        }
    }
    /* names: newline-separated, one per scalar */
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

static void to_start(smw_instance *c)
{
    memcpy(c->values, c->start, c->nv * sizeof(double));
    c->time = c->start_time = 0.0;
    c->outputs_valid = 0;
    c->state = SMW_ST_INSTANTIATED;
    smw_model_start(c->model, c->values);
}

smw_instance *smw_instance_new(const smw_instance_args *args)
{
    smw_instance *c;
    const smw_alloc a = args->alloc;
    char err[SMW_MSG_LEN], path[4096];
    const char *guid, *kind, *call = args->call;
    size_t len;

    if (!args->instance_name || !args->instance_name[0]) {
        smw_log_error_args(args, "%s: instanceName is NULL or empty", call);
        return NULL;
    }
    if (!args->token) {
        smw_log_error_args(args, "%s: the GUID / instantiation token is NULL", call);
        return NULL;
    }
    len = args->resource_dir ? strlen(args->resource_dir) : 0;
    if (len == 0 || len + sizeof DATA_FILE + 2 > sizeof path) {
        smw_log_error_args(args, "%s: the resource folder is missing or too long", call);
        return NULL;
    }
    memcpy(path, args->resource_dir, len);
    if (path[len - 1] != '/' && path[len - 1] != '\\') path[len++] = '/';
    strcpy(path + len, DATA_FILE);

    c = (smw_instance *)a.calloc_fn(1, sizeof(smw_instance));
    if (!c) {
        smw_log_error_args(args, "%s: out of memory", call);
        return NULL;
    }
    c->emit = args->emit;
    c->logger = args->logger;
    c->env = args->env;
    c->state_name = args->state_name;
    c->alloc = a;
    c->logging_on = args->logging_on ? 1 : 0;
    c->has_time = args->arrays;
    c->name = (char *)a.calloc_fn(strlen(args->instance_name) + 1, 1);
    if (!c->name) {
        a.free_fn(c);
        smw_log_error_args(args, "%s: out of memory", call);
        return NULL;
    }
    strcpy(c->name, args->instance_name);
    if (smw_data_read(path, &a, &c->data, err, sizeof err)) {
        smw_log_error(c, "%s: %s", call, err);
        smw_instance_free(c);
        return NULL;
    }
    guid = smw_data_text(&c->data, "guid");
    kind = smw_data_text(&c->data, "kind");
    if (!kind || strcmp(kind, SMW_MODEL_KIND) != 0) {
        smw_log_error(c, "%s: the resources hold a '%s' model, this binary is the %s", call, kind ? kind : "?",
                      SMW_MODEL_KIND);
        smw_instance_free(c);
        return NULL;
    }
    if (!guid || strcmp(guid, args->token) != 0) {
        smw_log_error(c, "%s: %s %s does not match this FMU (%s)", call, args->arrays ? "instantiationToken" :
                      "fmuGUID", args->token, guid ? guid : "?");
        smw_instance_free(c);
        return NULL;
    }
    c->guid_hash = fnv1a(guid);
    if (load_table(c, args->arrays, err, sizeof err) ||
        smw_model_new(&c->model, &c->data, c->nv, &a, err, sizeof err)) {
        smw_log_error(c, "%s: %s", call, err);
        smw_instance_free(c);
        return NULL;
    }
    to_start(c);
    smw_log_info(c, "%s: %s model, %lu scalars, resources %s", call, SMW_MODEL_KIND, (unsigned long)c->nv, path);
    return c;
}

int smw_set_debug_logging(smw_instance *c, const char *call, int on, size_t n, const char *const categories[])
{
    size_t i;
    if (n > 0 && !categories) {
        smw_log_error(c, "%s: nCategories = %lu with categories = NULL", call, (unsigned long)n);
        return 1;
    }
    for (i = 0; i < n; i++) {
        if (!categories[i] || (strcmp(categories[i], "logStatusWarning") && strcmp(categories[i], "logStatusError") &&
                               strcmp(categories[i], "logAll"))) {
            smw_log_error(c, "%s: unknown log category '%s' (logStatusWarning, logStatusError, logAll)", call,
                          categories[i] ? categories[i] : "(NULL)");
            return 1;
        }
    }
    c->logging_on = on ? 1 : 0;
    return 0;
}

int smw_setup_experiment(smw_instance *c, const char *call, double start, int stop_defined, double stop)
{
    if (c->state != SMW_ST_INSTANTIATED) return smw_refuse_state(c, call);
    if (!isfinite(start)) {
        smw_log_error(c, "%s: startTime = %g is not finite", call, start);
        return 1;
    }
    if (stop_defined && !(stop >= start)) {
        smw_log_error(c, "%s: stopTime = %g s is before startTime = %g s", call, stop, start);
        return 1;
    }
    c->time = c->start_time = start;
    return 0;
}

int smw_enter_init(smw_instance *c, const char *call)
{
    if (c->state != SMW_ST_INSTANTIATED) return smw_refuse_state(c, call);
    c->state = SMW_ST_INIT;
    c->outputs_valid = 0;
    return 0;
}

int smw_exit_init(smw_instance *c, const char *call)
{
    if (c->state != SMW_ST_INIT) return smw_refuse_state(c, call);
    smw_model_start(c->model, c->values);
    c->state = SMW_ST_RUNNING;
    c->outputs_valid = 0;
    return 0;
}

int smw_terminate(smw_instance *c, const char *call, int from_init)
{
    if (c->state != SMW_ST_RUNNING && !(from_init && c->state == SMW_ST_INIT)) return smw_refuse_state(c, call);
    if (c->state == SMW_ST_INIT) smw_model_start(c->model, c->values);
    c->state = SMW_ST_TERMINATED;
    c->outputs_valid = 0;
    return 0;
}

void smw_reset(smw_instance *c) { to_start(c); }

/* ------------------------------------------------------------------------------------ */
/* values                                                                                */
/* ------------------------------------------------------------------------------------ */

void smw_refresh(smw_instance *c)
{
    if (c->outputs_valid) return;
    if (c->state == SMW_ST_INIT) {
        smw_model_start(c->model, c->values);
        smw_model_outputs(c->model, c->values, SMW_PHASE_INIT);
    } else {
        smw_model_outputs(c->model, c->values, SMW_PHASE_RUNNING);
    }
    c->outputs_valid = 1;
}

static const char *type_name(int t) { return t == SMW_BOOLEAN ? "Boolean" : t == SMW_INTEGER ? "Integer" : "Real"; }

/* The number of values of the variable vr of `type` (0: no such variable).  With FMI 3.0
 * arrays the value reference nv is the independent variable time (one Real). */
static size_t span_of(const smw_instance *c, smw_vr vr, int type)
{
    if (c->has_time && vr == c->nv) return type == SMW_REAL ? 1 : 0;
    if (vr >= c->nv || c->type[vr] != type) return 0;
    return c->span[vr];
}

/* The references and the number of values they cover (shared by get and set). */
static int check_refs(const smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const void *value,
                      size_t n_values, int type, const char *tail)
{
    size_t i, total = 0;
    if (!vr || !value) {
        smw_log_error(c, "%s: nvr = %lu with vr or value = NULL%s", call, (unsigned long)nvr, tail);
        return 1;
    }
    for (i = 0; i < nvr; i++) {
        if (span_of(c, vr[i], type) == 0) {
            smw_log_error(c, "%s: value reference %lu is not a %s variable of this FMU%s", call,
                          (unsigned long)vr[i], type_name(type), tail);
            return 1;
        }
        total += span_of(c, vr[i], type);
    }
    if (total != n_values) {
        smw_log_error(c, "%s: the %lu value reference(s) hold %lu values, nValues = %lu%s", call, (unsigned long)nvr,
                      (unsigned long)total, (unsigned long)n_values, tail);
        return 1;
    }
    return 0;
}

int smw_check_get(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const void *value,
                  size_t n_values, int type)
{
    if (c->state == SMW_ST_INSTANTIATED) return smw_refuse_state(c, call);
    if (nvr == 0 && n_values == 0) return 0;
    return check_refs(c, call, vr, nvr, value, n_values, type, "");
}

/* May the variable be set now (FMI 2.0 Table 2, FMI 3.0 Table 19; co-simulation)? */
static const char *why_not_settable(const smw_instance *c, size_t i)
{
    const int caus = c->causality[i], var = c->variability[i];
    if (caus == SMW_OUTPUT) return "it is an output";
    switch (c->state) {
    case SMW_ST_INSTANTIATED:
    case SMW_ST_INIT: return NULL;
    case SMW_ST_RUNNING:
        if (caus == SMW_INPUT || var == SMW_TUNABLE) return NULL;
        return "it is a fixed parameter (set it before ExitInitializationMode)";
    default: return "the instance is terminated";
    }
}

int smw_check_set(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const void *value,
                  size_t n_values, int type)
{
    size_t i;
    if (nvr == 0 && n_values == 0) return 0;
    if (c->state == SMW_ST_TERMINATED) return smw_refuse_state(c, call);
    if (check_refs(c, call, vr, nvr, value, n_values, type, "; nothing was set")) return 1;
    for (i = 0; i < nvr; i++) {
        const char *why = c->has_time && vr[i] == c->nv ? "it is the independent variable (the time of "
                                                           "EnterInitializationMode and of the steps)"
                                                         : why_not_settable(c, vr[i]);
        if (why) {
            smw_log_error(c, "%s: %s cannot be set in state %s: %s; nothing was set", call,
                          vr[i] == c->nv ? "time" : c->name_of[vr[i]],
                          c->state_name[c->state], why);
            return 1;
        }
    }
    return 0;
}

int smw_get_real(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, double value[], size_t n_values)
{
    size_t i, k, o = 0;
    if (smw_check_get(c, call, vr, nvr, value, n_values, SMW_REAL)) return 1;
    if (nvr == 0) return 0;
    smw_refresh(c);
    for (i = 0; i < nvr; i++) {
        if (c->has_time && vr[i] == c->nv) {
            value[o++] = c->time;
            continue;
        }
        for (k = 0; k < c->span[vr[i]]; k++) value[o++] = c->values[vr[i] + k];
    }
    return 0;
}

int smw_set_real(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const double value[],
                 size_t n_values)
{
    size_t i, k, o = 0;
    if (smw_check_set(c, call, vr, nvr, value, n_values, SMW_REAL)) return 1;
    for (i = 0; i < nvr; i++) {
        for (k = 0; k < c->span[vr[i]]; k++, o++) {
            if (!isfinite(value[o])) {
                smw_log_error(c, "%s at t = %.17g s: non-finite value %g for %s; nothing was set", call, c->time,
                              value[o], c->name_of[vr[i] + k]);
                return 1;
            }
        }
    }
    for (i = 0, o = 0; i < nvr; i++)
        for (k = 0; k < c->span[vr[i]]; k++) c->values[vr[i] + k] = value[o++];
    if (nvr) c->outputs_valid = 0;
    return 0;
}

int smw_no_such_type(const smw_instance *c, const char *call, size_t nvr, const smw_vr vr[])
{
    if (nvr == 0) return 0;
    smw_log_error(c, "%s: this FMU has no variables of that type (value reference %lu)", call,
                  vr ? (unsigned long)vr[0] : 0UL);
    return 1;
}

/* ------------------------------------------------------------------------------------ */
/* stepping                                                                              */
/* ------------------------------------------------------------------------------------ */

int smw_do_step(smw_instance *c, const char *call, double t, double h)
{
    char err[SMW_NOTES_LEN];
    char *line, *next;
    if (c->state != SMW_ST_RUNNING) return smw_refuse_state(c, call);
    if (!(isfinite(h) && h > 0.0 && h <= MAX_STEP)) {
        smw_log_error(c, "%s at t = %.17g s: communicationStepSize = %g s; a finite step in (0, %g] s is required",
                      call, t, h, MAX_STEP);
        return 1;
    }
    if (!isfinite(t) || fabs(t - c->time) > 1e-9 * (fabs(c->time) > 1.0 ? fabs(c->time) : 1.0)) {
        char why[SMW_MSG_LEN];
        smw_model_host_fault(c->model, c->values, isfinite(t) && t < c->time ? -1 : 1, why, sizeof why);
        smw_log_error(c, "%s: currentCommunicationPoint = %.17g s, but this instance is at t = %.17g s%s", call, t,
                      c->time, why);
        return 1;
    }
    err[0] = '\0';
    if (smw_model_step(c->model, c->values, t, h, err, sizeof err)) {
        smw_log_error(c, "%s at t = %.17g s, h = %g s: %s; the state is unchanged", call, t, h, err);
        return 1;
    }
    c->time = t + h;
    c->outputs_valid = 0;
    for (line = err; *line; line = next) {                 /* the model's notes of the step, one a line */
        next = strchr(line, '\n');
        if (next) *next++ = '\0';
        else next = line + strlen(line);
        if (line[0] == 'W' && line[1] == ':')
            smw_log_warning(c, "%s at t = %.17g s: %s", call, t, line + 2);
        else if (line[0] == 'I' && line[1] == ':')
            smw_log_info(c, "%s at t = %.17g s: %s", call, t, line + 2);
    }
    return 0;
}

/* ------------------------------------------------------------------------------------ */
/* FMU state: header + values + the model's hidden state, one contiguous block           */
/* ------------------------------------------------------------------------------------ */

static size_t state_bytes(const smw_instance *c)
{
    return sizeof(StateHeader) + (c->nv + smw_model_state_size(c->model)) * sizeof(double);
}

static void state_write(const smw_instance *c, unsigned char *blob)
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

static int state_check(const smw_instance *c, const char *call, const unsigned char *blob, size_t size)
{
    StateHeader h;
    if (!blob || size != state_bytes(c)) {
        smw_log_error(c, "%s: the FMU state is NULL or has %lu bytes (%lu expected)", call, (unsigned long)size,
                      (unsigned long)state_bytes(c));
        return 1;
    }
    memcpy(&h, blob, sizeof h);
    if (h.magic != STATE_MAGIC || h.guid_hash != c->guid_hash || h.nv != c->nv ||
        h.ns != smw_model_state_size(c->model) || h.state < SMW_ST_INSTANTIATED || h.state > SMW_ST_TERMINATED) {
        smw_log_error(c, "%s: the FMU state was not saved by an instance of this FMU", call);
        return 1;
    }
    return 0;
}

static void state_read(smw_instance *c, const unsigned char *blob)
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

/* An FMU state is a block of state_bytes(c) bytes, preceded by its size.  The block in
 * *state is reused (a non-NULL *state is overwritten) or allocated. */
static size_t *state_block(smw_instance *c, const char *call, void **state)
{
    size_t *block;
    if (!state) {
        smw_log_error(c, "%s: the FMU state pointer is NULL", call);
        return NULL;
    }
    block = (size_t *)*state;
    if (block && block[0] != state_bytes(c)) {
        smw_log_error(c, "%s: the FMU state passed in is not a state of this FMU", call);
        return NULL;
    }
    if (!block) {
        block = (size_t *)c->alloc.calloc_fn(1, sizeof(size_t) + state_bytes(c));
        if (!block) {
            smw_log_error(c, "%s: out of memory", call);
            return NULL;
        }
        block[0] = state_bytes(c);
    }
    return block;
}

int smw_get_state(smw_instance *c, const char *call, void **state)
{
    size_t *block = state_block(c, call, state);
    if (!block) return 1;
    state_write(c, (unsigned char *)(block + 1));
    *state = block;
    return 0;
}

int smw_set_state(smw_instance *c, const char *call, const void *state)
{
    const size_t *block = (const size_t *)state;
    if (!block) {
        smw_log_error(c, "%s: the FMU state is NULL", call);
        return 1;
    }
    if (state_check(c, call, (const unsigned char *)(block + 1), block[0])) return 1;
    state_read(c, (const unsigned char *)(block + 1));
    return 0;
}

int smw_free_state(smw_instance *c, const char *call, void **state)
{
    if (!state) {
        smw_log_error(c, "%s: the FMU state pointer is NULL", call);
        return 1;
    }
    if (*state) c->alloc.free_fn(*state);
    *state = NULL;
    return 0;
}

int smw_state_size(smw_instance *c, const char *call, const void *state, size_t *size)
{
    if (!state || !size) {
        smw_log_error(c, "%s: the FMU state or size is NULL", call);
        return 1;
    }
    *size = ((const size_t *)state)[0];
    return 0;
}

int smw_serialize(smw_instance *c, const char *call, const void *state, unsigned char *out, size_t size)
{
    const size_t *block = (const size_t *)state;
    if (!block || !out || size != block[0]) {
        smw_log_error(c, "%s: the FMU state or serializedState is NULL, or size %lu is not %lu", call,
                      (unsigned long)size, block ? (unsigned long)block[0] : 0UL);
        return 1;
    }
    memcpy(out, block + 1, size);
    return 0;
}

int smw_deserialize(smw_instance *c, const char *call, const unsigned char *in, size_t size, void **state)
{
    size_t *block;
    if (state_check(c, call, in, size)) return 1;
    if (!(block = state_block(c, call, state))) return 1;
    memcpy(block + 1, in, size);
    *state = block;
    return 0;
}
