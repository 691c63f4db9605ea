/* A minimal FMI 2.0 co-simulation host with no Python: dlopen an FMU binary and drive it.
   Built and run by tests/test_fmu_export.py.

   host run    SO GUID STOP STEP VR...           CSV of time and the VRs at every step
   host misuse SO GUID VR_PARAM VR_OUTPUT        wrong call sequences must return fmi2Error
   host two    SO GUID STOP STEP VR_PARAM VALUE VR_OUT
               two interleaved instances (one with VR_PARAM = VALUE) equal separate runs
   host loop   SO GUID N                         N x instantiate/step/state/free (valgrind)
   Exit status 0 on success; failures are printed to stderr. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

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
    void *f = dlsym(lib, name);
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
}

#define CHECK(cond, ...) do { if (!(cond)) { fprintf(stderr, "FAILED: " __VA_ARGS__); \
    fprintf(stderr, " (%s:%d)\n", __FILE__, __LINE__); return 1; } } while (0)

static fmi2Component start(Api *a, const char *guid, const char *name)
{
    fmi2Component c = a->instantiate(name, fmi2CoSimulation, guid, "", &callbacks, fmi2False,
                                     fmi2False);
    if (!c) return NULL;
    if (a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        a->enter_init(c) != fmi2OK || a->exit_init(c) != fmi2OK) {
        a->free_instance(c);
        return NULL;
    }
    return c;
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

static int cmd_misuse(Api *a, const char *guid, int argc, char **argv)
{
    fmi2ValueReference par, out;
    fmi2Component c;
    double v = 1.0;
    int before;
    CHECK(argc == 2, "misuse needs VR_PARAM VR_OUTPUT");
    par = (fmi2ValueReference)atoi(argv[0]);
    out = (fmi2ValueReference)atoi(argv[1]);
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
    CHECK(a->terminate(c) == fmi2OK, "terminate");
    CHECK(a->do_step(c, 0.01, 0.01, fmi2True) == fmi2Error, "doStep after terminate");
    a->free_instance(c);
    printf("misuse ok\n");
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
        fprintf(stderr, "usage: host run|misuse|two|loop SO GUID ...\n");
        return 2;
    }
    lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", argv[2], dlerror());
        return 2;
    }
    load_api(lib, &api);
    if (!strcmp(argv[1], "run")) rc = cmd_run(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "misuse")) rc = cmd_misuse(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "two")) rc = cmd_two(&api, argv[3], argc - 4, argv + 4);
    else if (!strcmp(argv[1], "loop")) rc = cmd_loop(&api, argv[3], argc - 4, argv + 4);
    else { fprintf(stderr, "unknown command %s\n", argv[1]); rc = 2; }
    dlclose(lib);
    return rc;
}
