/* FMI 2.0 co-simulation interface over the skidsteer-cosim runtime.
   Every call checks the instance's state machine; a call in the wrong state returns
   fmi2Error and logs why through the host's logger. No global mutable state. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "sk_runtime.h"
#include "sk_guid.h"
#include "sk_options.h" /* how doStep integrates, chosen at export (fmu.stepping) */

/* doStep's stepping rule as exported: SK_OPT_LAND, land on the blocks' time events;
   SK_OPT_DOPRI5, Dormand-Prince 5(4) within SK_OPT_RTOL, SK_OPT_ATOL (else RK4 at solver_step).
   An instance steps by its own copy, whose tolerances the importer's `tolerance` replaces
   (fmi2SetupExperiment, sk_stepping_tolerance) */
static const SkStepping exported = {SK_OPT_LAND, SK_OPT_DOPRI5, SK_OPT_RTOL, SK_OPT_ATOL};

/* states of the FMI 2.0 co-simulation state machine (spec section 4.2.4) */
/* S_EVENT and S_CONT: model exchange event and continuous-time modes (section 3.2.1) */
enum { S_INSTANTIATED = 1, S_INIT = 2, S_STEP = 4, S_TERMINATED = 8, S_ERROR = 16, S_FATAL = 32,
       S_EVENT = 64, S_CONT = 128 };
#define S_RUNNING (S_STEP | S_EVENT | S_CONT)
#define S_ANY_BUT_FATAL (S_INSTANTIATED | S_INIT | S_RUNNING | S_TERMINATED | S_ERROR)
#define S_READABLE (S_INIT | S_RUNNING | S_TERMINATED | S_ERROR)

typedef struct {
    SkModel m;
    fmi2CallbackFunctions cb;
    char name[128];
    int state;
    int logging;
    int model_exchange;
    SkStepping stepping;         /* exported, or with the importer's tolerance */
    double start_time;
} Instance;

static const char *state_name(int s)
{
    switch (s) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT: return "initialization mode";
    case S_STEP: return "step mode";
    case S_TERMINATED: return "terminated";
    case S_ERROR: return "error";
    case S_EVENT: return "event mode";
    case S_CONT: return "continuous-time mode";
    default: return "fatal";
    }
}

static void logf_(Instance *c, fmi2Status status, const char *category, const char *fmt, ...)
{
    char text[768];
    va_list ap;
    if (!c || !c->cb.logger)
        return;
    if (status == fmi2OK && !c->logging)
        return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the message goes through "%s": it may contain '%' and must not be a format */
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, "%s", text);
}

/* a notice (status fmi2OK, category SK_LOG_NOTICE): sent whether or not debug logging is on, as
   it tells of a setting the FMU does not use, not of its workings */
static void notice(Instance *c, const char *fn, const char *text)
{
    if (c && c->cb.logger)
        c->cb.logger(c->cb.componentEnvironment, c->name, fmi2OK, SK_LOG_NOTICE, "%s: %s", fn,
                     text);
}

#if SK_NFMU > 0
/* messages of nested FMUs (sk_nest.c) go to the host's logger under our instance name */
static void nested_log(void *env, int status, const char *category, const char *text)
{
    logf_((Instance *)env, (fmi2Status)status, category, "%s", text);
}

/* a model nesting FMUs has canGetAndSetFMUstate = false */
#define NO_FMU_STATE(c, fn) do { \
        logf_(c, fmi2Error, "logStatusError", "%s: not supported: %s nests external FMUs " \
              "(canGetAndSetFMUstate = false)", fn, SK_MODEL_NAME); \
        return fmi2Error; } while (0)
#else
#define NO_FMU_STATE(c, fn) do { (void)c; } while (0)
#endif

/* the instance if the call is allowed in its state, else NULL (with the reason logged) */
static Instance *allowed(fmi2Component comp, const char *fn, int states)
{
    Instance *c = (Instance *)comp;
    if (!c)
        return NULL;
    if (!(c->state & states)) {
        logf_(c, fmi2Error, "logStatusError", "%s is not allowed in state '%s'", fn,
              state_name(c->state));
        return NULL;
    }
    logf_(c, fmi2OK, "logCalls", "%s", fn);
    return c;
}

static fmi2Status from_runtime(Instance *c, int status, const char *fn)
{
    if (status == SK_OK)
        return fmi2OK;
    logf_(c, fmi2Error, "logStatusError", "%s: %s", fn, c->m.msg);
    if (status == SK_NONFINITE || status == SK_NESTED) {
        c->state = S_ERROR;
        c->m.dirty = 0; /* reads now return the values as they were at the failure */
    }
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *c = allowed(comp, "fmi2SetDebugLogging", S_ANY_BUT_FATAL);
    (void)nCategories; (void)categories;
    if (!c) return fmi2Error;
    c->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Instance *c;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory)
        return NULL;
    c = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (!c)
        return NULL;
    memset(c, 0, sizeof *c);
    c->cb = *functions;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "?");
    c->logging = loggingOn ? 1 : 0;
    if (fmuType != fmi2CoSimulation && !(SK_MODEL_EXCHANGE && fmuType == fmi2ModelExchange)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2Instantiate: %s was exported for "
              "co-simulation only", SK_MODEL_NAME);
        functions->freeMemory(c);
        return NULL;
    }
    c->model_exchange = fmuType == fmi2ModelExchange;
    c->stepping = exported;
    if (!fmuGUID || strcmp(fmuGUID, SK_GUID) != 0) {
        logf_(c, fmi2Error, "logStatusError", "fmi2Instantiate: GUID %s does not match this "
              "binary's %s", fmuGUID ? fmuGUID : "(null)", SK_GUID);
        functions->freeMemory(c);
        return NULL;
    }
    sk_init(&c->m, 0.0);
#if SK_NFMU > 0
    if (sk_nest_open(&c->m, fmuResourceLocation, nested_log, c, c->logging) != SK_OK) {
        logf_(c, fmi2Error, "logStatusError", "fmi2Instantiate: %s", c->m.msg);
        functions->freeMemory(c);
        return NULL;
    }
#else
    (void)fmuResourceLocation;
#endif
    c->state = S_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
#if SK_NFMU > 0
    if (c)
        sk_nest_close(&c->m);
#endif
    if (c)
        c->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *c = allowed(comp, "fmi2SetupExperiment", S_INSTANTIATED);
    SkStepping stepping = exported;
    int status = SK_OK;
    if (!c) return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetupExperiment: bad times start %g, stop %g",
              startTime, stopTime);
        return fmi2Error;
    }
    if (toleranceDefined)
        status = sk_stepping_tolerance(&c->m, &stepping, &exported, tolerance);
    if (status == SK_ERROR) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetupExperiment: instance '%s' of %s: %s",
              c->name, SK_MODEL_NAME, c->m.msg);
        return fmi2Error;
    }
    if (status == SK_NOTICE)
        notice(c, "fmi2SetupExperiment", c->m.msg);
    c->stepping = stepping;
    c->start_time = startTime;
    c->m.time = startTime;
    c->m.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2EnterInitializationMode", S_INSTANTIATED);
    if (!c) return fmi2Error;
#if SK_NFMU > 0
    { /* the nested FMUs: start values, setupExperiment, initialization mode */
        int status = sk_nest_begin(&c->m, c->m.time);
        if (status != SK_OK)
            return from_runtime(c, status, "fmi2EnterInitializationMode");
    }
#endif
    c->state = S_INIT;
    c->m.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2ExitInitializationMode", S_INIT);
    int status;
    if (!c) return fmi2Error;
    c->m.dirty = 1;
    status = sk_refresh(&c->m); /* states from the final *_start values, outputs at start */
    if (status != SK_OK)
        return from_runtime(c, status, "fmi2ExitInitializationMode");
    c->m.running = 1;
    c->state = c->model_exchange ? S_EVENT : S_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2Terminate", S_RUNNING | S_ERROR);
    if (!c) return fmi2Error;
#if SK_NFMU > 0
    sk_nest_terminate(&c->m);
#endif
    c->state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2Reset", S_ANY_BUT_FATAL);
    if (!c) return fmi2Error;
    {
        int status = sk_reset(&c->m);
        if (status != SK_OK)
            return from_runtime(c, status, "fmi2Reset");
    }
    c->start_time = 0.0;
    c->stepping = exported; /* until the next setupExperiment's tolerance */
    c->state = S_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *c = allowed(comp, "fmi2GetReal", S_READABLE);
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetReal: null array");
        return fmi2Error;
    }
    return from_runtime(c, sk_get_real(&c->m, vr, nvr, value), "fmi2GetReal");
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *c = allowed(comp, "fmi2SetReal", S_INSTANTIATED | S_INIT | S_RUNNING);
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetReal: null array");
        return fmi2Error;
    }
    return from_runtime(c, sk_set_real(&c->m, vr, nvr, value, !(c->state & S_RUNNING)),
                        "fmi2SetReal");
}

static fmi2Status no_variables(fmi2Component comp, const char *fn, int states, size_t nvr)
{
    Instance *c = allowed(comp, fn, states);
    if (!c) return fmi2Error;
    if (nvr > 0) {
        logf_(c, fmi2Error, "logStatusError", "%s: %s has Real variables only", fn, SK_MODEL_NAME);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2GetInteger", S_READABLE, nvr); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2GetBoolean", S_READABLE, nvr); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2GetString", S_READABLE, nvr); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2SetInteger", S_INSTANTIATED | S_INIT | S_RUNNING, nvr); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2SetBoolean", S_INSTANTIATED | S_INIT | S_RUNNING, nvr); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{ (void)vr; (void)value; return no_variables(c, "fmi2SetString", S_INSTANTIATED | S_INIT | S_RUNNING, nvr); }

/* ---- FMU state (SkState: tied to this model by its GUID, checksummed) ---- */
/* a state the host hands back must be one of this model's (a pointer from another FMU is
   refused from its first bytes), and the machine state in it one this instance can be in */
static int usable_state(Instance *c, const char *fn, const SkState *s, size_t size)
{
    int kinds = c->model_exchange ? (S_INSTANTIATED | S_INIT | S_EVENT | S_CONT | S_TERMINATED |
                                     S_ERROR)
                                  : (S_INSTANTIATED | S_INIT | S_STEP | S_TERMINATED | S_ERROR);
    if (sk_state_check(&c->m, s, size, SK_GUID, kinds) == SK_OK)
        return 1;
    logf_(c, fmi2Error, "logStatusError", "%s: %s", fn, c->m.msg);
    return 0;
}

/* the state handed in is one of this model's by its header (NULL: no) */
static int our_state(Instance *c, const char *fn, const void *state)
{
    const char *why = state ? sk_state_foreign((const SkState *)state, sizeof(SkState), SK_GUID)
                            : "FMUstate is NULL";
    if (why)
        logf_(c, fmi2Error, "logStatusError", "%s: %s", fn, why);
    return why == NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = allowed(comp, "fmi2GetFMUstate", S_ANY_BUT_FATAL);
    SkState *s;
    if (!c) return fmi2Error;
    NO_FMU_STATE(c, "fmi2GetFMUstate");
    if (!FMUstate) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetFMUstate: null pointer");
        return fmi2Error;
    }
    s = (SkState *)*FMUstate;
    if (s && !our_state(c, "fmi2GetFMUstate (to overwrite)", s))
        return fmi2Error;
    if (!s) {
        s = (SkState *)c->cb.allocateMemory(1, sizeof(SkState));
        if (!s) {
            logf_(c, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    sk_state_take(s, &c->m, c->state, SK_GUID);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Instance *c = allowed(comp, "fmi2SetFMUstate", S_ANY_BUT_FATAL);
    SkState *s = (SkState *)FMUstate;
    if (!c) return fmi2Error;
    NO_FMU_STATE(c, "fmi2SetFMUstate");
    if (!our_state(c, "fmi2SetFMUstate", s) || !usable_state(c, "fmi2SetFMUstate", s, sizeof *s))
        return fmi2Error;
    sk_state_restore(&c->m, s);
    c->state = s->machine_state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = allowed(comp, "fmi2FreeFMUstate", S_ANY_BUT_FATAL);
    if (!c) return fmi2Error;
    if (FMUstate && *FMUstate) {
        if (!our_state(c, "fmi2FreeFMUstate", *FMUstate))
            return fmi2Error;
        c->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *c = allowed(comp, "fmi2SerializedFMUstateSize", S_ANY_BUT_FATAL);
    if (!c) return fmi2Error;
    NO_FMU_STATE(c, "fmi2SerializedFMUstateSize");
    if (!size) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SerializedFMUstateSize: size is NULL");
        return fmi2Error;
    }
    if (!our_state(c, "fmi2SerializedFMUstateSize", FMUstate))
        return fmi2Error;
    *size = sizeof(SkState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte data[],
                                 size_t size)
{
    Instance *c = allowed(comp, "fmi2SerializeFMUstate", S_ANY_BUT_FATAL);
    if (!c) return fmi2Error;
    NO_FMU_STATE(c, "fmi2SerializeFMUstate");
    if (!our_state(c, "fmi2SerializeFMUstate", FMUstate))
        return fmi2Error;
    if (!data || size < sizeof(SkState)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SerializeFMUstate: %s buffer of %lu bytes "
              "(need %lu)", data ? "a" : "a NULL", (unsigned long)size,
              (unsigned long)sizeof(SkState));
        return fmi2Error;
    }
    memcpy(data, FMUstate, sizeof(SkState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    Instance *c = allowed(comp, "fmi2DeSerializeFMUstate", S_ANY_BUT_FATAL);
    SkState tmp, *s;
    if (!c) return fmi2Error;
    NO_FMU_STATE(c, "fmi2DeSerializeFMUstate");
    if (!serializedState || !FMUstate) {
        logf_(c, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: %s is NULL",
              serializedState ? "FMUstate" : "serializedState");
        return fmi2Error;
    }
    memset(&tmp, 0, sizeof tmp); /* aligned; a short blob is refused by its size */
    memcpy(&tmp, serializedState, size < sizeof tmp ? size : sizeof tmp);
    if (!usable_state(c, "fmi2DeSerializeFMUstate", &tmp, size))
        return fmi2Error;
    s = (SkState *)*FMUstate;
    if (s && !our_state(c, "fmi2DeSerializeFMUstate (to overwrite)", s))
        return fmi2Error;
    if (!s)
        s = (SkState *)c->cb.allocateMemory(1, sizeof(SkState));
    if (!s) {
        logf_(c, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    *s = tmp;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    Instance *c = allowed(comp, "fmi2GetDirectionalDerivative", S_INIT | S_RUNNING | S_TERMINATED);
    if (!c) return fmi2Error;
    return from_runtime(c, sk_directional_derivative(&c->m, vUnknown_ref, nUnknown, vKnown_ref,
                                                     nKnown, dvKnown, dvUnknown),
                        "fmi2GetDirectionalDerivative");
}

/* ---- co-simulation ---- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[], const fmi2Real value[])
{
    Instance *c = allowed(comp, "fmi2SetRealInputDerivatives", S_INIT | S_STEP);
    (void)vr; (void)order; (void)value;
    if (!c) return fmi2Error;
    if (nvr > 0) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetRealInputDerivatives: not supported "
              "(canInterpolateInputs = false)");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    Instance *c = allowed(comp, "fmi2GetRealOutputDerivatives", S_STEP | S_TERMINATED | S_ERROR);
    (void)vr; (void)order; (void)value;
    if (!c) return fmi2Error;
    if (nvr > 0) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetRealOutputDerivatives: not supported "
              "(maxOutputDerivativeOrder = 0)");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *c = allowed(comp, "fmi2DoStep", S_STEP);
    double t = currentCommunicationPoint, h = communicationStepSize;
    int n, status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (!isfinite(t) || fabs(t - c->m.time) > 1e-9 * (1.0 + fabs(t))) {
        logf_(c, fmi2Error, "logStatusError", "fmi2DoStep: communication point %.17g s is not "
              "the FMU's time %.17g s", t, c->m.time);
        return fmi2Error;
    }
    /* DOPRI5 chooses its own steps (solver_step and max_substeps do not apply) */
    n = 1;
    status = c->stepping.dopri5 ? sk_check_step(&c->m, h) : sk_substeps(&c->m, t, h, &n);
    if (status == SK_OK)
        status = sk_step(&c->m, &c->stepping, t, h, n, t + h, SK_LEAN_STAGES);
    return from_runtime(c, status, "fmi2DoStep");
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2CancelStep", S_STEP);
    if (!c) return fmi2Error;
    logf_(c, fmi2Error, "logStatusError", "fmi2CancelStep: doStep always completes "
          "synchronously; nothing to cancel");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component comp, const char *fn)
{
    Instance *c = allowed(comp, fn, S_STEP | S_TERMINATED | S_ERROR);
    if (!c) return fmi2Error;
    logf_(c, fmi2Discard, "logStatusError", "%s: doStep is synchronous; no status to report", fn);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *inst = allowed(c, "fmi2GetRealStatus", S_STEP | S_TERMINATED | S_ERROR);
    if (!inst) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value) {
        *value = inst->m.time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{ (void)s; (void)value; return no_status(c, "fmi2GetStringStatus"); }

/* ---- model exchange (instances created with fmi2ModelExchange) ---- */
#define S_ME_READ (S_INIT | S_EVENT | S_CONT | S_TERMINATED | S_ERROR)

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2EnterEventMode", S_EVENT | S_CONT);
    if (!c) return fmi2Error;
    c->state = S_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info)
{
    Instance *c = allowed(comp, "fmi2NewDiscreteStates", S_EVENT);
    if (!c) return fmi2Error;
    if (info) { /* no discrete states: nothing changes at an event; the blocks' declared
                   time events (sk_next_event) say when the next one is due */
        double te = sk_next_event(c->m.time, c->m.P);
        info->newDiscreteStatesNeeded = fmi2False;
        info->terminateSimulation = fmi2False;
        info->nominalsOfContinuousStatesChanged = fmi2False;
        info->valuesOfContinuousStatesChanged = fmi2False;
        info->nextEventTimeDefined = isfinite(te) ? fmi2True : fmi2False;
        info->nextEventTime = isfinite(te) ? te : 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    Instance *c = allowed(comp, "fmi2EnterContinuousTimeMode", S_EVENT);
    if (!c) return fmi2Error;
    c->state = S_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    Instance *c = allowed(comp, "fmi2CompletedIntegratorStep", S_CONT);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    Instance *c = allowed(comp, "fmi2SetTime", S_EVENT | S_CONT);
    if (!c) return fmi2Error;
    if (!isfinite(time)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetTime: time %g is not finite", time);
        return fmi2Error;
    }
    c->m.time = time;
    c->m.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    Instance *c = allowed(comp, "fmi2SetContinuousStates", S_EVENT | S_CONT);
    size_t i;
    if (!c) return fmi2Error;
    if (nx != (size_t)SK_NX || (nx > 0 && !x)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2SetContinuousStates: %lu states given, %s "
              "has %d", (unsigned long)nx, SK_MODEL_NAME, SK_NX);
        return fmi2Error;
    }
    for (i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            logf_(c, fmi2Error, "logStatusError", "fmi2SetContinuousStates: %s = %g is not "
                  "finite", sk_var_name[sk_x_vr[i]], x[i]);
            return fmi2Error;
        }
    }
    for (i = 0; i < nx; i++)
        c->m.X[i] = x[i];
    c->m.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx)
{
    Instance *c = allowed(comp, "fmi2GetDerivatives", S_ME_READ);
    size_t i;
    int status;
    if (!c) return fmi2Error;
    if (nx != (size_t)SK_NX || (nx > 0 && !derivatives)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetDerivatives: %lu asked, %s has %d states",
              (unsigned long)nx, SK_MODEL_NAME, SK_NX);
        return fmi2Error;
    }
    status = sk_derivatives(&c->m);
    if (status != SK_OK)
        return from_runtime(c, status, "fmi2GetDerivatives");
    for (i = 0; i < nx; i++)
        derivatives[i] = c->m.DX[i];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    Instance *c = allowed(comp, "fmi2GetEventIndicators", S_ME_READ);
    if (!c) return fmi2Error;
    if (ni != (size_t)SK_NG_DECLARED || (ni > 0 && !eventIndicators)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetEventIndicators: %lu asked, %s has %d "
              "event indicators", (unsigned long)ni, SK_MODEL_NAME, SK_NG_DECLARED);
        return fmi2Error;
    }
    if (ni == 0)
        return fmi2OK;
    return from_runtime(c, sk_event_indicators(&c->m, eventIndicators),
                        "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    Instance *c = allowed(comp, "fmi2GetContinuousStates", S_ME_READ);
    size_t i;
    int status;
    if (!c) return fmi2Error;
    if (nx != (size_t)SK_NX || (nx > 0 && !x)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetContinuousStates: %lu asked, %s has %d",
              (unsigned long)nx, SK_MODEL_NAME, SK_NX);
        return fmi2Error;
    }
    status = sk_refresh(&c->m); /* in initialization mode: states from the *_start values */
    if (status != SK_OK)
        return from_runtime(c, status, "fmi2GetContinuousStates");
    for (i = 0; i < nx; i++)
        x[i] = c->m.X[i];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx)
{
    Instance *c = allowed(comp, "fmi2GetNominalsOfContinuousStates", S_INSTANTIATED | S_ME_READ);
    size_t i;
    if (!c) return fmi2Error;
    if (nx != (size_t)SK_NX || (nx > 0 && !x_nominal)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2GetNominalsOfContinuousStates: %lu asked, "
              "%s has %d", (unsigned long)nx, SK_MODEL_NAME, SK_NX);
        return fmi2Error;
    }
    for (i = 0; i < nx; i++)
        x_nominal[i] = sk_x_nominal[i];
    return fmi2OK;
}
