/* skidsteer-cosim runtime: external FMI 2.0 / 3.0 co-simulation FMUs nested in a model.

   Each nested FMU lives, extracted, in <resource root>/<instance>/ (modelDescription.xml,
   binaries/<platform>/<id>.so or .dll, resources/). Its binary is loaded with dlopen/dlsym
   or LoadLibrary/GetProcAddress (sk_dynlib.h: the platform folder is the one this binary is
   compiled for, so Windows and ARM binaries of the same source find theirs), it is
   instantiated with a logger that forwards its messages to ours, and the generated
   sk_mixed_outputs / sk_mixed_step (the plan of cosim.plan, translated by fmu.nesting) drive
   it as cosim.engines.CosimEngine drives an fmu.importer.FMUComponent: inputs written (ours -> FMU units) before every evaluation and
   step, exitInitializationMode before the first step, one fmi2DoStep / fmi3DoStep per
   macro step (an FMI 3.0 terminateSimulation or early return is an error).
   Status handling: Warning is logged and the run goes on; Discard, Error and Fatal make the
   calling function return SK_NESTED with m->msg naming the nested instance, the call and the
   time. The same file serves the exported FMU (fmi2_cs.c) and the compiled engine
   (sk_engine.c). Needs libc (dlopen is part of glibc >= 2.34) and libm; on Windows KERNEL32. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"
#include "sk_runtime.h"

#if SK_NFMU > 0
#include "sk_dynlib.h"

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
    /* FMI 3.0 */
    fmi3Instance c3;
    fmi3InstantiateCoSimulationTYPE *instantiate3;
    fmi3FreeInstanceTYPE *free_instance3;
    fmi3EnterInitializationModeTYPE *enter_init3;
    fmi3ExitInitializationModeTYPE *exit_init3;
    fmi3TerminateTYPE *terminate3;
    fmi3ResetTYPE *reset3;
    fmi3GetFloat64TYPE *get_f64; fmi3SetFloat64TYPE *set_f64;
    fmi3GetFloat32TYPE *get_f32; fmi3SetFloat32TYPE *set_f32;
    fmi3GetInt8TYPE *get_i8; fmi3SetInt8TYPE *set_i8;
    fmi3GetUInt8TYPE *get_u8; fmi3SetUInt8TYPE *set_u8;
    fmi3GetInt16TYPE *get_i16; fmi3SetInt16TYPE *set_i16;
    fmi3GetUInt16TYPE *get_u16; fmi3SetUInt16TYPE *set_u16;
    fmi3GetInt32TYPE *get_i32; fmi3SetInt32TYPE *set_i32;
    fmi3GetUInt32TYPE *get_u32; fmi3SetUInt32TYPE *set_u32;
    fmi3GetInt64TYPE *get_i64; fmi3SetInt64TYPE *set_i64;
    fmi3GetUInt64TYPE *get_u64; fmi3SetUInt64TYPE *set_u64;
    fmi3GetBooleanTYPE *get_b3; fmi3SetBooleanTYPE *set_b3;
    fmi3DoStepTYPE *do_step3;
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

static void nested_logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                           fmi3String message)
{
    Nested *f = (Nested *)env;
    char line[320];
    if (!f || !f->owner)
        return;
    snprintf(f->last, sizeof f->last, "%s", message ? message : "");
    snprintf(line, sizeof line, "nested %s: %s", sk_nest_info[f->index].instance, f->last);
    say(f->owner, (int)status, category ? category : "", line);
}

static void *nest_calloc(size_t n, size_t size) { return calloc(n, size); }
static void nest_free(void *p) { free(p); }

/* the status of a call on nested FMU f: Warning logged, Discard/Error/Fatal -> SK_NESTED */
static int check(SkModel *m, Nested *f, const char *call, int status, double t)
{
    const SkNestInfo *info = &sk_nest_info[f->index];
    char line[320];
    if (status == 0) /* fmi2OK, fmi3OK */
        return SK_OK;
    if (status == 1) { /* Warning */
        f->owner->warnings++;
        snprintf(line, sizeof line, "nested FMU %s (%s): %s returned Warning at t = %.9g s%s%s",
                 info->instance, info->file, call, t, f->last[0] ? ": " : "", f->last);
        say(f->owner, fmi2Warning, "logStatusWarning", line);
        return SK_OK;
    }
    f->phase = status == 4 ? 4 : 3; /* Fatal : Discard, Error */
    snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): %s returned %s at t = %.9g s%s%s",
             info->instance, info->file, call, status_text(status), t,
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
#if defined(_WIN32)
    /* file:///C:/dir -> C:/dir */
    if (out[0] == '/' && out[1] && out[2] == ':')
        memmove(out, out + 1, strlen(out));
#endif
    return *p == '\0' ? SK_OK : SK_ERROR;
}

static void path_to_uri(const char *path, char *out, size_t size)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t k = 0;
    /* a path with a drive (C:/dir, Windows) gets the third slash of file:///C:/dir */
    int n = snprintf(out, size, path[0] && path[1] == ':' ? "file:///" : "file://");
    k = n > 0 ? (size_t)n : 0;
    for (const char *p = path; *p && k + 4 < size; p++) {
        unsigned char c = (unsigned char)(*p == '\\' ? '/' : *p);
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
    void *p = sk_lib_symbol(f->lib, name);
    if (!p && !*missing) {
        *missing = 1;
        nest_error(m, "nested FMU %s (%s): its binary has no function %s",
                   sk_nest_info[f->index].instance, sk_nest_info[f->index].file, name);
    }
    return p;
}

#define LOAD(field, name) memcpy(&f->field, (void *[]){symbol(m, f, name, &missing)}, sizeof(void *))

static int open_one2(SkModel *m, SkNest *n, Nested *f, const SkNestInfo *info)
{
    char res[2400], uri[4096];
    int missing = 0;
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
    return f->c ? SK_OK : SK_ERROR;
}

static int open_one3(SkModel *m, SkNest *n, Nested *f, const SkNestInfo *info)
{
    char res[2400];
    int missing = 0;
    LOAD(instantiate3, "fmi3InstantiateCoSimulation");
    LOAD(free_instance3, "fmi3FreeInstance");
    LOAD(enter_init3, "fmi3EnterInitializationMode");
    LOAD(exit_init3, "fmi3ExitInitializationMode");
    LOAD(terminate3, "fmi3Terminate");
    LOAD(reset3, "fmi3Reset");
    LOAD(get_f64, "fmi3GetFloat64"); LOAD(set_f64, "fmi3SetFloat64");
    LOAD(get_f32, "fmi3GetFloat32"); LOAD(set_f32, "fmi3SetFloat32");
    LOAD(get_i8, "fmi3GetInt8"); LOAD(set_i8, "fmi3SetInt8");
    LOAD(get_u8, "fmi3GetUInt8"); LOAD(set_u8, "fmi3SetUInt8");
    LOAD(get_i16, "fmi3GetInt16"); LOAD(set_i16, "fmi3SetInt16");
    LOAD(get_u16, "fmi3GetUInt16"); LOAD(set_u16, "fmi3SetUInt16");
    LOAD(get_i32, "fmi3GetInt32"); LOAD(set_i32, "fmi3SetInt32");
    LOAD(get_u32, "fmi3GetUInt32"); LOAD(set_u32, "fmi3SetUInt32");
    LOAD(get_i64, "fmi3GetInt64"); LOAD(set_i64, "fmi3SetInt64");
    LOAD(get_u64, "fmi3GetUInt64"); LOAD(set_u64, "fmi3SetUInt64");
    LOAD(get_b3, "fmi3GetBoolean"); LOAD(set_b3, "fmi3SetBoolean");
    LOAD(do_step3, "fmi3DoStep");
    if (missing)
        return SK_ERROR;
    snprintf(res, sizeof res, "%s/%s/resources/", n->root, info->instance);
    f->c3 = f->instantiate3(info->instance, info->guid, res, fmi3False,
                            n->logging_on ? fmi3True : fmi3False, fmi3False, fmi3False, NULL, 0,
                            f, nested_logger3, NULL);
    return f->c3 ? SK_OK : SK_ERROR;
}

static int open_one(SkModel *m, SkNest *n, int k)
{
    const SkNestInfo *info = &sk_nest_info[k];
    Nested *f = &n->f[k];
    char lib[2304], why[320];
    int status;
    f->owner = n;
    f->index = k;
    snprintf(lib, sizeof lib, "%s/%s/binaries/%s/%s%s", n->root, info->instance,
             info->fmi_version == 3 ? SK_PLATFORM3 : SK_PLATFORM2, info->identifier,
             SK_LIB_SUFFIX);
#if defined(_WIN32)
    for (char *c = lib; *c; c++) /* LoadLibrary wants backslashes */
        if (*c == '/')
            *c = SK_PATH_SEP;
#endif
    f->lib = sk_lib_open(lib);
    if (!f->lib)
        return nest_error(m, "nested FMU %s (%s): cannot load %s: %s", info->instance,
                          info->file, lib, sk_lib_error(why, sizeof why));
    status = info->fmi_version == 3 ? open_one3(m, n, f, info) : open_one2(m, n, f, info);
    if (status != SK_OK && m->msg[0] == '\0')
        nest_error(m, "nested FMU %s (%s): fmi%dInstantiate%s failed%s%s", info->instance,
                   info->file, info->fmi_version, info->fmi_version == 3 ? "CoSimulation" : "",
                   f->last[0] ? ": " : "", f->last);
    f->phase = 0;
    return status;
}

/* ---- the calls, for either FMI version (statuses have the same codes) ---- */
static int live(const Nested *f)
{
    return f->c != NULL || f->c3 != NULL;
}

static int call_reset(Nested *f)
{
    return f->c3 ? (int)f->reset3(f->c3) : (int)f->reset(f->c);
}

static int call_terminate(Nested *f)
{
    return f->c3 ? (int)f->terminate3(f->c3) : (int)f->terminate(f->c);
}

static void call_free(Nested *f)
{
    if (f->c3 && f->free_instance3)
        f->free_instance3(f->c3);
    else if (f->c && f->free_instance)
        f->free_instance(f->c);
    f->c = NULL;
    f->c3 = NULL;
}

static const char *set_name(const Nested *f, int type)
{
    static const char *v3[] = {"fmi3SetFloat64", "fmi3SetInt32", "fmi3SetBoolean",
                               "fmi3SetFloat32", "fmi3SetInt8", "fmi3SetUInt8", "fmi3SetInt16",
                               "fmi3SetUInt16", "fmi3SetUInt32", "fmi3SetInt64", "fmi3SetUInt64"};
    static const char *v2[] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean"};
    return f->c3 ? v3[type] : v2[type];
}

static const char *get_name(const Nested *f, int type)
{
    static const char *v3[] = {"fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean",
                               "fmi3GetFloat32", "fmi3GetInt8", "fmi3GetUInt8", "fmi3GetInt16",
                               "fmi3GetUInt16", "fmi3GetUInt32", "fmi3GetInt64", "fmi3GetUInt64"};
    static const char *v2[] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean"};
    return f->c3 ? v3[type] : v2[type];
}

/* x in the FMU's units; integers rounded to nearest, Booleans nonzero */
static int set_value(Nested *f, int type, unsigned vr, double x)
{
    double r = nearbyint(x);
    if (!f->c3) {
        if (type == SK_NEST_REAL) { fmi2Real v = x; return (int)f->set_real(f->c, &vr, 1, &v); }
        if (type == SK_NEST_INTEGER) { fmi2Integer v = (fmi2Integer)r; return (int)f->set_integer(f->c, &vr, 1, &v); }
        { fmi2Boolean v = x != 0.0 ? fmi2True : fmi2False; return (int)f->set_boolean(f->c, &vr, 1, &v); }
    }
    switch (type) {
    case SK_NEST_REAL: { fmi3Float64 v = x; return (int)f->set_f64(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_FLOAT32: { fmi3Float32 v = (fmi3Float32)x; return (int)f->set_f32(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_INTEGER: { fmi3Int32 v = (fmi3Int32)r; return (int)f->set_i32(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_INT8: { fmi3Int8 v = (fmi3Int8)r; return (int)f->set_i8(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_UINT8: { fmi3UInt8 v = (fmi3UInt8)r; return (int)f->set_u8(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_INT16: { fmi3Int16 v = (fmi3Int16)r; return (int)f->set_i16(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_UINT16: { fmi3UInt16 v = (fmi3UInt16)r; return (int)f->set_u16(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_UINT32: { fmi3UInt32 v = (fmi3UInt32)r; return (int)f->set_u32(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_INT64: { fmi3Int64 v = (fmi3Int64)r; return (int)f->set_i64(f->c3, &vr, 1, &v, 1); }
    case SK_NEST_UINT64: { fmi3UInt64 v = (fmi3UInt64)r; return (int)f->set_u64(f->c3, &vr, 1, &v, 1); }
    default: { fmi3Boolean v = x != 0.0; return (int)f->set_b3(f->c3, &vr, 1, &v, 1); }
    }
}

static int get_value(Nested *f, int type, unsigned vr, double *x)
{
    int st;
    if (!f->c3) {
        if (type == SK_NEST_REAL) { fmi2Real v = 0; st = (int)f->get_real(f->c, &vr, 1, &v); *x = v; return st; }
        if (type == SK_NEST_INTEGER) { fmi2Integer v = 0; st = (int)f->get_integer(f->c, &vr, 1, &v); *x = (double)v; return st; }
        { fmi2Boolean v = fmi2False; st = (int)f->get_boolean(f->c, &vr, 1, &v); *x = v ? 1.0 : 0.0; return st; }
    }
    switch (type) {
    case SK_NEST_REAL: { fmi3Float64 v = 0; st = (int)f->get_f64(f->c3, &vr, 1, &v, 1); *x = v; return st; }
    case SK_NEST_FLOAT32: { fmi3Float32 v = 0; st = (int)f->get_f32(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_INTEGER: { fmi3Int32 v = 0; st = (int)f->get_i32(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_INT8: { fmi3Int8 v = 0; st = (int)f->get_i8(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_UINT8: { fmi3UInt8 v = 0; st = (int)f->get_u8(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_INT16: { fmi3Int16 v = 0; st = (int)f->get_i16(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_UINT16: { fmi3UInt16 v = 0; st = (int)f->get_u16(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_UINT32: { fmi3UInt32 v = 0; st = (int)f->get_u32(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_INT64: { fmi3Int64 v = 0; st = (int)f->get_i64(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    case SK_NEST_UINT64: { fmi3UInt64 v = 0; st = (int)f->get_u64(f->c3, &vr, 1, &v, 1); *x = (double)v; return st; }
    default: { fmi3Boolean v = 0; st = (int)f->get_b3(f->c3, &vr, 1, &v, 1); *x = v ? 1.0 : 0.0; return st; }
    }
}

int sk_nest_open(SkModel *m, const char *resource_location, SkNestLogger logger, void *env,
                 int logging_on)
{
    SkNest *n;
    int k, status;
    if (m->nest)
        sk_nest_close(m);
    m->msg[0] = '\0';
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
        if (live(f)) {
            if (f->phase == 1 || f->phase == 2)
                call_terminate(f);
            call_free(f);
        }
        if (f->lib)
            sk_lib_close(f->lib);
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
            if ((status = check(m, f, f->c3 ? "fmi3Reset" : "fmi2Reset", call_reset(f),
                                start_time)) != SK_OK)
                return status;
            f->phase = 0;
        }
        for (i = 0; i < info->n_start; i++) {
            const SkNestStart *s = &info->start[i];
            if ((status = check(m, f, set_name(f, s->type), set_value(f, s->type, s->vr, s->value),
                                start_time)) != SK_OK)
                return status;
        }
        if (f->c3) {
            if ((status = check(m, f, "fmi3EnterInitializationMode",
                                (int)f->enter_init3(f->c3, info->tolerance_defined ? fmi3True
                                                    : fmi3False, info->tolerance, start_time,
                                                    fmi3False, 0.0), start_time)) != SK_OK)
                return status;
        } else {
            if ((status = check(m, f, "fmi2SetupExperiment",
                                (int)f->setup_experiment(f->c, info->tolerance_defined ?
                                                         fmi2True : fmi2False, info->tolerance,
                                                         start_time, fmi2False, 0.0),
                                start_time)) != SK_OK)
                return status;
            if ((status = check(m, f, "fmi2EnterInitializationMode", (int)f->enter_init(f->c),
                                start_time)) != SK_OK)
                return status;
        }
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
        if ((status = check(m, f, f->c3 ? "fmi3Reset" : "fmi2Reset", call_reset(f),
                            m->time)) != SK_OK)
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
            if (check(m, f, f->c3 ? "fmi3Terminate" : "fmi2Terminate", call_terminate(f),
                      m->time) == SK_OK)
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
        if (!isfinite(x)) {
            snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): input %s is %g at t = %.9g s",
                     info->instance, info->file, v->name, x, t);
            m->fail_kind = SK_FAIL_NESTED;
            m->fail_index = k;
            m->fail_time = t;
            return SK_NESTED;
        }
        x = (x - v->offset) / v->scale;
        if ((status = check(m, f, set_name(f, v->type), set_value(f, v->type, v->vr, x),
                            t)) != SK_OK)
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
        double x = 0.0;
        if ((status = check(m, f, get_name(f, v->type), get_value(f, v->type, v->vr, &x),
                            t)) != SK_OK)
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
        if ((status = check(m, f, f->c3 ? "fmi3ExitInitializationMode" :
                            "fmi2ExitInitializationMode",
                            f->c3 ? (int)f->exit_init3(f->c3) : (int)f->exit_init(f->c),
                            t)) != SK_OK)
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
    if (f->c3) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        const SkNestInfo *info = &sk_nest_info[k];
        status = check(m, f, "fmi3DoStep", (int)f->do_step3(f->c3, t, h, fmi3True, &event,
                                                           &terminate, &early, &last), t);
        if (status == SK_OK && (terminate || (early && last < t + h))) {
            snprintf(m->msg, sizeof m->msg, "nested FMU %s (%s): fmi3DoStep at t = %.9g s %s",
                     info->instance, info->file, t, terminate ? "requested termination" :
                     "returned early, which was not allowed");
            f->phase = 3;
            m->fail_kind = SK_FAIL_NESTED;
            m->fail_index = k;
            m->fail_time = t;
            status = SK_NESTED;
        }
        return status;
    }
    return check(m, f, "fmi2DoStep", (int)f->do_step(f->c, t, h, fmi2True), t);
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

/* classical RK4 with the inputs u held, n equal steps: the operation order of blocks.rk4
   (STAGES, UPDATE: its one home), as BlockComponent.do_step takes it; tests/test_rk4.py
   checks it bit for bit */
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
