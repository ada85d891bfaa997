/*
 * A small FMI 3.0 co-simulation host for the sanitizer test (tests/fmi/test_fmi3.py): the
 * FMI 3.0 counterpart of smartwing_host.c.
 *
 * Loads the plant and controller shared libraries with dlopen, co-simulates the pair
 * (Gauss-Seidel, 1 ms, array variables), then runs the misuse sequences of FMI 3.0
 * against both, then on each the call sequences FMI 3.0 allows (free in every state, with
 * or without terminate; reset from every state and initialise again; setDebugLogging; FMU
 * states saved and restored across terminate, reset and instances; overlapping instance
 * lifetimes), comparing results bit for bit with a fresh instance's, and unloads them.  Each expectation that fails prints "FAIL: ..." and
 * makes the exit code 1.  Compiled by the test with -fsanitize=address,undefined, as are
 * the FMU binaries it loads.
 *
 * usage: smartwing_host3 WIRING_FILE
 * The wiring file (written by the test from the modelDescriptions) has "key value" lines:
 *   plant_lib, plant_dir, plant_token, controller_lib, controller_dir, controller_token
 *   (dir: the resources folder with a trailing separator, as FMI 3.0 passes it),
 *   p2c OUT_VR IN_VR N (plant output variable -> controller input variable of N values),
 *   c2p OUT_VR IN_VR N (controller output -> plant input),
 *   plant_roll_rate, plant_chi, plant_chi0, plant_V, plant_rr0, plant_time, n_modes, n_V,
 *   ctrl_cmd, ctrl_V, ctrl_flag, ctrl_sat_steps (a value reference or a count each)
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "host_common.h"


static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    if (status >= fmi3Error) errors_logged++;
    /* FMI 3.0: the message is text, not a format */
    printf("[%d %s] %s\n", (int)status, category, message);
}

typedef struct {
    void *lib;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3InstantiateModelExchangeTYPE *instantiate_me;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3EnterEventModeTYPE *enter_event;
    fmi3EnterStepModeTYPE *enter_step;
    fmi3EnterConfigurationModeTYPE *enter_config;
    fmi3TerminateTYPE *terminate;
    fmi3ResetTYPE *reset;
    fmi3GetFloat64TYPE *get_f64;
    fmi3SetFloat64TYPE *set_f64;
    fmi3GetFloat32TYPE *get_f32;
    fmi3GetBooleanTYPE *get_boolean;
    fmi3SetBooleanTYPE *set_boolean;
    fmi3GetInt32TYPE *get_int32;
    fmi3DoStepTYPE *do_step;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
    fmi3SetDebugLoggingTYPE *debug_logging;
    fmi3GetVersionTYPE *version;
} Api;

static void load(Api *a, const char *path)
{
    a->lib = open_library(path);
    *(void **)&a->instantiate = sym(a->lib, "fmi3InstantiateCoSimulation");
    *(void **)&a->instantiate_me = sym(a->lib, "fmi3InstantiateModelExchange");
    *(void **)&a->free_instance = sym(a->lib, "fmi3FreeInstance");
    *(void **)&a->enter_init = sym(a->lib, "fmi3EnterInitializationMode");
    *(void **)&a->exit_init = sym(a->lib, "fmi3ExitInitializationMode");
    *(void **)&a->enter_event = sym(a->lib, "fmi3EnterEventMode");
    *(void **)&a->enter_step = sym(a->lib, "fmi3EnterStepMode");
    *(void **)&a->enter_config = sym(a->lib, "fmi3EnterConfigurationMode");
    *(void **)&a->terminate = sym(a->lib, "fmi3Terminate");
    *(void **)&a->reset = sym(a->lib, "fmi3Reset");
    *(void **)&a->get_f64 = sym(a->lib, "fmi3GetFloat64");
    *(void **)&a->set_f64 = sym(a->lib, "fmi3SetFloat64");
    *(void **)&a->get_f32 = sym(a->lib, "fmi3GetFloat32");
    *(void **)&a->get_boolean = sym(a->lib, "fmi3GetBoolean");
    *(void **)&a->set_boolean = sym(a->lib, "fmi3SetBoolean");
    *(void **)&a->get_int32 = sym(a->lib, "fmi3GetInt32");
    *(void **)&a->do_step = sym(a->lib, "fmi3DoStep");
    *(void **)&a->get_state = sym(a->lib, "fmi3GetFMUState");
    *(void **)&a->set_state = sym(a->lib, "fmi3SetFMUState");
    *(void **)&a->free_state = sym(a->lib, "fmi3FreeFMUState");
    *(void **)&a->state_size = sym(a->lib, "fmi3SerializedFMUStateSize");
    *(void **)&a->serialize = sym(a->lib, "fmi3SerializeFMUState");
    *(void **)&a->deserialize = sym(a->lib, "fmi3DeserializeFMUState");
    *(void **)&a->debug_logging = sym(a->lib, "fmi3SetDebugLogging");
    *(void **)&a->version = sym(a->lib, "fmi3GetVersion");
}

/* --- the wiring file ------------------------------------------------------------------ */
static char plant_lib[4096], plant_dir[4096], plant_token[128], ctrl_lib[4096], ctrl_dir[4096], ctrl_token[128];
static fmi3ValueReference p2c_out[16], p2c_in[16], c2p_out[4], c2p_in[4];
static size_t n_p2c = 0, n_c2p = 0, nv_p2c = 0, nv_c2p = 0, n_modes = 0, n_V = 0;
static fmi3ValueReference vr_roll_rate, vr_chi, vr_chi0, vr_V, vr_rr0, vr_time, vr_cmd, vr_cV, vr_flag, vr_nsat;

static void read_wiring(const char *path)
{
    char key[64], val[4096];
    unsigned a, b, n;
    FILE *f = fopen(path, "r");
    if (!f) {
        printf("FAIL: cannot open %s\n", path);
        exit(1);
    }
    while (fscanf(f, "%63s", key) == 1) {
        if (!strcmp(key, "p2c") || !strcmp(key, "c2p")) {
            if (fscanf(f, "%u %u %u", &a, &b, &n) != 3) exit(1);
            if (key[0] == 'p' && n_p2c < 16) {
                p2c_out[n_p2c] = a;
                p2c_in[n_p2c++] = b;
                nv_p2c += n;
            } else if (key[0] == 'c' && n_c2p < 4) {
                c2p_out[n_c2p] = a;
                c2p_in[n_c2p++] = b;
                nv_c2p += n;
            }
            continue;
        }
        if (fscanf(f, " %4095[^\n]", val) != 1) exit(1);
#define STR(k, dst) if (!strcmp(key, k)) { strncpy(dst, val, sizeof dst - 1); continue; }
#define NUM(k, dst) if (!strcmp(key, k)) { dst = (fmi3ValueReference)strtoul(val, NULL, 10); continue; }
        STR("plant_lib", plant_lib) STR("plant_dir", plant_dir) STR("plant_token", plant_token)
        STR("controller_lib", ctrl_lib) STR("controller_dir", ctrl_dir) STR("controller_token", ctrl_token)
        NUM("plant_roll_rate", vr_roll_rate) NUM("plant_chi", vr_chi) NUM("plant_chi0", vr_chi0)
        NUM("plant_V", vr_V) NUM("plant_rr0", vr_rr0) NUM("plant_time", vr_time) NUM("n_modes", n_modes)
        NUM("n_V", n_V) NUM("ctrl_cmd", vr_cmd) NUM("ctrl_V", vr_cV) NUM("ctrl_flag", vr_flag)
        NUM("ctrl_sat_steps", vr_nsat)
        printf("FAIL: unknown wiring key %s\n", key);
        exit(1);
    }
    fclose(f);
    if (nv_p2c > 64 || nv_c2p > 16 || n_modes > 32 || n_V > 16 || n_V == 0 || n_modes == 0) {
        printf("FAIL: wiring sizes out of range\n");
        exit(1);
    }
}

static fmi3Instance instantiate(Api *a, const char *name, const char *token, const char *dir, int logging)
{
    return a->instantiate(name, token, dir, fmi3False, logging ? fmi3True : fmi3False, fmi3False, fmi3False, NULL, 0,
                          NULL, logger, NULL);
}

static fmi3Instance start(Api *a, const char *name, const char *token, const char *dir)
{
    fmi3Instance c = instantiate(a, name, token, dir, 0);
    EXPECT(c != NULL, "instantiate %s", name);
    if (!c) exit(1);
    EXPECT(a->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK, "enter init %s", name);
    return c;
}

static int step(const Api *a, fmi3Instance c, double t, double h)
{
    fmi3Boolean event = fmi3True, term = fmi3True, early = fmi3True;
    fmi3Float64 last = -1.0;
    fmi3Status s = a->do_step(c, t, h, fmi3True, &event, &term, &early, &last);
    if (s == fmi3OK) EXPECT(!event && !term && !early && last == t + h, "doStep outputs (last %.17g)", last);
    return s;
}

/* --- 1. co-simulation ----------------------------------------------------------------- */
static void cosimulate(Api *p, Api *k, double h, int steps, double *P_end)
{
    fmi3Instance pc = start(p, "plant", plant_token, plant_dir), cc = start(k, "controller", ctrl_token, ctrl_dir);
    double y[64], v[16];
    int s;
    EXPECT(p->exit_init(pc) == fmi3OK && k->exit_init(cc) == fmi3OK, "exit init");
    for (s = 0; s < steps; s++) {
        const double t = s * h;
        EXPECT(p->get_f64(pc, p2c_out, n_p2c, y, nv_p2c) == fmi3OK, "plant get");
        EXPECT(k->set_f64(cc, p2c_in, n_p2c, y, nv_p2c) == fmi3OK, "controller set");
        EXPECT(step(k, cc, t, h) == fmi3OK, "controller step");
        EXPECT(k->get_f64(cc, c2p_out, n_c2p, v, nv_c2p) == fmi3OK, "controller get");
        EXPECT(p->set_f64(pc, c2p_in, n_c2p, v, nv_c2p) == fmi3OK, "plant set");
        EXPECT(step(p, pc, t, h) == fmi3OK, "plant step");
        if (failures) break;
    }
    EXPECT(p->get_f64(pc, &vr_roll_rate, 1, P_end, 1) == fmi3OK, "final get");
    EXPECT(p->terminate(pc) == fmi3OK && k->terminate(cc) == fmi3OK, "terminate");
    p->free_instance(pc);
    k->free_instance(cc);
}

/* --- 2. misuse ------------------------------------------------------------------------ */
static void misuse_plant(Api *p)
{
    fmi3Instance c, d;
    fmi3ValueReference bad = 100000, vrs[2], inside = vr_chi + 1;
    double x[64], y[64], chi[32], nan = NAN;
    fmi3Boolean b, f1, f2, f3;
    fmi3Float64 last;
    float f;
    fmi3Int32 i;
    fmi3FMUState s = NULL, s2 = NULL;
    size_t size = 0, k;
    fmi3Byte *blob;
    const char *cats[] = {"nonsense"};

    EXPECT(strcmp(p->version(), "3.0") == 0, "fmi3GetVersion = %s", p->version());
    /* instantiate: wrong token, event mode, intermediate variables, missing resources,
     * NULL name, model exchange -> NULL */
    EXPECT(instantiate(p, "x", "{00000000-0000-0000-0000-000000000000}", plant_dir, 0) == NULL, "wrong token");
    EXPECT(p->instantiate("x", plant_token, plant_dir, fmi3False, fmi3False, fmi3True, fmi3False, NULL, 0, NULL,
                          logger, NULL) == NULL, "eventModeUsed accepted");
    EXPECT(p->instantiate("x", plant_token, plant_dir, fmi3False, fmi3False, fmi3False, fmi3False, &vr_chi, 1, NULL,
                          logger, NULL) == NULL, "required intermediate variables accepted");
    EXPECT(instantiate(p, "x", plant_token, "/nonexistent/dir/", 0) == NULL, "missing resources accepted");
    EXPECT(instantiate(p, "x", plant_token, NULL, 0) == NULL, "NULL resource path accepted");
    EXPECT(instantiate(p, NULL, plant_token, plant_dir, 0) == NULL, "NULL instance name accepted");
    EXPECT(instantiate(p, "", plant_token, plant_dir, 0) == NULL, "empty instance name accepted");
    EXPECT(p->instantiate_me("x", plant_token, plant_dir, fmi3False, fmi3False, NULL, logger) == NULL,
           "model exchange accepted");
    /* no logger at all: refused calls stay silent and must not crash */
    d = p->instantiate("quiet", plant_token, plant_dir, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
                       NULL, NULL);
    EXPECT(d != NULL, "instantiate without a logger");
    if (d) EXPECT(step(p, d, 0.0, 1e-3) == fmi3Error, "doStep before initialisation (no logger)");
    p->free_instance(d);

    p->free_instance(NULL);                                     /* harmless */

    c = instantiate(p, "misuse", plant_token, plant_dir, 1);
    EXPECT(c != NULL, "instantiate");
    if (!c) return;
    EXPECT(p->debug_logging(c, fmi3True, 1, cats) == fmi3Error, "unknown log category accepted");
    /* wrong state */
    EXPECT(step(p, c, 0.0, 1e-3) == fmi3Error, "doStep before initialisation");
    EXPECT(p->get_f64(c, &vr_roll_rate, 1, x, 1) == fmi3Error, "getFloat64 in Instantiated");
    EXPECT(p->exit_init(c) == fmi3Error, "exit init before enter");
    EXPECT(p->terminate(c) == fmi3Error, "terminate in Instantiated");
    EXPECT(p->enter_init(c, fmi3False, 0.0, nan, fmi3False, 0.0) == fmi3Error, "NaN start time accepted");
    EXPECT(p->enter_init(c, fmi3False, 0.0, 1.0, fmi3True, 0.5) == fmi3Error, "stop before start accepted");
    EXPECT(p->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK, "enter init");
    EXPECT(p->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3Error, "enter init twice");
    EXPECT(p->terminate(c) == fmi3Error, "terminate in Initialization Mode (not in FMI 3.0)");
    EXPECT(p->enter_event(c) == fmi3Error, "event mode entered");
    EXPECT(p->enter_step(c) == fmi3Error, "enter step mode (no event mode)");
    EXPECT(p->enter_config(c) == fmi3Error, "configuration mode entered");
    /* Initialization Mode outputs follow the parameters set there */
    x[0] = 1.25;
    EXPECT(p->set_f64(c, &vr_rr0, 1, x, 1) == fmi3OK, "set roll_rate_0");
    EXPECT(p->get_f64(c, &vr_roll_rate, 1, y, 1) == fmi3OK && y[0] == 1.25, "init-mode roll_rate %g != 1.25", y[0]);
    /* an array parameter: all its elements in one call */
    for (k = 0; k < n_modes; k++) chi[k] = 1e-6 * (double)(k + 1);
    EXPECT(p->set_f64(c, &vr_chi0, 1, chi, n_modes) == fmi3OK, "set chi_0");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && memcmp(y, chi, n_modes * sizeof(double)) == 0,
           "init-mode chi does not equal chi_0");
    EXPECT(p->set_f64(c, &vr_chi0, 1, chi, n_modes - 1) == fmi3Error, "nValues one short accepted");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes + 1) == fmi3Error, "nValues one long accepted");
    EXPECT(p->get_f64(c, &inside, 1, y, 1) == fmi3Error, "a reference inside an array accepted");
    EXPECT(p->get_f64(c, &vr_time, 1, y, 1) == fmi3OK && y[0] == 0.0, "time in Initialization Mode");
    EXPECT(p->set_f64(c, &vr_time, 1, x, 1) == fmi3Error, "the independent variable was set");
    EXPECT(p->exit_init(c) == fmi3OK, "exit init");
    /* sets that must fail and store nothing */
    for (k = 0; k < n_V; k++) x[k] = 10.0;
    x[n_V - 1] = nan;
    EXPECT(p->set_f64(c, &vr_V, 1, x, n_V) == fmi3Error, "NaN input accepted");
    x[n_V - 1] = INFINITY;
    EXPECT(p->set_f64(c, &vr_V, 1, x, n_V) == fmi3Error, "Inf input accepted");
    EXPECT(p->get_f64(c, &vr_V, 1, y, n_V) == fmi3OK && y[0] != 10.0, "a refused set stored a value");
    x[0] = 3.0;
    EXPECT(p->set_f64(c, &vr_roll_rate, 1, x, 1) == fmi3Error, "output set");
    EXPECT(p->set_f64(c, &vr_rr0, 1, x, 1) == fmi3Error, "fixed parameter set after initialisation");
    EXPECT(p->set_f64(c, &bad, 1, x, 1) == fmi3Error, "unknown value reference set");
    EXPECT(p->get_f64(c, &bad, 1, x, 1) == fmi3Error, "unknown value reference get");
    EXPECT(p->get_boolean(c, &vr_roll_rate, 1, &b, 1) == fmi3Error, "getBoolean of a Float64");
    EXPECT(p->get_int32(c, &vr_roll_rate, 1, &i, 1) == fmi3Error, "getInt32 of a Float64");
    EXPECT(p->get_f32(c, &vr_roll_rate, 1, &f, 1) == fmi3Error, "getFloat32 of a Float64");
    EXPECT(p->get_f32(c, NULL, 0, NULL, 0) == fmi3OK, "getFloat32 of nothing");
    EXPECT(p->set_f64(c, NULL, 0, NULL, 0) == fmi3OK && p->get_f64(c, NULL, 0, NULL, 0) == fmi3OK,
           "nvr = 0 with NULL");
    EXPECT(p->set_f64(c, NULL, 1, x, 1) == fmi3Error, "NULL vr with nvr = 1");
    EXPECT(p->get_f64(c, &vr_roll_rate, 1, y, 1) == fmi3OK && y[0] == 1.25, "state changed by refused sets");
    /* a mixed set: one bad reference, nothing stored */
    vrs[0] = vr_V;
    vrs[1] = vr_roll_rate;
    for (k = 0; k <= n_V; k++) x[k] = 500.0;
    EXPECT(p->set_f64(c, vrs, 2, x, n_V + 1) == fmi3Error, "mixed set accepted");
    /* steps that must fail and leave the state */
    EXPECT(step(p, c, 0.0, 1e-3) == fmi3OK, "first step");
    EXPECT(p->get_f64(c, &vr_time, 1, y, 1) == fmi3OK && y[0] == 1e-3, "time after a step %g", y[0]);
    EXPECT(p->get_f64(c, &vr_chi, 1, chi, n_modes) == fmi3OK, "get chi");
    EXPECT(step(p, c, 1e-3, 0.0) == fmi3Error, "h = 0");
    EXPECT(step(p, c, 1e-3, -1e-3) == fmi3Error, "h < 0");
    EXPECT(step(p, c, 1e-3, nan) == fmi3Error, "h = NaN");
    EXPECT(step(p, c, 1e-3, INFINITY) == fmi3Error, "h = Inf");
    EXPECT(step(p, c, 0.5, 1e-3) == fmi3Error, "wrong communication point");
    EXPECT(step(p, c, nan, 1e-3) == fmi3Error, "NaN communication point");
    EXPECT(p->do_step(c, 1e-3, 1e-3, fmi3True, NULL, &f2, &f3, &last) == fmi3Error, "NULL eventHandlingNeeded");
    EXPECT(p->do_step(c, 1e-3, 1e-3, fmi3True, &f1, &f2, &f3, NULL) == fmi3Error, "NULL lastSuccessfulTime");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && memcmp(y, chi, n_modes * sizeof(double)) == 0,
           "refused steps changed the state");
    /* a step whose result is not finite: refused, the state kept */
    for (k = 0; k < n_V; k++) x[k] = 1e308;
    EXPECT(p->set_f64(c, &vr_V, 1, x, n_V) == fmi3OK, "set 1e308 V");
    EXPECT(step(p, c, 1e-3, 5.0) == fmi3Error, "non-finite step result accepted");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && memcmp(y, chi, n_modes * sizeof(double)) == 0,
           "non-finite result stored");
    for (k = 0; k < n_V; k++) x[k] = 0.0;
    EXPECT(p->set_f64(c, &vr_V, 1, x, n_V) == fmi3OK, "set 0 V");
    /* FMU state round trip, bit-identical, through serialisation */
    EXPECT(p->get_state(c, &s) == fmi3OK, "get state");
    EXPECT(p->state_size(c, s, &size) == fmi3OK && size > 0, "state size");
    blob = (fmi3Byte *)malloc(size);
    EXPECT(p->serialize(c, s, blob, size) == fmi3OK, "serialize");
    EXPECT(p->serialize(c, s, blob, size - 1) == fmi3Error, "serialize into a short buffer");
    for (k = 0; k < 5; k++) EXPECT(step(p, c, 1e-3 * (double)(1 + k), 1e-3) == fmi3OK, "step");
    EXPECT(p->get_f64(c, &vr_chi, 1, x, n_modes) == fmi3OK, "get");
    EXPECT(p->deserialize(c, blob, size, &s2) == fmi3OK, "deserialize");
    EXPECT(p->deserialize(c, blob, size - 8, &s2) == fmi3Error, "truncated state accepted");
    EXPECT(p->set_state(c, s2) == fmi3OK, "set state");
    for (k = 0; k < 5; k++) EXPECT(step(p, c, 1e-3 * (double)(1 + k), 1e-3) == fmi3OK, "step again");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && memcmp(x, y, n_modes * sizeof(double)) == 0,
           "state round trip not bit-identical (%.17g vs %.17g)", x[0], y[0]);
    blob[0] ^= 0xff;
    EXPECT(p->deserialize(c, blob, size, &s2) == fmi3Error, "corrupt state accepted");
    free(blob);
    EXPECT(p->free_state(c, &s) == fmi3OK && s == NULL, "free state");
    EXPECT(p->free_state(c, &s2) == fmi3OK && s2 == NULL, "free state 2");
    /* terminate: outputs stay readable with their final values */
    EXPECT(p->get_f64(c, &vr_chi, 1, x, n_modes) == fmi3OK, "get before terminate");
    EXPECT(p->terminate(c) == fmi3OK, "terminate");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && memcmp(x, y, n_modes * sizeof(double)) == 0 &&
           y[0] != 0.0, "final value after terminate");
    EXPECT(step(p, c, 6e-3, 1e-3) == fmi3Error, "step after terminate");
    EXPECT(p->set_f64(c, &vr_V, 1, x, n_V) == fmi3Error, "set after terminate");
    /* reset: back to Instantiated, start values */
    EXPECT(p->reset(c) == fmi3OK, "reset");
    EXPECT(p->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK && p->exit_init(c) == fmi3OK,
           "re-initialise");
    EXPECT(p->get_f64(c, &vr_roll_rate, 1, y, 1) == fmi3OK && y[0] == 0.0, "reset did not restore roll_rate_0");
    EXPECT(p->get_f64(c, &vr_chi, 1, y, n_modes) == fmi3OK && y[0] == 0.0, "reset did not restore chi_0");
    p->free_instance(c);
}

static void misuse_controller(Api *k)
{
    fmi3Instance a, b;
    double x[16], y[16];
    fmi3Boolean flag = fmi3False;
    fmi3Int32 nsat = -1;
    size_t j;
    a = start(k, "ca", ctrl_token, ctrl_dir);
    b = start(k, "cb", ctrl_token, ctrl_dir);
    /* the command set in Initialization Mode gives the trim of that command */
    EXPECT(k->get_f64(a, &vr_cV, 1, x, n_V) == fmi3OK, "controller init get");
    y[0] = 3.0;
    EXPECT(k->set_f64(b, &vr_cmd, 1, y, 1) == fmi3OK, "set command");
    EXPECT(k->get_f64(b, &vr_cV, 1, y, n_V) == fmi3OK, "controller init get b");
    for (j = 0; j < n_V; j++)
        EXPECT(fabs(y[j] - 2.0 * x[j]) <= 1e-12 * fabs(x[j]), "init-mode V[%lu] does not follow the command",
               (unsigned long)j + 1);
    EXPECT(k->get_int32(a, &vr_nsat, 1, &nsat, 1) == fmi3OK && nsat == 0, "saturated_steps at start %d", nsat);
    EXPECT(k->set_boolean(b, &vr_flag, 1, &flag, 1) == fmi3OK, "set flag in init");
    EXPECT(k->exit_init(a) == fmi3OK && k->exit_init(b) == fmi3OK, "exit init");
    EXPECT(k->set_boolean(b, &vr_flag, 1, &flag, 1) == fmi3Error, "fixed Boolean set after init");
    EXPECT(k->set_f64(a, &vr_cV, 1, y, n_V) == fmi3Error, "controller output set");
    EXPECT(step(k, a, 0.0, 25e-3) == fmi3Error, "a step outside the served range [0.5, 20] ms accepted");
    /* two instances are independent */
    EXPECT(k->get_f64(a, &vr_cV, 1, y, n_V) == fmi3OK && memcmp(x, y, n_V * sizeof(double)) == 0,
           "instance a changed by b");
    k->free_instance(a);
    k->free_instance(b);
}


/* --- 3. the call sequences FMI 3.0 allows (section 4.2), on either FMU ----------------- */
/* An FMU of the pair: its inputs (set to fixed values before each run) and one output
 * variable of n_out values. */
typedef struct {
    Api *a;
    const char *kind, *token, *dir;
    const fmi3ValueReference *in;
    size_t n_in, nv_in;
    const double *in_value;
    fmi3ValueReference out;
    size_t n_out;
} Fmu;

static fmi3Instance fresh(const Fmu *f, const char *name, int logging)
{
    fmi3Instance c = instantiate(f->a, name, f->token, f->dir, logging);
    EXPECT(c != NULL, "%s: instantiate %s", f->kind, name);
    if (!c) exit(1);
    return c;
}

static void enter(const Fmu *f, fmi3Instance c)
{
    EXPECT(f->a->enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK, "%s: enter init", f->kind);
}

static void initialise(const Fmu *f, fmi3Instance c)
{
    enter(f, c);
    EXPECT(f->a->exit_init(c) == fmi3OK, "%s: exit init", f->kind);
}

/* n steps from t0 on the fixed inputs; the output after them into y (n_out values) */
static void run(const Fmu *f, fmi3Instance c, double t0, int n, double *y)
{
    int s;
    EXPECT(f->a->set_f64(c, f->in, f->n_in, f->in_value, f->nv_in) == fmi3OK, "%s: set inputs", f->kind);
    for (s = 0; s < n; s++) EXPECT(step(f->a, c, t0 + 1e-3 * s, 1e-3) == fmi3OK, "%s: step at %g", f->kind,
                                   t0 + 1e-3 * s);
    EXPECT(f->a->get_f64(c, &f->out, 1, y, f->n_out) == fmi3OK, "%s: get output", f->kind);
}

#define SAME(x, ref, what) EXPECT(memcmp(x, ref, f->n_out * sizeof(double)) == 0, "%s: %s: %.17g, not %.17g as " \
                                  "a fresh instance", f->kind, what, (x)[0], (ref)[0])

static void sequences(const Fmu *f)
{
    const Api *a = f->a;
    const char *all[] = {"logStatusError", "logAll"}, **none = NULL;
    fmi3Instance c, d, e;
    fmi3FMUState s = NULL, s0 = NULL, s2 = NULL;
    fmi3Byte *blob;
    size_t size = 0;
    double ref[16], ref5[16], x[16], y[16];

    if (f->n_out > 16) {
        printf("FAIL: %s output of %lu values\n", f->kind, (unsigned long)f->n_out);
        exit(1);
    }
    c = fresh(f, "ref", 0);
    initialise(f, c);
    run(f, c, 0.0, 3, ref);
    run(f, c, 3e-3, 2, ref5);
    a->free_instance(c);                                    /* Step Mode, no terminate */

    /* free in every state */
    a->free_instance(fresh(f, "free-instantiated", 0));
    c = fresh(f, "free-init", 0);
    enter(f, c);
    a->free_instance(c);                                    /* Initialization Mode */
    c = fresh(f, "free-terminated", 0);
    initialise(f, c);
    EXPECT(a->terminate(c) == fmi3OK, "%s: terminate", f->kind);
    EXPECT(a->get_f64(c, &f->out, 1, y, f->n_out) == fmi3OK, "%s: get after terminate", f->kind);
    a->free_instance(c);
    c = fresh(f, "free-after-refusal", 0);
    EXPECT(step(a, c, 0.0, 1e-3) == fmi3Error, "%s: doStep in Instantiated", f->kind);
    a->free_instance(c);

    /* reset from every state, then initialise again: the fresh instance's results */
    c = fresh(f, "reset", 0);
    EXPECT(a->reset(c) == fmi3OK && a->reset(c) == fmi3OK, "%s: reset in Instantiated, twice", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "reset in Instantiated");
    EXPECT(a->reset(c) == fmi3OK, "%s: reset in Step Mode", f->kind);
    enter(f, c);
    EXPECT(a->set_f64(c, f->in, f->n_in, f->in_value, f->nv_in) == fmi3OK, "set inputs in Initialization Mode");
    EXPECT(a->reset(c) == fmi3OK, "%s: reset in Initialization Mode", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "reset in Step Mode, then in Initialization Mode");
    EXPECT(a->terminate(c) == fmi3OK && a->reset(c) == fmi3OK, "%s: terminate, reset", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "terminate then reset");
    EXPECT(step(a, c, 0.5, 1e-3) == fmi3Error, "%s: a wrong communication point", f->kind);
    EXPECT(a->reset(c) == fmi3OK, "%s: reset after a refused call", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "reset after a refused call");
    EXPECT(a->terminate(c) == fmi3OK, "%s: terminate", f->kind);
    a->free_instance(c);

    /* debug logging: every category, none, on and off while running */
    c = fresh(f, "logging", 1);
    EXPECT(a->debug_logging(c, fmi3True, 0, NULL) == fmi3OK, "%s: setDebugLogging(true, 0, NULL)", f->kind);
    EXPECT(a->debug_logging(c, fmi3True, 2, all) == fmi3OK, "%s: setDebugLogging of both categories", f->kind);
    EXPECT(a->debug_logging(c, fmi3True, 1, none) == fmi3Error, "%s: nCategories = 1 with NULL accepted", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "with debug logging");
    EXPECT(a->debug_logging(c, fmi3False, 0, NULL) == fmi3OK, "%s: setDebugLogging(false)", f->kind);
    run(f, c, 3e-3, 2, x);
    SAME(x, ref5, "debug logging switched off");
    a->free_instance(c);

    /* FMU states: saved in Instantiated and in Step Mode, restored after terminate, after
     * reset and into another instance; a state block reused; deserialised into one */
    c = fresh(f, "state", 0);
    EXPECT(a->get_state(c, &s0) == fmi3OK && s0 != NULL, "%s: getFMUState in Instantiated", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    EXPECT(a->get_state(c, &s) == fmi3OK, "%s: getFMUState", f->kind);
    s2 = s;
    EXPECT(a->get_state(c, &s2) == fmi3OK && s2 == s, "%s: getFMUState into its own block", f->kind);
    run(f, c, 3e-3, 2, x);
    SAME(x, ref5, "after getFMUState");
    EXPECT(a->terminate(c) == fmi3OK && a->set_state(c, s) == fmi3OK, "%s: setFMUState after terminate", f->kind);
    run(f, c, 3e-3, 2, x);
    SAME(x, ref5, "state restored after terminate");
    EXPECT(a->reset(c) == fmi3OK && a->set_state(c, s) == fmi3OK, "%s: setFMUState after reset", f->kind);
    run(f, c, 3e-3, 2, x);
    SAME(x, ref5, "state restored after reset");
    d = fresh(f, "state-other", 0);
    EXPECT(a->set_state(d, s) == fmi3OK, "%s: setFMUState into another instance", f->kind);
    run(f, d, 3e-3, 2, x);
    SAME(x, ref5, "state restored into another instance");
    EXPECT(a->state_size(c, s, &size) == fmi3OK, "%s: state size", f->kind);
    blob = (fmi3Byte *)malloc(size);
    EXPECT(blob && a->serialize(c, s, blob, size) == fmi3OK, "%s: serialize", f->kind);
    s2 = NULL;
    EXPECT(a->deserialize(d, blob, size, &s2) == fmi3OK, "%s: deserialize", f->kind);
    EXPECT(a->deserialize(d, blob, size, &s2) == fmi3OK, "%s: deserialize into an existing state", f->kind);
    free(blob);
    EXPECT(a->set_state(c, s0) == fmi3OK, "%s: setFMUState of a state saved in Instantiated", f->kind);
    initialise(f, c);
    run(f, c, 0.0, 3, x);
    SAME(x, ref, "state of Instantiated restored");
    EXPECT(a->set_state(c, s2) == fmi3OK, "%s: setFMUState of the deserialised state", f->kind);
    run(f, c, 3e-3, 2, x);
    SAME(x, ref5, "deserialised state restored");
    EXPECT(a->free_state(d, &s2) == fmi3OK && s2 == NULL, "%s: free state", f->kind);
    EXPECT(a->free_state(d, &s2) == fmi3OK, "%s: free a NULL state", f->kind);
    EXPECT(a->free_state(c, NULL) == fmi3Error, "%s: freeFMUState(NULL) accepted", f->kind);
    a->free_instance(d);                                    /* states of c still allocated */
    EXPECT(a->free_state(c, &s) == fmi3OK && a->free_state(c, &s0) == fmi3OK, "%s: free states", f->kind);
    a->free_instance(c);

    /* lifetimes that overlap: freed in another order than created */
    c = fresh(f, "first", 0);
    d = fresh(f, "second", 0);
    a->free_instance(c);
    e = fresh(f, "third", 0);
    initialise(f, d);
    initialise(f, e);
    run(f, d, 0.0, 3, x);
    run(f, e, 0.0, 3, y);
    SAME(x, ref, "second instance");
    SAME(y, ref, "third instance");
    a->free_instance(d);
    a->free_instance(e);
    printf("%s: the FMI 3.0 call sequences ran\n", f->kind);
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
        double volts[16], sensed[64];
        size_t j;
        Fmu fp = {&plant, "plant", plant_token, plant_dir, &vr_V, 1, 0, volts, 0, 1};
        Fmu fc = {&ctrl, "controller", ctrl_token, ctrl_dir, p2c_in, 0, 0, sensed, 0, 0};
        for (j = 0; j < n_V; j++) volts[j] = 100.0;
        for (j = 0; j < nv_p2c; j++) sensed[j] = 1e-4 * (double)(j + 1);
        fp.nv_in = n_V;
        fp.out = vr_roll_rate;
        fc.n_in = n_p2c;
        fc.nv_in = nv_p2c;
        fc.out = vr_cV;
        fc.n_out = n_V;
        sequences(&fp);
        sequences(&fc);
    }
    return finish(plant.lib, ctrl.lib);
}
