/* A minimal FMI 2.0 / 3.0 co-simulation host with no Python: load an FMU binary (dlopen, or
   LoadLibrary on Windows: fmu/runtime/sk_dynlib.h) and drive it. Built and run by
   tests/test_fmu_export.py, natively and cross-compiled (Windows under Wine, ARM under QEMU).

   host run     SO GUID STOP STEP VR...          CSV of time and the VRs at every step
   host misuse  SO GUID VR_PARAM VR_OUTPUT OTHER_SO OTHER_GUID
                wrong call sequences, NULL pointers, foreign, damaged and non-finite FMU
                states and an oversized doStep must return fmi2Error (never crash); OTHER is
                another model that blows up (x' = x^2) by t = 2 s
   host misuse3 SO TOKEN VR_OUTPUT OTHER_SO OTHER_TOKEN    the same through FMI 3.0
   host run3    SO TOKEN STOP STEP VR...        run, through FMI 3.0
   host two     SO GUID STOP STEP VR_PARAM VALUE VR_OUT
                two interleaved instances (one with VR_PARAM = VALUE) equal separate runs
   host loop    SO GUID N                        N x instantiate/step/state/free (valgrind)
   HOST_RESOURCES (environment): the fmuResourceLocation of run, two and loop (default "")
   Exit status 0 on success; failures are printed to stderr. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3FunctionTypes.h"
#include "sk_dynlib.h"

static char why[256]; /* why a library did not load */

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2GetDirectionalDerivativeTYPE *directional;
} Api;

static int n_errors_logged;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    if (status == fmi2Error)
        n_errors_logged++;
    if (getenv("HOST_QUIET"))
        return;
    fprintf(stderr, "[%s %s %d] ", name, category, (int)status);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fprintf(stderr, "\n");
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void *load(void *lib, const char *name)
{
    void *f = sk_lib_symbol(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(2);
    }
    return f;
}

static void load_api(void *lib, Api *a)
{
    *(void **)&a->instantiate = load(lib, "fmi2Instantiate");
    *(void **)&a->free_instance = load(lib, "fmi2FreeInstance");
    *(void **)&a->setup = load(lib, "fmi2SetupExperiment");
    *(void **)&a->enter_init = load(lib, "fmi2EnterInitializationMode");
    *(void **)&a->exit_init = load(lib, "fmi2ExitInitializationMode");
    *(void **)&a->terminate = load(lib, "fmi2Terminate");
    *(void **)&a->get_real = load(lib, "fmi2GetReal");
    *(void **)&a->set_real = load(lib, "fmi2SetReal");
    *(void **)&a->do_step = load(lib, "fmi2DoStep");
    *(void **)&a->get_state = load(lib, "fmi2GetFMUstate");
    *(void **)&a->set_state = load(lib, "fmi2SetFMUstate");
    *(void **)&a->free_state = load(lib, "fmi2FreeFMUstate");
    *(void **)&a->state_size = load(lib, "fmi2SerializedFMUstateSize");
    *(void **)&a->serialize = load(lib, "fmi2SerializeFMUstate");
    *(void **)&a->deserialize = load(lib, "fmi2DeSerializeFMUstate");
    *(void **)&a->directional = load(lib, "fmi2GetDirectionalDerivative");
}

#define CHECK(cond, ...) do { if (!(cond)) { fprintf(stderr, "FAILED: " __VA_ARGS__); \
    fprintf(stderr, " (%s:%d)\n", __FILE__, __LINE__); return 1; } } while (0)

static fmi2Component start(Api *a, const char *guid, const char *name)
{
    /* the resource location (a file: URI or a path), for FMUs that nest others */
    const char *resources = getenv("HOST_RESOURCES") ? getenv("HOST_RESOURCES") : "";
    fmi2Component c = a->instantiate(name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                                     fmi2False);
    if (!c) return NULL;
    if (a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        a->enter_init(c) != fmi2OK || a->exit_init(c) != fmi2OK) {
        a->free_instance(c);
        return NULL;
    }
    return c;
}

/* another model's binary, instantiated and initialized */
typedef struct {
    void *lib;
    Api api;
    fmi2Component c;
} Other;

static int open_other(Other *o, const char *so, const char *guid)
{
    o->lib = sk_lib_open(so);
    if (!o->lib) {
        fprintf(stderr, "dlopen %s: %s\n", so, sk_lib_error(why, sizeof why));
        return 1;
    }
    load_api(o->lib, &o->api);
    o->c = start(&o->api, guid, "other");
    return o->c ? 0 : 1;
}

static int cmd_run(Api *a, const char *guid, int argc, char **argv)
{
    double stop = atof(argv[0]), h = atof(argv[1]);
    int n = argc - 2, k, steps = (int)(stop / h + 0.5);
    fmi2ValueReference *vr = calloc((size_t)n, sizeof *vr);
    double *v = calloc((size_t)n, sizeof *v);
    fmi2Component c;
    for (k = 0; k < n; k++) vr[k] = (fmi2ValueReference)atoi(argv[2 + k]);
    c = start(a, guid, "run");
    CHECK(c != NULL, "instantiate/initialize");
    for (k = 0; k <= steps; k++) {
        int j;
        if (k > 0)
            CHECK(a->do_step(c, (k - 1) * h, h, fmi2True) == fmi2OK, "doStep %d", k);
        CHECK(a->get_real(c, vr, (size_t)n, v) == fmi2OK, "getReal");
        printf("%.17g", k * h);
        for (j = 0; j < n; j++) printf(",%.17g", v[j]);
        printf("\n");
    }
    a->terminate(c);
    a->free_instance(c);
    free(vr);
    free(v);
    return 0;
}

/* the instance `c` is in step mode at t = 0.01 s; `other` is another model's instance,
   initialized, that blows up before t = 2 s */
static int misuse_pointers_and_states(Api *a, fmi2Component c, fmi2ValueReference out,
                                      Other *other)
{
    fmi2ValueReference known = out;
    double seed = 1.0, sens = 0.0;
    fmi2FMUstate s = NULL, s2 = NULL, foreign = NULL;
    size_t size = 0, foreign_size = 0;
    fmi2Byte *blob, *bad, *foreign_blob;
    int before = n_errors_logged;
    /* NULL arrays of directional derivatives (counts > 0) */
    CHECK(a->directional(c, NULL, 1, &known, 1, &seed, &sens) == fmi2Error, "dd: NULL unknowns");
    CHECK(a->directional(c, &out, 1, NULL, 1, &seed, &sens) == fmi2Error, "dd: NULL knowns");
    CHECK(a->directional(c, &out, 1, &known, 1, NULL, &sens) == fmi2Error, "dd: NULL seed");
    CHECK(a->directional(c, &out, 1, &known, 1, &seed, NULL) == fmi2Error, "dd: NULL result");
    CHECK(a->get_real(c, NULL, 1, &seed) == fmi2Error, "getReal: NULL value references");
    /* NULL pointers around FMU states */
    CHECK(a->get_state(c, &s) == fmi2OK, "getFMUstate");
    CHECK(a->state_size(c, s, NULL) == fmi2Error, "serializedFMUstateSize: NULL size");
    CHECK(a->state_size(c, NULL, &size) == fmi2Error, "serializedFMUstateSize: NULL state");
    CHECK(a->state_size(c, s, &size) == fmi2OK && size > 0, "serializedFMUstateSize");
    CHECK(a->serialize(c, s, NULL, size) == fmi2Error, "serializeFMUstate: NULL buffer");
    blob = malloc(size);
    bad = malloc(size);
    CHECK(a->serialize(c, s, blob, size - 1) == fmi2Error, "serializeFMUstate: short buffer");
    CHECK(a->serialize(c, s, blob, size) == fmi2OK, "serializeFMUstate");
    CHECK(a->set_state(c, NULL) == fmi2Error, "setFMUstate: NULL");
    CHECK(a->deserialize(c, NULL, size, &s2) == fmi2Error, "deSerialize: NULL blob");
    CHECK(a->deserialize(c, blob, size, NULL) == fmi2Error, "deSerialize: NULL result");
    /* damaged blobs: a valid header with a garbage body, cut short, a flipped bit */
    memcpy(bad, blob, size);
    memset(bad + 32, 0xff, size - 32); /* NaN doubles everywhere after the header */
    CHECK(a->deserialize(c, bad, size, &s2) == fmi2Error && s2 == NULL, "garbage body");
    CHECK(a->deserialize(c, blob, size - 8, &s2) == fmi2Error, "blob cut short");
    memcpy(bad, blob, size);
    bad[size / 2] ^= 1;
    CHECK(a->deserialize(c, bad, size, &s2) == fmi2Error, "one flipped bit");
    CHECK(a->deserialize(c, blob, size, &s2) == fmi2OK, "the intact blob");
    CHECK(a->set_state(c, s2) == fmi2OK, "setFMUstate of the intact blob");
    /* another model's states: in memory (smaller than ours) and serialized */
    CHECK(other->api.get_state(other->c, &foreign) == fmi2OK, "other getFMUstate");
    CHECK(a->set_state(c, foreign) == fmi2Error, "setFMUstate of another model's state");
    CHECK(a->get_state(c, &foreign) == fmi2Error, "getFMUstate into another model's state");
    CHECK(a->free_state(c, &foreign) == fmi2Error, "freeFMUstate of another model's state");
    CHECK(other->api.state_size(other->c, foreign, &foreign_size) == fmi2OK, "other size");
    foreign_blob = malloc(foreign_size);
    CHECK(other->api.serialize(other->c, foreign, foreign_blob, foreign_size) == fmi2OK,
          "other serialize");
    CHECK(a->deserialize(c, foreign_blob, foreign_size, &s2) == fmi2Error,
          "deSerialize another model's blob");
    CHECK(a->state_size(c, foreign, &size) == fmi2Error, "size of another model's state");
    /* a state that holds non-finite values: the other model after it blew up */
    CHECK(other->api.do_step(other->c, 0.0, 2.0, fmi2True) == fmi2Error, "other blows up");
    other->api.free_state(other->c, &foreign);
    CHECK(other->api.get_state(other->c, &foreign) == fmi2OK, "getFMUstate in the error state");
    CHECK(other->api.set_state(other->c, foreign) == fmi2Error, "setFMUstate of inf values");
    other->api.free_state(other->c, &foreign);
    /* a doStep needing more than max_substeps RK4 steps is refused before it starts */
    CHECK(a->do_step(c, 0.01, 9.99e5, fmi2True) == fmi2Error, "doStep of 9.99e5 s");
    CHECK(a->do_step(c, 0.01, 0.01, fmi2True) == fmi2OK, "a correct step still works");
    CHECK(n_errors_logged - before == 23, "each refused call logs why (%d logged)",
          n_errors_logged - before);
    a->free_state(c, &s);
    a->free_state(c, &s2);
    free(blob);
    free(bad);
    free(foreign_blob);
    return 0;
}

static int cmd_misuse(Api *a, const char *guid, int argc, char **argv)
{
    fmi2ValueReference par, out;
    fmi2Component c;
    double v = 1.0;
    int before;
    Other other;
    CHECK(argc == 4, "misuse needs VR_PARAM VR_OUTPUT OTHER_SO OTHER_GUID");
    par = (fmi2ValueReference)atoi(argv[0]);
    out = (fmi2ValueReference)atoi(argv[1]);
    CHECK(open_other(&other, argv[2], argv[3]) == 0, "the other model %s", argv[2]);
    CHECK(a->instantiate("bad", fmi2CoSimulation, "{wrong-guid}", "", &callbacks, fmi2False,
                         fmi2False) == NULL, "a wrong GUID must be refused");
    CHECK(a->instantiate("bad", fmi2ModelExchange, guid, "", &callbacks, fmi2False,
                         fmi2False) == NULL, "model exchange must be refused");
    c = a->instantiate("misuse", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False);
    CHECK(c != NULL, "instantiate");
    before = n_errors_logged;
    CHECK(a->do_step(c, 0.0, 0.01, fmi2True) == fmi2Error, "doStep before initialization");
    CHECK(a->get_real(c, &out, 1, &v) == fmi2Error, "getReal in instantiated state");
    CHECK(a->exit_init(c) == fmi2Error, "exitInitializationMode before enter");
    CHECK(a->terminate(c) == fmi2Error, "terminate before initialization");
    CHECK(n_errors_logged - before == 4, "each refused call logs why (%d logged)",
          n_errors_logged - before);
    CHECK(a->setup(c, fmi2True, NAN, 0.0, fmi2False, 0.0) == fmi2Error, "a NaN tolerance");
    CHECK(a->setup(c, fmi2True, -1.0, 0.0, fmi2False, 0.0) == fmi2Error,
          "a negative tolerance");
    CHECK(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setupExperiment");
    CHECK(a->enter_init(c) == fmi2OK, "enterInitializationMode");
    CHECK(a->enter_init(c) == fmi2Error, "enterInitializationMode twice");
    CHECK(a->set_real(c, &out, 1, &v) == fmi2Error, "setting an output");
    {
        fmi2ValueReference bad = 999999;
        CHECK(a->get_real(c, &bad, 1, &v) == fmi2Error, "unknown value reference");
    }
    CHECK(a->exit_init(c) == fmi2OK, "exitInitializationMode");
    CHECK(a->set_real(c, &par, 1, &v) == fmi2Error, "fixed parameter after initialization");
    CHECK(a->do_step(c, 0.5, 0.01, fmi2True) == fmi2Error, "doStep at the wrong time");
    CHECK(a->do_step(c, 0.0, -0.01, fmi2True) == fmi2Error, "negative step");
    CHECK(a->do_step(c, 0.0, 0.01, fmi2True) == fmi2OK, "a correct step still works");
    CHECK(a->get_real(c, &out, 1, &v) == fmi2OK, "getReal after the step");
    CHECK(misuse_pointers_and_states(a, c, out, &other) == 0, "pointers and FMU states");
    CHECK(a->terminate(c) == fmi2OK, "terminate");
    CHECK(a->do_step(c, 0.01, 0.01, fmi2True) == fmi2Error, "doStep after terminate");
    a->free_instance(c);
    other.api.free_instance(other.c);
    sk_lib_close(other.lib);
    printf("misuse ok\n");
    return 0;
}

/* ---- FMI 3.0 ---- */
static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message)
{
    (void)env;
    if (status == fmi3Error)
        n_errors_logged++;
    if (!getenv("HOST_QUIET"))
        fprintf(stderr, "[fmi3 %s %d] %s\n", category, (int)status, message);
}

typedef struct {
    void *lib;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3DoStepTYPE *do_step;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
    fmi3GetDirectionalDerivativeTYPE *directional;
    fmi3GetNumberOfContinuousStatesTYPE *n_states;
    fmi3Instance c;
} Api3;

static int open3(Api3 *a, const char *so, const char *token, const char *name)
{
    a->lib = sk_lib_open(so);
    if (!a->lib) {
        fprintf(stderr, "dlopen %s: %s\n", so, sk_lib_error(why, sizeof why));
        return 1;
    }
    *(void **)&a->instantiate = load(a->lib, "fmi3InstantiateCoSimulation");
    *(void **)&a->free_instance = load(a->lib, "fmi3FreeInstance");
    *(void **)&a->enter_init = load(a->lib, "fmi3EnterInitializationMode");
    *(void **)&a->exit_init = load(a->lib, "fmi3ExitInitializationMode");
    *(void **)&a->do_step = load(a->lib, "fmi3DoStep");
    *(void **)&a->get_state = load(a->lib, "fmi3GetFMUState");
    *(void **)&a->set_state = load(a->lib, "fmi3SetFMUState");
    *(void **)&a->free_state = load(a->lib, "fmi3FreeFMUState");
    *(void **)&a->state_size = load(a->lib, "fmi3SerializedFMUStateSize");
    *(void **)&a->serialize = load(a->lib, "fmi3SerializeFMUState");
    *(void **)&a->deserialize = load(a->lib, "fmi3DeserializeFMUState");
    *(void **)&a->directional = load(a->lib, "fmi3GetDirectionalDerivative");
    *(void **)&a->n_states = load(a->lib, "fmi3GetNumberOfContinuousStates");
    a->c = a->instantiate(name, token, "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                          NULL, logger3, NULL);
    if (!a->c || a->enter_init(a->c, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK ||
        a->exit_init(a->c) != fmi3OK)
        return 1;
    return 0;
}

static int step3(Api3 *a, double t, double h)
{
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    return a->do_step(a->c, t, h, fmi3True, &event, &terminate, &early, &last);
}

/* host run3 SO TOKEN STOP STEP VR...: as run, through FMI 3.0 */
static int cmd_run3(int argc, char **argv)
{
    Api3 a;
    fmi3GetFloat64TYPE *get;
    fmi3TerminateTYPE *terminate;
    fmi3ValueReference *vr;
    double stop, h, *v;
    int n, k, steps;
    if (argc < 4) {
        fprintf(stderr, "usage: host run3 SO TOKEN STOP STEP VR...\n");
        return 2;
    }
    stop = atof(argv[2]);
    h = atof(argv[3]);
    n = argc - 4;
    steps = (int)(stop / h + 0.5);
    CHECK(open3(&a, argv[0], argv[1], "run3") == 0, "instantiate/initialize %s", argv[0]);
    *(void **)&get = load(a.lib, "fmi3GetFloat64");
    *(void **)&terminate = load(a.lib, "fmi3Terminate");
    vr = calloc((size_t)n, sizeof *vr);
    v = calloc((size_t)n, sizeof *v);
    for (k = 0; k < n; k++) vr[k] = (fmi3ValueReference)atoi(argv[4 + k]);
    for (k = 0; k <= steps; k++) {
        int j;
        if (k > 0)
            CHECK(step3(&a, (k - 1) * h, h) == fmi3OK, "doStep %d", k);
        CHECK(get(a.c, vr, (size_t)n, v, (size_t)n) == fmi3OK, "getFloat64");
        printf("%.17g", k * h);
        for (j = 0; j < n; j++) printf(",%.17g", v[j]);
        printf("\n");
    }
    terminate(a.c);
    a.free_instance(a.c);
    sk_lib_close(a.lib);
    free(vr);
    free(v);
    return 0;
}

static int cmd_misuse3(int argc, char **argv)
{
    Api3 a, other;
    fmi3ValueReference out, known;
    double seed = 1.0, sens = 0.0;
    fmi3FMUState s = NULL, s2 = NULL, foreign = NULL;
    size_t size = 0, foreign_size = 0, n = 0;
    fmi3Byte *blob, *bad, *foreign_blob;
    int before;
    CHECK(argc == 5, "misuse3 needs SO TOKEN VR_OUTPUT OTHER_SO OTHER_TOKEN");
    CHECK(open3(&a, argv[0], argv[1], "misuse3") == 0, "instantiate %s", argv[0]);
    CHECK(open3(&other, argv[3], argv[4], "other3") == 0, "instantiate %s", argv[3]);
    out = known = (fmi3ValueReference)atoi(argv[2]);
    before = n_errors_logged;
    CHECK(step3(&a, 0.0, 0.01) == fmi3OK, "doStep");
    CHECK(a.directional(a.c, NULL, 1, &known, 1, &seed, 1, &sens, 1) == fmi3Error, "dd: NULL");
    CHECK(a.directional(a.c, &out, 1, NULL, 1, &seed, 1, &sens, 1) == fmi3Error, "dd: NULL");
    CHECK(a.directional(a.c, &out, 1, &known, 1, NULL, 1, &sens, 1) == fmi3Error, "dd: NULL");
    CHECK(a.directional(a.c, &out, 1, &known, 1, &seed, 1, NULL, 1) == fmi3Error, "dd: NULL");
    CHECK(a.n_states(a.c, NULL) == fmi3Error, "getNumberOfContinuousStates: NULL");
    CHECK(a.n_states(a.c, &n) == fmi3OK && n > 0, "getNumberOfContinuousStates");
    CHECK(a.get_state(a.c, &s) == fmi3OK, "getFMUState");
    CHECK(a.state_size(a.c, s, NULL) == fmi3Error, "serializedFMUStateSize: NULL size");
    CHECK(a.state_size(a.c, s, &size) == fmi3OK, "serializedFMUStateSize");
    CHECK(a.serialize(a.c, s, NULL, size) == fmi3Error, "serializeFMUState: NULL buffer");
    blob = malloc(size);
    bad = malloc(size);
    CHECK(a.serialize(a.c, s, blob, size) == fmi3OK, "serializeFMUState");
    memcpy(bad, blob, size);
    memset(bad + 32, 0xff, size - 32);
    CHECK(a.deserialize(a.c, bad, size, &s2) == fmi3Error && s2 == NULL, "garbage body");
    CHECK(a.deserialize(a.c, blob, size, &s2) == fmi3OK, "the intact blob");
    CHECK(a.set_state(a.c, s2) == fmi3OK, "setFMUState");
    CHECK(other.get_state(other.c, &foreign) == fmi3OK, "other getFMUState");
    CHECK(a.set_state(a.c, foreign) == fmi3Error, "setFMUState of another model's state");
    CHECK(other.state_size(other.c, foreign, &foreign_size) == fmi3OK, "other size");
    foreign_blob = malloc(foreign_size);
    CHECK(other.serialize(other.c, foreign, foreign_blob, foreign_size) == fmi3OK, "serialize");
    CHECK(a.deserialize(a.c, foreign_blob, foreign_size, &s2) == fmi3Error, "foreign blob");
    CHECK(step3(&other, 0.0, 2.0) == fmi3Error, "the other model blows up");
    other.free_state(other.c, &foreign);
    CHECK(other.get_state(other.c, &foreign) == fmi3OK, "getFMUState in the error state");
    CHECK(other.set_state(other.c, foreign) == fmi3Error, "setFMUState of inf values");
    CHECK(step3(&a, 0.01, 9.99e5) == fmi3Error, "doStep of 9.99e5 s");
    CHECK(step3(&a, 0.01, 0.01) == fmi3OK, "a correct step still works");
    CHECK(n_errors_logged - before == 13, "each refused call logs why (%d logged)",
          n_errors_logged - before);
    other.free_state(other.c, &foreign);
    a.free_state(a.c, &s);
    a.free_state(a.c, &s2);
    a.free_instance(a.c);
    other.free_instance(other.c);
    sk_lib_close(a.lib);
    sk_lib_close(other.lib);
    free(blob);
    free(bad);
    free(foreign_blob);
    printf("misuse3 ok\n");
    return 0;
}

static int run_alone(Api *a, const char *guid, fmi2ValueReference par, double value, int set,
                     fmi2ValueReference out, int steps, double h, double *trace)
{
    fmi2Component c = a->instantiate("alone", fmi2CoSimulation, guid, "", &callbacks, fmi2False,
                                     fmi2False);
    int k;
    CHECK(c != NULL, "instantiate");
    if (set) CHECK(a->set_real(c, &par, 1, &value) == fmi2OK, "set parameter");
    a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    a->enter_init(c);
    a->exit_init(c);
    for (k = 0; k < steps; k++) {
        CHECK(a->do_step(c, k * h, h, fmi2True) == fmi2OK, "doStep");
        a->get_real(c, &out, 1, &trace[k]);
    }
    a->free_instance(c);
    return 0;
}

static int cmd_two(Api *a, const char *guid, int argc, char **argv)
{
    double stop, h, value;
    fmi2ValueReference par, out;
    int steps, k;
    double *alone1, *alone2;
    fmi2Component c1, c2;
    CHECK(argc == 5, "two needs STOP STEP VR_PARAM VALUE VR_OUT");
    stop = atof(argv[0]); h = atof(argv[1]); par = (fmi2ValueReference)atoi(argv[2]);
    value = atof(argv[3]); out = (fmi2ValueReference)atoi(argv[4]);
    steps = (int)(stop / h + 0.5);
    alone1 = calloc((size_t)steps, sizeof(double));
    alone2 = calloc((size_t)steps, sizeof(double));
    if (run_alone(a, guid, par, value, 0, out, steps, h, alone1) ||
        run_alone(a, guid, par, value, 1, out, steps, h, alone2))
        return 1;
    c1 = a->instantiate("one", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False);
    c2 = a->instantiate("two", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False);
    CHECK(c1 && c2, "two instances");
    CHECK(a->set_real(c2, &par, 1, &value) == fmi2OK, "set parameter of the second");
    a->setup(c1, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    a->setup(c2, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    a->enter_init(c1); a->enter_init(c2);
    a->exit_init(c2); a->exit_init(c1);
    for (k = 0; k < steps; k++) {
        double v1, v2;
        CHECK(a->do_step(c2, k * h, h, fmi2True) == fmi2OK, "doStep two");
        CHECK(a->do_step(c1, k * h, h, fmi2True) == fmi2OK, "doStep one");
        a->get_real(c1, &out, 1, &v1);
        a->get_real(c2, &out, 1, &v2);
        CHECK(v1 == alone1[k] && v2 == alone2[k], "step %d: interleaved %.17g %.17g, alone "
              "%.17g %.17g", k, v1, v2, alone1[k], alone2[k]);
    }
    a->free_instance(c1);
    a->free_instance(c2);
    printf("two ok %.17g %.17g\n", alone1[steps - 1], alone2[steps - 1]);
    free(alone1);
    free(alone2);
    return 0;
}

static int cmd_loop(Api *a, const char *guid, int argc, char **argv)
{
    int n, i, k;
    CHECK(argc == 1, "loop needs N");
    n = atoi(argv[0]);
    for (i = 0; i < n; i++) {
        fmi2Component c = start(a, guid, "loop");
        fmi2FMUstate s = NULL, s2 = NULL;
        size_t size;
        fmi2Byte *buf;
        CHECK(c != NULL, "instantiate %d", i);
        for (k = 0; k < 5; k++)
            CHECK(a->do_step(c, k * 1e-3, 1e-3, fmi2True) == fmi2OK, "doStep");
        CHECK(a->get_state(c, &s) == fmi2OK, "getFMUstate");
        CHECK(a->state_size(c, s, &size) == fmi2OK, "size");
        buf = malloc(size);
        CHECK(a->serialize(c, s, buf, size) == fmi2OK, "serialize");
        CHECK(a->deserialize(c, buf, size, &s2) == fmi2OK, "deserialize");
        CHECK(a->do_step(c, 5e-3, 1e-3, fmi2True) == fmi2OK, "doStep");
        CHECK(a->set_state(c, s2) == fmi2OK, "setFMUstate");
        CHECK(a->do_step(c, 5e-3, 1e-3, fmi2True) == fmi2OK, "doStep after restore");
        a->free_state(c, &s);
        a->free_state(c, &s2);
        free(buf);
        a->terminate(c);
        a->free_instance(c);
    }
    printf("loop ok %d\n", n);
    return 0;
}

int main(int argc, char **argv)
{
    void *lib;
    Api api;
    int rc;
    if (argc < 4) {
        fprintf(stderr, "usage: host run|run3|misuse|misuse3|two|loop SO GUID ...\n");
        return 2;
    }
    if (!strcmp(argv[1], "misuse3"))
        return cmd_misuse3(argc - 2, argv + 2);
    if (!strcmp(argv[1], "run3"))
        return cmd_run3(argc - 2, argv + 2);
    lib = sk_lib_open(argv[2]);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", argv[2], sk_lib_error(why, sizeof why));
        return 2;
    }
    load_api(lib, &api);
    if (!strcmp(argv[1], "run")) rc = cmd_run(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "misuse")) rc = cmd_misuse(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "two")) rc = cmd_two(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "loop")) rc = cmd_loop(&api, argv[3], argc - 4, argv + 4);
    else { fprintf(stderr, "unknown command %s\n", argv[1]); rc = 2; }
    sk_lib_close(lib);
    return rc;
}
