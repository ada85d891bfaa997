/*
 * A small FMI 2.0 co-simulation host for the sanitizer test (tests/fmi/test_native.py).
 *
 * Loads the plant and controller shared libraries with dlopen, co-simulates the pair
 * (Gauss-Seidel, 1 ms), then runs every misuse sequence of the conformance list against
 * the plant and the controller, then on each the call sequences FMI 2.0 allows (free in
 * every state, with or without terminate; reset from every state and initialise again;
 * setDebugLogging; FMU states saved and restored across terminate, reset and instances;
 * overlapping instance lifetimes), comparing results bit for bit with a fresh instance's,
 * and unloads both.  Each expectation that fails prints
 * "FAIL: ..." and makes the exit code 1.  Compiled by the test with
 * -fsanitize=address,undefined, as are the FMU binaries it loads.
 *
 * usage: smartwing_host WIRING_FILE
 * The wiring file (written by the test from the modelDescriptions) has "key value" lines:
 *   plant_lib, plant_uri, plant_guid, controller_lib, controller_uri, controller_guid,
 *   alt_uri (another spelling of plant_uri: single-slash form, percent-escapes),
 *   p2c OUT_VR IN_VR (plant output -> controller input, repeated),
 *   c2p OUT_VR IN_VR (controller output -> plant input, repeated),
 *   plant_roll_rate, plant_chi1, plant_chi0_1, plant_V1, plant_rr0, ctrl_cmd, ctrl_V1,
 *   ctrl_flag (a value reference each)
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_common.h"


static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list ap;
    (void)env;
    if (status >= fmi2Error) errors_logged++;
    printf("[%s %d %s] ", name, (int)status, category);
    va_start(ap, message);
    vprintf(message, ap);
    va_end(ap);
    printf("\n");
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

typedef struct {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetIntegerTYPE *get_integer;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2SetDebugLoggingTYPE *debug_logging;
} Api;

static void load(Api *a, const char *path)
{
    a->lib = open_library(path);
    *(void **)&a->instantiate = sym(a->lib, "fmi2Instantiate");
    *(void **)&a->free_instance = sym(a->lib, "fmi2FreeInstance");
    *(void **)&a->setup = sym(a->lib, "fmi2SetupExperiment");
    *(void **)&a->enter_init = sym(a->lib, "fmi2EnterInitializationMode");
    *(void **)&a->exit_init = sym(a->lib, "fmi2ExitInitializationMode");
    *(void **)&a->terminate = sym(a->lib, "fmi2Terminate");
    *(void **)&a->reset = sym(a->lib, "fmi2Reset");
    *(void **)&a->get_real = sym(a->lib, "fmi2GetReal");
    *(void **)&a->set_real = sym(a->lib, "fmi2SetReal");
    *(void **)&a->get_boolean = sym(a->lib, "fmi2GetBoolean");
    *(void **)&a->set_boolean = sym(a->lib, "fmi2SetBoolean");
    *(void **)&a->get_integer = sym(a->lib, "fmi2GetInteger");
    *(void **)&a->do_step = sym(a->lib, "fmi2DoStep");
    *(void **)&a->get_state = sym(a->lib, "fmi2GetFMUstate");
    *(void **)&a->set_state = sym(a->lib, "fmi2SetFMUstate");
    *(void **)&a->free_state = sym(a->lib, "fmi2FreeFMUstate");
    *(void **)&a->state_size = sym(a->lib, "fmi2SerializedFMUstateSize");
    *(void **)&a->serialize = sym(a->lib, "fmi2SerializeFMUstate");
    *(void **)&a->deserialize = sym(a->lib, "fmi2DeSerializeFMUstate");
    *(void **)&a->debug_logging = sym(a->lib, "fmi2SetDebugLogging");
}

/* --- the wiring file ------------------------------------------------------------------ */
static char plant_lib[4096], plant_uri[4096], plant_guid[128], ctrl_lib[4096], ctrl_uri[4096], ctrl_guid[128],
    alt_uri[4096];
static fmi2ValueReference p2c_out[64], p2c_in[64], c2p_out[16], c2p_in[16];
static size_t n_p2c = 0, n_c2p = 0;
static fmi2ValueReference vr_roll_rate, vr_chi1, vr_chi0_1, vr_V1, vr_rr0, vr_cmd, vr_cV1, vr_flag;

static void read_wiring(const char *path)
{
    char key[64], val[4096];
    unsigned a, b;
    FILE *f = fopen(path, "r");
    if (!f) {
        printf("FAIL: cannot open %s\n", path);
        exit(1);
    }
    while (fscanf(f, "%63s", key) == 1) {
        if (!strcmp(key, "p2c") || !strcmp(key, "c2p")) {
            if (fscanf(f, "%u %u", &a, &b) != 2) exit(1);
            if (key[0] == 'p' && n_p2c < 64) {
                p2c_out[n_p2c] = a;
                p2c_in[n_p2c++] = b;
            } else if (key[0] == 'c' && n_c2p < 16) {
                c2p_out[n_c2p] = a;
                c2p_in[n_c2p++] = b;
            }
            continue;
        }
        if (fscanf(f, " %4095[^\n]", val) != 1) exit(1);
#define STR(k, dst) if (!strcmp(key, k)) { strncpy(dst, val, sizeof dst - 1); continue; }
#define VR(k, dst) if (!strcmp(key, k)) { dst = (fmi2ValueReference)strtoul(val, NULL, 10); continue; }
        STR("plant_lib", plant_lib) STR("plant_uri", plant_uri) STR("plant_guid", plant_guid)
        STR("controller_lib", ctrl_lib) STR("controller_uri", ctrl_uri) STR("controller_guid", ctrl_guid)
        STR("alt_uri", alt_uri)
        VR("plant_roll_rate", vr_roll_rate) VR("plant_chi1", vr_chi1) VR("plant_chi0_1", vr_chi0_1)
        VR("plant_V1", vr_V1) VR("plant_rr0", vr_rr0) VR("ctrl_cmd", vr_cmd) VR("ctrl_V1", vr_cV1)
        VR("ctrl_flag", vr_flag)
        printf("FAIL: unknown wiring key %s\n", key);
        exit(1);
    }
    fclose(f);
}

static fmi2Component start(Api *a, const char *name, const char *guid, const char *uri)
{
    fmi2Component c = a->instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    EXPECT(c != NULL, "instantiate %s", name);
    if (!c) exit(1);
    EXPECT(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setup %s", name);
    EXPECT(a->enter_init(c) == fmi2OK, "enter init %s", name);
    return c;
}

/* --- 1. co-simulation ----------------------------------------------------------------- */
static void cosimulate(Api *p, Api *k, double h, int steps, double *P_end)
{
    fmi2Component pc = start(p, "plant", plant_guid, plant_uri), cc = start(k, "controller", ctrl_guid, ctrl_uri);
    double y[64], v[16];
    int s;
    EXPECT(p->exit_init(pc) == fmi2OK && k->exit_init(cc) == fmi2OK, "exit init");
    for (s = 0; s < steps; s++) {
        const double t = s * h;
        EXPECT(p->get_real(pc, p2c_out, n_p2c, y) == fmi2OK, "plant get");
        EXPECT(k->set_real(cc, p2c_in, n_p2c, y) == fmi2OK, "controller set");
        EXPECT(k->do_step(cc, t, h, fmi2True) == fmi2OK, "controller step");
        EXPECT(k->get_real(cc, c2p_out, n_c2p, v) == fmi2OK, "controller get");
        EXPECT(p->set_real(pc, c2p_in, n_c2p, v) == fmi2OK, "plant set");
        EXPECT(p->do_step(pc, t, h, fmi2True) == fmi2OK, "plant step");
        if (failures) break;
    }
    EXPECT(p->get_real(pc, &vr_roll_rate, 1, P_end) == fmi2OK, "final get");
    EXPECT(p->terminate(pc) == fmi2OK && k->terminate(cc) == fmi2OK, "terminate");
    p->free_instance(pc);
    k->free_instance(cc);
}

/* --- 2. misuse ------------------------------------------------------------------------ */
static void misuse_plant(Api *p)
{
    fmi2Component c, d;
    fmi2ValueReference bad = 100000, vrs[2];
    double x[4], y[4], nan = NAN;
    fmi2Boolean b;
    fmi2Integer i;
    fmi2FMUstate s = NULL, s2 = NULL;
    size_t size = 0;
    fmi2Byte *blob;
    const char *cats[] = {"nonsense"};
    int k;

    /* instantiate: wrong GUID, model exchange, missing resources, NULL name -> NULL */
    EXPECT(p->instantiate("x", fmi2CoSimulation, "{00000000-0000-0000-0000-000000000000}", plant_uri, &callbacks,
                          fmi2False, fmi2False) == NULL, "wrong GUID accepted");
    EXPECT(p->instantiate("x", fmi2ModelExchange, plant_guid, plant_uri, &callbacks, fmi2False, fmi2False) == NULL,
           "model exchange accepted");
    EXPECT(p->instantiate("x", fmi2CoSimulation, plant_guid, "file:///nonexistent/dir", &callbacks, fmi2False,
                          fmi2False) == NULL, "missing resources accepted");
    EXPECT(p->instantiate("x", fmi2CoSimulation, plant_guid, "http://example.invalid/r", &callbacks, fmi2False,
                          fmi2False) == NULL, "http resource accepted");
    EXPECT(p->instantiate("x", fmi2CoSimulation, plant_guid, "file:///a%2", &callbacks, fmi2False, fmi2False) == NULL,
           "bad percent escape accepted");
    EXPECT(p->instantiate(NULL, fmi2CoSimulation, plant_guid, plant_uri, &callbacks, fmi2False, fmi2False) == NULL,
           "NULL instance name accepted");
    EXPECT(p->instantiate("x", fmi2CoSimulation, plant_guid, plant_uri, NULL, fmi2False, fmi2False) == NULL,
           "NULL callbacks accepted");
    d = p->instantiate("alt", fmi2CoSimulation, plant_guid, alt_uri, &callbacks, fmi2False, fmi2False);
    EXPECT(d != NULL, "the other URI spelling %s was refused", alt_uri);
    p->free_instance(d);
    p->free_instance(NULL);                                     /* harmless */

    c = p->instantiate("misuse", fmi2CoSimulation, plant_guid, plant_uri, &callbacks, fmi2False, fmi2True);
    EXPECT(c != NULL, "instantiate");
    if (!c) return;
    EXPECT(p->debug_logging(c, fmi2True, 1, cats) == fmi2Error, "unknown log category accepted");
    /* wrong state */
    EXPECT(p->do_step(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep before initialisation");
    EXPECT(p->get_real(c, &vr_roll_rate, 1, x) == fmi2Error, "getReal in Instantiated");
    EXPECT(p->exit_init(c) == fmi2Error, "exit init before enter");
    EXPECT(p->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setup");
    EXPECT(p->enter_init(c) == fmi2OK, "enter init");
    EXPECT(p->enter_init(c) == fmi2Error, "enter init twice");
    /* Initialization Mode outputs follow the parameters set there */
    x[0] = 1.25;
    EXPECT(p->set_real(c, &vr_rr0, 1, x) == fmi2OK, "set roll_rate_0");
    EXPECT(p->get_real(c, &vr_roll_rate, 1, y) == fmi2OK && y[0] == 1.25, "init-mode roll_rate %g != 1.25", y[0]);
    EXPECT(p->exit_init(c) == fmi2OK, "exit init");
    /* sets that must fail and store nothing */
    x[0] = nan;
    EXPECT(p->set_real(c, &vr_V1, 1, x) == fmi2Error, "NaN input accepted");
    x[0] = INFINITY;
    EXPECT(p->set_real(c, &vr_V1, 1, x) == fmi2Error, "Inf input accepted");
    x[0] = 3.0;
    EXPECT(p->set_real(c, &vr_roll_rate, 1, x) == fmi2Error, "output set");
    EXPECT(p->set_real(c, &vr_chi0_1, 1, x) == fmi2Error, "fixed parameter set after initialisation");
    EXPECT(p->set_real(c, &bad, 1, x) == fmi2Error, "unknown value reference set");
    EXPECT(p->get_real(c, &bad, 1, x) == fmi2Error, "unknown value reference get");
    EXPECT(p->get_boolean(c, &bad, 1, &b) == fmi2Error, "getBoolean with a bad reference");
    EXPECT(p->get_boolean(c, &vr_roll_rate, 1, &b) == fmi2Error, "getBoolean of a Real");
    EXPECT(p->get_integer(c, &vr_roll_rate, 1, &i) == fmi2Error, "getInteger of a Real");
    EXPECT(p->set_real(c, NULL, 0, NULL) == fmi2OK && p->get_real(c, NULL, 0, NULL) == fmi2OK, "nvr = 0 with NULL");
    EXPECT(p->set_real(c, NULL, 1, x) == fmi2Error, "NULL vr with nvr = 1");
    EXPECT(p->get_real(c, &vr_roll_rate, 1, y) == fmi2OK && y[0] == 1.25, "state changed by refused sets");
    /* a mixed set: one bad value, nothing stored */
    vrs[0] = vr_V1;
    vrs[1] = vr_roll_rate;
    x[0] = 500.0;
    x[1] = 0.0;
    EXPECT(p->set_real(c, vrs, 2, x) == fmi2Error, "mixed set accepted");
    EXPECT(p->get_real(c, &vr_V1, 1, y) == fmi2OK && y[0] != 500.0, "mixed set stored a value");
    /* steps that must fail and leave the state */
    EXPECT(p->do_step(c, 0.0, 1e-3, fmi2True) == fmi2OK, "first step");
    EXPECT(p->get_real(c, &vr_chi1, 1, x) == fmi2OK, "get chi1");
    EXPECT(p->do_step(c, 1e-3, 0.0, fmi2True) == fmi2Error, "h = 0");
    EXPECT(p->do_step(c, 1e-3, -1e-3, fmi2True) == fmi2Error, "h < 0");
    EXPECT(p->do_step(c, 1e-3, nan, fmi2True) == fmi2Error, "h = NaN");
    EXPECT(p->do_step(c, 1e-3, INFINITY, fmi2True) == fmi2Error, "h = Inf");
    EXPECT(p->do_step(c, 0.5, 1e-3, fmi2True) == fmi2Error, "wrong communication point");
    EXPECT(p->do_step(c, nan, 1e-3, fmi2True) == fmi2Error, "NaN communication point");
    EXPECT(p->get_real(c, &vr_chi1, 1, y) == fmi2OK && y[0] == x[0], "refused steps changed the state");
    /* a step whose result is not finite: refused, the state kept */
    y[1] = 1e308;
    EXPECT(p->set_real(c, &vr_V1, 1, y + 1) == fmi2OK, "set 1e308 V");
    EXPECT(p->do_step(c, 1e-3, 5.0, fmi2True) == fmi2Error, "non-finite step result accepted");
    EXPECT(p->get_real(c, &vr_chi1, 1, y) == fmi2OK && y[0] == x[0], "non-finite result stored");
    x[0] = 0.0;
    EXPECT(p->set_real(c, &vr_V1, 1, x) == fmi2OK, "set 0 V");
    /* FMU state round trip, bit-identical, through serialisation */
    EXPECT(p->get_state(c, &s) == fmi2OK, "get state");
    EXPECT(p->state_size(c, s, &size) == fmi2OK && size > 0, "state size");
    blob = (fmi2Byte *)malloc(size);
    EXPECT(p->serialize(c, s, blob, size) == fmi2OK, "serialize");
    EXPECT(p->serialize(c, s, blob, size - 1) == fmi2Error, "serialize into a short buffer");
    for (k = 0; k < 5; k++) EXPECT(p->do_step(c, 1e-3 * (1 + k), 1e-3, fmi2True) == fmi2OK, "step");
    EXPECT(p->get_real(c, &vr_chi1, 1, x) == fmi2OK, "get");
    EXPECT(p->deserialize(c, blob, size, &s2) == fmi2OK, "deserialize");
    EXPECT(p->deserialize(c, blob, size - 8, &s2) == fmi2Error, "truncated state accepted");
    EXPECT(p->set_state(c, s2) == fmi2OK, "set state");
    for (k = 0; k < 5; k++) EXPECT(p->do_step(c, 1e-3 * (1 + k), 1e-3, fmi2True) == fmi2OK, "step again");
    EXPECT(p->get_real(c, &vr_chi1, 1, y) == fmi2OK && memcmp(x, y, sizeof(double)) == 0,
           "state round trip not bit-identical (%.17g vs %.17g)", x[0], y[0]);
    blob[0] ^= 0xff;
    EXPECT(p->deserialize(c, blob, size, &s2) == fmi2Error, "corrupt state accepted");
    free(blob);
    EXPECT(p->free_state(c, &s) == fmi2OK && s == NULL, "free state");
    EXPECT(p->free_state(c, &s2) == fmi2OK && s2 == NULL, "free state 2");
    /* terminate: outputs stay readable with their final values */
    EXPECT(p->get_real(c, &vr_chi1, 1, x) == fmi2OK, "get before terminate");
    EXPECT(p->terminate(c) == fmi2OK, "terminate");
    EXPECT(p->get_real(c, &vr_chi1, 1, y) == fmi2OK && x[0] == y[0] && y[0] != 0.0, "final value after terminate");
    EXPECT(p->do_step(c, 6e-3, 1e-3, fmi2True) == fmi2Error, "step after terminate");
    x[0] = 1.0;
    EXPECT(p->set_real(c, &vr_V1, 1, x) == fmi2Error, "set after terminate");
    /* reset: back to Instantiated, start values */
    EXPECT(p->reset(c) == fmi2OK, "reset");
    EXPECT(p->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && p->enter_init(c) == fmi2OK &&
           p->exit_init(c) == fmi2OK, "re-initialise");
    EXPECT(p->get_real(c, &vr_roll_rate, 1, y) == fmi2OK && y[0] == 0.0, "reset did not restore roll_rate_0");
    p->free_instance(c);
}

static void misuse_controller(Api *k)
{
    fmi2Component a, b;
    double x[2], y[2];
    fmi2Boolean flag = fmi2False;
    a = start(k, "ca", ctrl_guid, ctrl_uri);
    b = start(k, "cb", ctrl_guid, ctrl_uri);
    /* the command set in Initialization Mode gives the trim of that command */
    EXPECT(k->get_real(a, &vr_cV1, 1, x) == fmi2OK, "controller init get");
    y[0] = 3.0;
    EXPECT(k->set_real(b, &vr_cmd, 1, y) == fmi2OK, "set command");
    EXPECT(k->get_real(b, &vr_cV1, 1, y) == fmi2OK && fabs(y[0] - 2.0 * x[0]) <= 1e-12 * fabs(x[0]),
           "init-mode V does not follow the command (%g vs 2 x %g)", y[0], x[0]);
    EXPECT(k->set_boolean(b, &vr_flag, 1, &flag) == fmi2OK, "set flag in init");
    EXPECT(k->exit_init(a) == fmi2OK && k->exit_init(b) == fmi2OK, "exit init");
    EXPECT(k->set_boolean(b, &vr_flag, 1, &flag) == fmi2Error, "fixed Boolean set after init");
    EXPECT(k->set_real(a, &vr_cV1, 1, y) == fmi2Error, "controller output set");
    /* two instances are independent */
    EXPECT(k->get_real(a, &vr_cV1, 1, y) == fmi2OK && y[0] == x[0], "instance a changed by b");
    k->free_instance(a);
    k->free_instance(b);
}


/* --- 3. the call sequences FMI 2.0 allows (section 4.2.4), on either FMU --------------- */
/* An FMU of the pair: its inputs (set to fixed values before each run) and one output. */
typedef struct {
    Api *a;
    const char *kind, *guid, *uri;
    const fmi2ValueReference *in;
    const double *in_value;
    size_t n_in;
    fmi2ValueReference out;
} Fmu;

static fmi2Component fresh(const Fmu *f, const char *name, fmi2Boolean logging)
{
    fmi2Component c = f->a->instantiate(name, fmi2CoSimulation, f->guid, f->uri, &callbacks, fmi2False, logging);
    EXPECT(c != NULL, "%s: instantiate %s", f->kind, name);
    if (!c) exit(1);
    return c;
}

static void initialise(const Fmu *f, fmi2Component c)
{
    EXPECT(f->a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && f->a->enter_init(c) == fmi2OK &&
           f->a->exit_init(c) == fmi2OK, "%s: initialise", f->kind);
}

/* n steps from t0 on the fixed inputs; the output after them */
static double run(const Fmu *f, fmi2Component c, double t0, int n)
{
    double y = NAN;
    int s;
    EXPECT(f->a->set_real(c, f->in, f->n_in, f->in_value) == fmi2OK, "%s: set inputs", f->kind);
    for (s = 0; s < n; s++)
        EXPECT(f->a->do_step(c, t0 + 1e-3 * s, 1e-3, fmi2False) == fmi2OK, "%s: step at %g", f->kind, t0 + 1e-3 * s);
    EXPECT(f->a->get_real(c, &f->out, 1, &y) == fmi2OK, "%s: get output", f->kind);
    return y;
}

#define SAME(x, ref, what) EXPECT(memcmp(&(x), &(ref), sizeof(double)) == 0, "%s: %s: %.17g, not %.17g as a fresh " \
                                  "instance", f->kind, what, x, ref)

static void sequences(const Fmu *f)
{
    const Api *a = f->a;
    const char *all[] = {"logStatusError", "logAll"}, **none = NULL;
    fmi2Component c, d, e;
    fmi2FMUstate s = NULL, s0 = NULL, s2 = NULL;
    fmi2Byte *blob;
    size_t size = 0;
    double ref, ref5, x, y = 0.0;

    c = fresh(f, "ref", fmi2False);
    initialise(f, c);
    ref = run(f, c, 0.0, 3);
    ref5 = run(f, c, 3e-3, 2);
    a->free_instance(c);                                    /* Step Complete, no terminate */

    /* free in every state */
    a->free_instance(fresh(f, "free-instantiated", fmi2False));
    c = fresh(f, "free-init", fmi2False);
    EXPECT(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && a->enter_init(c) == fmi2OK, "enter init");
    a->free_instance(c);                                    /* Initialization Mode */
    c = fresh(f, "free-terminated-in-init", fmi2False);
    EXPECT(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && a->enter_init(c) == fmi2OK, "enter init");
    EXPECT(a->terminate(c) == fmi2OK, "%s: terminate in Initialization Mode", f->kind);
    EXPECT(a->get_real(c, &f->out, 1, &y) == fmi2OK, "%s: get after terminate in Initialization Mode", f->kind);
    a->free_instance(c);
    c = fresh(f, "free-after-refusal", fmi2False);
    EXPECT(a->do_step(c, 0.0, 1e-3, fmi2False) == fmi2Error, "%s: doStep in Instantiated", f->kind);
    a->free_instance(c);

    /* reset from every state, then initialise again: the fresh instance's results */
    c = fresh(f, "reset", fmi2False);
    EXPECT(a->reset(c) == fmi2OK && a->reset(c) == fmi2OK, "%s: reset in Instantiated, twice", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "reset in Instantiated");
    EXPECT(a->reset(c) == fmi2OK, "%s: reset in Step Complete", f->kind);
    EXPECT(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && a->enter_init(c) == fmi2OK, "enter init");
    EXPECT(a->set_real(c, f->in, f->n_in, f->in_value) == fmi2OK, "set inputs in Initialization Mode");
    EXPECT(a->reset(c) == fmi2OK, "%s: reset in Initialization Mode", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "reset in Step Complete, then in Initialization Mode");
    EXPECT(a->terminate(c) == fmi2OK && a->reset(c) == fmi2OK, "%s: terminate, reset", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "terminate then reset");
    EXPECT(a->do_step(c, 0.5, 1e-3, fmi2False) == fmi2Error, "%s: a wrong communication point", f->kind);
    EXPECT(a->reset(c) == fmi2OK, "%s: reset after a refused call", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "reset after a refused call");
    EXPECT(a->terminate(c) == fmi2OK, "%s: terminate", f->kind);
    a->free_instance(c);

    /* debug logging: every category, none, on and off while running */
    c = fresh(f, "logging", fmi2True);
    EXPECT(a->debug_logging(c, fmi2True, 0, NULL) == fmi2OK, "%s: setDebugLogging(true, 0, NULL)", f->kind);
    EXPECT(a->debug_logging(c, fmi2True, 2, all) == fmi2OK, "%s: setDebugLogging of both categories", f->kind);
    EXPECT(a->debug_logging(c, fmi2True, 1, none) == fmi2Error, "%s: nCategories = 1 with NULL accepted", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "with debug logging");
    EXPECT(a->debug_logging(c, fmi2False, 0, NULL) == fmi2OK, "%s: setDebugLogging(false)", f->kind);
    x = run(f, c, 3e-3, 2);
    SAME(x, ref5, "debug logging switched off");
    a->free_instance(c);

    /* FMU states: saved in Instantiated and in Step Complete, restored after terminate, after
     * reset and into another instance; a state block reused; deserialised into one */
    c = fresh(f, "state", fmi2False);
    EXPECT(a->get_state(c, &s0) == fmi2OK && s0 != NULL, "%s: getFMUstate in Instantiated", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    EXPECT(a->get_state(c, &s) == fmi2OK, "%s: getFMUstate", f->kind);
    s2 = s;
    EXPECT(a->get_state(c, &s2) == fmi2OK && s2 == s, "%s: getFMUstate into its own block", f->kind);
    x = run(f, c, 3e-3, 2);
    SAME(x, ref5, "after getFMUstate");
    EXPECT(a->terminate(c) == fmi2OK && a->set_state(c, s) == fmi2OK, "%s: setFMUstate after terminate", f->kind);
    x = run(f, c, 3e-3, 2);
    SAME(x, ref5, "state restored after terminate");
    EXPECT(a->reset(c) == fmi2OK && a->set_state(c, s) == fmi2OK, "%s: setFMUstate after reset", f->kind);
    x = run(f, c, 3e-3, 2);
    SAME(x, ref5, "state restored after reset");
    d = fresh(f, "state-other", fmi2False);
    EXPECT(a->set_state(d, s) == fmi2OK, "%s: setFMUstate into another instance", f->kind);
    x = run(f, d, 3e-3, 2);
    SAME(x, ref5, "state restored into another instance");
    EXPECT(a->state_size(c, s, &size) == fmi2OK, "%s: state size", f->kind);
    blob = (fmi2Byte *)malloc(size);
    EXPECT(blob && a->serialize(c, s, blob, size) == fmi2OK, "%s: serialize", f->kind);
    s2 = NULL;
    EXPECT(a->deserialize(d, blob, size, &s2) == fmi2OK, "%s: deserialize", f->kind);
    EXPECT(a->deserialize(d, blob, size, &s2) == fmi2OK, "%s: deserialize into an existing state", f->kind);
    free(blob);
    EXPECT(a->set_state(c, s0) == fmi2OK, "%s: setFMUstate of a state saved in Instantiated", f->kind);
    initialise(f, c);
    x = run(f, c, 0.0, 3);
    SAME(x, ref, "state of Instantiated restored");
    EXPECT(a->set_state(c, s2) == fmi2OK, "%s: setFMUstate of the deserialised state", f->kind);
    x = run(f, c, 3e-3, 2);
    SAME(x, ref5, "deserialised state restored");
    EXPECT(a->free_state(d, &s2) == fmi2OK && s2 == NULL, "%s: free state", f->kind);
    EXPECT(a->free_state(d, &s2) == fmi2OK, "%s: free a NULL state", f->kind);
    EXPECT(a->free_state(c, NULL) == fmi2Error, "%s: freeFMUstate(NULL) accepted", f->kind);
    a->free_instance(d);                                    /* states of c still allocated */
    EXPECT(a->free_state(c, &s) == fmi2OK && a->free_state(c, &s0) == fmi2OK, "%s: free states", f->kind);
    a->free_instance(c);

    /* lifetimes that overlap: freed in another order than created */
    c = fresh(f, "first", fmi2False);
    d = fresh(f, "second", fmi2False);
    a->free_instance(c);
    e = fresh(f, "third", fmi2False);
    initialise(f, d);
    initialise(f, e);
    x = run(f, d, 0.0, 3);
    y = run(f, e, 0.0, 3);
    SAME(x, ref, "second instance");
    SAME(y, ref, "third instance");
    a->free_instance(d);
    a->free_instance(e);
    printf("%s: the FMI 2.0 call sequences ran\n", f->kind);
}

int main(int argc, char **argv)
{
    Api plant, ctrl;
    double P = 0.0;
    if (argc != 2) {
        printf("usage: %s WIRING_FILE\n", argv[0]);
        return 2;
    }
    read_wiring(argv[1]);
    load(&plant, plant_lib);
    load(&ctrl, ctrl_lib);
    cosimulate(&plant, &ctrl, 1e-3, 2500, &P);
    printf("roll rate after 2.5 s: %.9f rad/s\n", P);
    EXPECT(fabs(P / 1.5 - 1.0) < 0.005, "roll rate %g not within 0.5 %% of 1.5 rad/s", P);
    misuse_plant(&plant);
    misuse_controller(&ctrl);
    {
        static const double volts = 100.0;
        double sensed[64];
        size_t j;
        const Fmu fp = {&plant, "plant", plant_guid, plant_uri, &vr_V1, &volts, 1, vr_chi1};
        Fmu fc = {&ctrl, "controller", ctrl_guid, ctrl_uri, p2c_in, sensed, 0, vr_cV1};
        for (j = 0; j < n_p2c; j++) sensed[j] = 1e-4 * (double)(j + 1);
        fc.n_in = n_p2c;
        sequences(&fp);
        sequences(&fc);
    }
    return finish(plant.lib, ctrl.lib);
}
