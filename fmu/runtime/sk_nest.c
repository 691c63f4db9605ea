/* skidsteer-cosim runtime: external FMI 2.0 co-simulation FMUs nested in a model.

   Each nested FMU lives, extracted, in <resource root>/<instance>/ (modelDescription.xml,
   binaries/<platform>/<id>.so, resources/). Its binary is loaded with dlopen/dlsym, it is
   instantiated with a logger that forwards its messages to ours, and the generated
   sk_mixed_outputs / sk_mixed_step drive it as cosim.engines.CosimEngine drives an
   fmu.importer.FMUComponent: inputs written (ours -> FMU units) before every evaluation and
   step, exitInitializationMode before the first step, one fmi2DoStep per macro step.
   Status handling: Warning is logged and the run goes on; Discard, Error and Fatal make the
   calling function return SK_NESTED with m->msg naming the nested instance, the call and the
   time. The same file serves the exported FMU (fmi2_cs.c) and the compiled engine
   (sk_engine.c). Needs libc (dlopen is part of glibc >= 2.34) and libm. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "sk_runtime.h"

#if SK_NFMU > 0

#define NEST_RING 8

typedef struct SkNest SkNest;

typedef struct {
    SkNest *owner;
    int index;
    void *lib;
    fmi2Component c;
    int phase;                   /* 0 instantiated, 1 initialization, 2 stepping, 3 error, 4 fatal */
    fmi2CallbackFunctions cb;
    char last[256];              /* the FMU's latest log message */
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetDebugLoggingTYPE *set_debug_logging;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2DoStepTYPE *do_step;
} Nested;

struct SkNest {
    SkNestLogger logger;
    void *env;
    int logging_on;
    int warnings;
    int ring_next, ring_count;
    char ring[NEST_RING][320];
    char joined[NEST_RING * 322];
    char root[2048];             /* resource root folder (a path, not a URI) */
    int substeps[SK_DIM(SK_NCOMP)];
    Nested f[SK_NFMU];
};

static const char *status_text(int s)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return s >= 0 && s <= 5 ? names[s] : "an illegal status";
}

/* every message from or about a nested FMU: kept (latest NEST_RING) and passed on */
static void say(SkNest *n, int status, const char *category, const char *text)
{
    snprintf(n->ring[n->ring_next], sizeof n->ring[0], "[%s] %s", status_text(status), text);
    n->ring_next = (n->ring_next + 1) % NEST_RING;
    if (n->ring_count < NEST_RING)
        n->ring_count++;
    if (n->logger)
        n->logger(n->env, status, category, text);
}

static void nested_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                          fmi2String category, fmi2String message, ...)
{
    Nested *f = (Nested *)env;
    char text[256], line[320];
    va_list ap;
    if (!f || !f->owner)
        return;
    va_start(ap, message);
    if (message)
        vsnprintf(text, sizeof text, message, ap);
    else
        text[0] = '\0';
    va_end(ap);
    snprintf(f->last, sizeof f->last, "%s", text);
    snprintf(line, sizeof line, "nested %s: %s", instance ? instance : sk_nest_info[f->index].instance,
             text);
    say(f->owner, (int)status, category ? category : "", line);
}

static void *nest_calloc(size_t n, size_t size) { return calloc(n, size); }
static void nest_free(void *p) { free(p); }

/* the status of a call on nested FMU f: Warning logged, Discard/Error/Fatal -> SK_NESTED */
static int check(SkModel *m, Nested *f, const char *call, fmi2Status status, double t)
{
    const SkNestInfo *info = &sk_nest_info[f->index];
    char line[320];
    if (status == fmi2OK)
        return SK_OK;
    if (status == fmi2Warning) {
        f->owner->warnings++;
        snprintf(line, sizeof line, "nested FMU %s (%s): %s returned Warning at t = %.9g s%s%s",
                 info->instance, info->file, call, t, f->last[0] ? ": " : "", f->last);
        say(f->owner, fmi2Warning, "logStatusWarning", line);
        return SK_OK;
    }
    f->phase = status == fmi2Fatal ? 4 : 3;
    snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): %s returned %s at t = %.9g s%s%s",
             info->instance, info->file, call, status_text((int)status), t,
             f->last[0] ? "; its log: " : "", f->last);
    m->fail_kind = SK_FAIL_NESTED;
    m->fail_index = f->index;
    m->fail_time = t;
    return SK_NESTED;
}

static int nest_error(SkModel *m, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(m->msg, sizeof m->msg, fmt, ap);
    va_end(ap);
    return SK_ERROR;
}

/* "file:///a%20b/res" -> "/a b/res"; a plain path is taken as it is */
static int uri_to_path(const char *uri, char *out, size_t size)
{
    const char *p = uri;
    size_t k = 0;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0)
            p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    for (; *p && k + 1 < size; p++) {
        if (*p == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[k++] = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            out[k++] = *p;
        }
    }
    out[k] = '\0';
    while (k > 1 && out[k - 1] == '/')
        out[--k] = '\0';
    return *p == '\0' ? SK_OK : SK_ERROR;
}

static void path_to_uri(const char *path, char *out, size_t size)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t k = 0;
    int n = snprintf(out, size, "file://");
    k = n > 0 ? (size_t)n : 0;
    for (const char *p = path; *p && k + 4 < size; p++) {
        unsigned char c = (unsigned char)*p;
        if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
            strchr("/-._~", c)) {
            out[k++] = (char)c;
        } else {
            out[k++] = '%';
            out[k++] = hex[c >> 4];
            out[k++] = hex[c & 15];
        }
    }
    out[k] = '\0';
}

static void *symbol(SkModel *m, Nested *f, const char *name, int *missing)
{
    void *p = dlsym(f->lib, name);
    if (!p && !*missing) {
        *missing = 1;
        nest_error(m, "nested FMU %s (%s): its binary has no function %s",
                   sk_nest_info[f->index].instance, sk_nest_info[f->index].file, name);
    }
    return p;
}

#define LOAD(field, name) memcpy(&f->field, (void *[]){symbol(m, f, name, &missing)}, sizeof(void *))

static int open_one(SkModel *m, SkNest *n, int k)
{
    const SkNestInfo *info = &sk_nest_info[k];
    Nested *f = &n->f[k];
    char lib[2304], res[2400], uri[4096];
    int missing = 0;
    f->owner = n;
    f->index = k;
    snprintf(lib, sizeof lib, "%s/%s/%s", n->root, info->instance, info->library);
    f->lib = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib)
        return nest_error(m, "nested FMU %s (%s): cannot load %s: %s", info->instance,
                          info->file, lib, dlerror());
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(set_debug_logging, "fmi2SetDebugLogging");
    LOAD(setup_experiment, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(reset, "fmi2Reset");
    LOAD(get_real, "fmi2GetReal");
    LOAD(set_real, "fmi2SetReal");
    LOAD(get_integer, "fmi2GetInteger");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(get_boolean, "fmi2GetBoolean");
    LOAD(set_boolean, "fmi2SetBoolean");
    LOAD(do_step, "fmi2DoStep");
    if (missing)
        return SK_ERROR;
    f->cb.logger = nested_logger;
    f->cb.allocateMemory = nest_calloc;
    f->cb.freeMemory = nest_free;
    f->cb.stepFinished = NULL;
    f->cb.componentEnvironment = f;
    snprintf(res, sizeof res, "%s/%s/resources", n->root, info->instance);
    path_to_uri(res, uri, sizeof uri);
    f->c = f->instantiate(info->instance, fmi2CoSimulation, info->guid, uri, &f->cb, fmi2False,
                          n->logging_on ? fmi2True : fmi2False);
    if (!f->c)
        return nest_error(m, "nested FMU %s (%s): fmi2Instantiate failed%s%s", info->instance,
                          info->file, f->last[0] ? ": " : "", f->last);
    f->phase = 0;
    return SK_OK;
}

int sk_nest_open(SkModel *m, const char *resource_location, SkNestLogger logger, void *env,
                 int logging_on)
{
    SkNest *n;
    int k, status;
    if (m->nest)
        sk_nest_close(m);
    if (!resource_location || !resource_location[0])
        return nest_error(m, "%s nests %d FMU(s) but no resource location was given (the "
                          "nested FMUs are under resources/)", SK_MODEL_NAME, SK_NFMU);
    n = (SkNest *)calloc(1, sizeof *n);
    if (!n)
        return nest_error(m, "out of memory for the nested FMUs");
    n->logger = logger;
    n->env = env;
    n->logging_on = logging_on;
    if (uri_to_path(resource_location, n->root, sizeof n->root) != SK_OK) {
        free(n);
        return nest_error(m, "resource location %s is too long", resource_location);
    }
    m->nest = n;
    for (k = 0; k < SK_NFMU; k++) {
        status = open_one(m, n, k);
        if (status != SK_OK) {
            sk_nest_close(m);
            return status;
        }
    }
    return SK_OK;
}

void sk_nest_close(SkModel *m)
{
    SkNest *n = (SkNest *)m->nest;
    int k;
    if (!n)
        return;
    for (k = 0; k < SK_NFMU; k++) {
        Nested *f = &n->f[k];
        if (f->c && f->free_instance) {
            if (f->phase == 1 || f->phase == 2)
                f->terminate(f->c);
            f->free_instance(f->c);
        }
        f->c = NULL;
        if (f->lib)
            dlclose(f->lib);
        f->lib = NULL;
    }
    free(n);
    m->nest = NULL;
}

static SkNest *nest_of(SkModel *m)
{
    if (!m->nest)
        nest_error(m, "%s: the nested FMUs are not loaded", SK_MODEL_NAME);
    return (SkNest *)m->nest;
}

static int usable(SkModel *m, Nested *f, const char *call, double t)
{
    const SkNestInfo *info = &sk_nest_info[f->index];
    if (f->phase >= 3) {
        snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): %s at t = %.9g s not possible: "
                 "it failed earlier", info->instance, info->file, call, t);
        m->fail_kind = SK_FAIL_NESTED;
        m->fail_index = f->index;
        m->fail_time = t;
        return SK_NESTED;
    }
    return SK_OK;
}

/* Reset (if used), start values, setupExperiment and enterInitializationMode of every FMU. */
int sk_nest_begin(SkModel *m, double start_time)
{
    SkNest *n = nest_of(m);
    int k, i, status;
    if (!n)
        return SK_ERROR;
    for (k = 0; k < SK_NFMU; k++) {
        Nested *f = &n->f[k];
        const SkNestInfo *info = &sk_nest_info[k];
        if (f->phase == 4) {
            snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s) reported Fatal earlier",
                     info->instance, info->file);
            return SK_NESTED;
        }
        f->last[0] = '\0';
        if (f->phase != 0) {
            if ((status = check(m, f, "fmi2Reset", f->reset(f->c), start_time)) != SK_OK)
                return status;
            f->phase = 0;
        }
        for (i = 0; i < info->n_start; i++) {
            const SkNestStart *s = &info->start[i];
            fmi2Status st;
            if (s->type == SK_NEST_REAL) {
                fmi2Real v = s->value;
                st = f->set_real(f->c, &s->vr, 1, &v);
            } else if (s->type == SK_NEST_INTEGER) {
                fmi2Integer v = (fmi2Integer)s->value;
                st = f->set_integer(f->c, &s->vr, 1, &v);
            } else {
                fmi2Boolean v = s->value != 0.0 ? fmi2True : fmi2False;
                st = f->set_boolean(f->c, &s->vr, 1, &v);
            }
            if ((status = check(m, f, "fmi2Set (start value)", st, start_time)) != SK_OK)
                return status;
        }
        if ((status = check(m, f, "fmi2SetupExperiment",
                            f->setup_experiment(f->c, fmi2False, 0.0, start_time, fmi2False, 0.0),
                            start_time)) != SK_OK)
            return status;
        if ((status = check(m, f, "fmi2EnterInitializationMode", f->enter_init(f->c),
                            start_time)) != SK_OK)
            return status;
        f->phase = 1;
    }
    return SK_OK;
}

int sk_nest_reset(SkModel *m)
{
    SkNest *n = (SkNest *)m->nest;
    int k, status;
    if (!n)
        return SK_OK;
    for (k = 0; k < SK_NFMU; k++) {
        Nested *f = &n->f[k];
        if (f->phase == 0)
            continue;
        if (f->phase == 4) {
            snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s) reported Fatal and cannot be "
                     "reset", sk_nest_info[k].instance, sk_nest_info[k].file);
            return SK_NESTED;
        }
        if ((status = check(m, f, "fmi2Reset", f->reset(f->c), m->time)) != SK_OK)
            return status;
        f->phase = 0;
    }
    return SK_OK;
}

void sk_nest_terminate(SkModel *m)
{
    SkNest *n = (SkNest *)m->nest;
    int k;
    if (!n)
        return;
    for (k = 0; k < SK_NFMU; k++) {
        Nested *f = &n->f[k];
        if (f->phase == 1 || f->phase == 2) {
            if (check(m, f, "fmi2Terminate", f->terminate(f->c), m->time) == SK_OK)
                f->phase = 0 + 5; /* terminated: only reset or free from here */
        }
    }
}

/* our U -> the FMU's inputs, in the FMU's units (Integer rounded, Boolean: nonzero) */
int sk_nest_write(SkModel *m, int k, double t)
{
    SkNest *n = nest_of(m);
    const SkNestInfo *info = &sk_nest_info[k];
    Nested *f;
    int i, status;
    if (!n)
        return SK_ERROR;
    f = &n->f[k];
    if ((status = usable(m, f, "setting inputs", t)) != SK_OK)
        return status;
    for (i = 0; i < info->n_in; i++) {
        const SkNestVar *v = &info->in[i];
        double x = m->U[v->index];
        fmi2Status st;
        if (!isfinite(x)) {
            snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): input %s is %g at t = %.9g s",
                     info->instance, info->file, v->name, x, t);
            m->fail_kind = SK_FAIL_NESTED;
            m->fail_index = k;
            m->fail_time = t;
            return SK_NESTED;
        }
        x = (x - v->offset) / v->scale;
        if (v->type == SK_NEST_REAL) {
            fmi2Real r = x;
            st = f->set_real(f->c, &v->vr, 1, &r);
        } else if (v->type == SK_NEST_INTEGER) {
            fmi2Integer r = (fmi2Integer)nearbyint(x);
            st = f->set_integer(f->c, &v->vr, 1, &r);
        } else {
            fmi2Boolean r = x != 0.0 ? fmi2True : fmi2False;
            st = f->set_boolean(f->c, &v->vr, 1, &r);
        }
        if ((status = check(m, f, v->type == SK_NEST_REAL ? "fmi2SetReal" :
                            v->type == SK_NEST_INTEGER ? "fmi2SetInteger" : "fmi2SetBoolean",
                            st, t)) != SK_OK)
            return status;
    }
    return SK_OK;
}

/* the FMU's outputs ``which`` (indices into info->out; all if which is NULL) -> our Y */
int sk_nest_read(SkModel *m, int k, double t, const int *which, int count)
{
    SkNest *n = nest_of(m);
    const SkNestInfo *info = &sk_nest_info[k];
    Nested *f;
    int j, status;
    if (!n)
        return SK_ERROR;
    f = &n->f[k];
    if ((status = usable(m, f, "reading outputs", t)) != SK_OK)
        return status;
    if (!which)
        count = info->n_out;
    for (j = 0; j < count; j++) {
        const SkNestVar *v = &info->out[which ? which[j] : j];
        double x;
        fmi2Status st;
        if (v->type == SK_NEST_REAL) {
            fmi2Real r = 0.0;
            st = f->get_real(f->c, &v->vr, 1, &r);
            x = r;
        } else if (v->type == SK_NEST_INTEGER) {
            fmi2Integer r = 0;
            st = f->get_integer(f->c, &v->vr, 1, &r);
            x = (double)r;
        } else {
            fmi2Boolean r = fmi2False;
            st = f->get_boolean(f->c, &v->vr, 1, &r);
            x = r ? 1.0 : 0.0;
        }
        if ((status = check(m, f, v->type == SK_NEST_REAL ? "fmi2GetReal" :
                            v->type == SK_NEST_INTEGER ? "fmi2GetInteger" : "fmi2GetBoolean",
                            st, t)) != SK_OK)
            return status;
        m->Y[v->index] = v->scale * x + v->offset;
    }
    return SK_OK;
}

/* one macro step of FMU k from t over h, its inputs written just before */
int sk_nest_step(SkModel *m, int k, double t, double h)
{
    SkNest *n = nest_of(m);
    Nested *f;
    int status;
    if (!n)
        return SK_ERROR;
    f = &n->f[k];
    if ((status = usable(m, f, "fmi2DoStep", t)) != SK_OK)
        return status;
    if (f->phase == 1) {
        if ((status = sk_nest_write(m, k, t)) != SK_OK)
            return status;
        if ((status = check(m, f, "fmi2ExitInitializationMode", f->exit_init(f->c), t)) != SK_OK)
            return status;
        f->phase = 2;
    }
    if (f->phase != 2) {
        snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): fmi2DoStep at t = %.9g s but it is "
                 "not initialized", sk_nest_info[k].instance, sk_nest_info[k].file, t);
        return SK_NESTED;
    }
    if ((status = sk_nest_write(m, k, t)) != SK_OK)
        return status;
    return check(m, f, "fmi2DoStep", f->do_step(f->c, t, h, fmi2True), t);
}

int sk_nest_substeps(SkModel *m, int component, int n)
{
    SkNest *s = (SkNest *)m->nest;
    return s && s->substeps[component] > 0 ? s->substeps[component] : n;
}

void sk_nest_set_substeps(SkModel *m, int component, int n)
{
    SkNest *s = (SkNest *)m->nest;
    if (s && component >= 0 && component < SK_NCOMP)
        s->substeps[component] = n;
}

/* the latest messages (oldest first) and the number of Warnings since open */
const char *sk_nest_log(SkModel *m, int *warnings)
{
    SkNest *n = (SkNest *)m->nest;
    size_t k = 0;
    int i;
    if (!n) {
        *warnings = 0;
        return "";
    }
    n->joined[0] = '\0';
    for (i = 0; i < n->ring_count; i++) {
        int j = (n->ring_next - n->ring_count + i + NEST_RING) % NEST_RING;
        int w = snprintf(n->joined + k, sizeof n->joined - k, "%s%s", i ? "\n" : "", n->ring[j]);
        if (w < 0 || (size_t)w >= sizeof n->joined - k)
            break;
        k += (size_t)w;
    }
    *warnings = n->warnings;
    return n->joined;
}

/* classical RK4 with the inputs u held, n equal steps: the operation order of
   cosim.component.rk4_step, as BlockComponent.do_step uses it */
void sk_rk4_held(SkDerivFn f, double t, double h, int n, double *x, int nx, const double *u,
                 const double *p, SkModel *w)
{
    double *k1 = w->k1, *k2 = w->k2, *k3 = w->k3, *k4 = w->k4, *xs = w->xs;
    double dt = h / n;
    int i, k;
    for (k = 0; k < n; k++) {
        double tk = t + k * dt;
        f(tk, x, u, p, k1);
        for (i = 0; i < nx; i++) xs[i] = x[i] + dt / 2 * k1[i];
        f(tk + dt / 2, xs, u, p, k2);
        for (i = 0; i < nx; i++) xs[i] = x[i] + dt / 2 * k2[i];
        f(tk + dt / 2, xs, u, p, k3);
        for (i = 0; i < nx; i++) xs[i] = x[i] + dt * k3[i];
        f(tk + dt, xs, u, p, k4);
        for (i = 0; i < nx; i++) x[i] = x[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
}

#else
/* the model nests no FMU: nothing here (ISO C wants a declaration in every file) */
typedef int sk_nest_unused;
#endif
