/* FMI 3.0 co-simulation (and, if exported with it, model exchange) interface over the
   skidsteer-cosim runtime. Every call checks the instance's state machine; a call in the
   wrong state returns fmi3Error and logs why through logMessage. Scheduled execution,
   clocks and co-simulation event mode are not provided: those calls return fmi3Error with
   a message. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "sk_runtime.h"
#include "sk_guid.h"
#include "sk_options.h" /* how doStep integrates, chosen at export (fmu.stepping) */

/* doStep's stepping rule as exported: SK_OPT_LAND, land on the blocks' time events;
   SK_OPT_DOPRI5, Dormand-Prince 5(4) within SK_OPT_RTOL, SK_OPT_ATOL (else RK4 at solver_step).
   An instance steps by its own copy, whose tolerances the importer's `tolerance` replaces
   (fmi3EnterInitializationMode, sk_stepping_tolerance) */
static const SkStepping exported = {SK_OPT_LAND, SK_OPT_DOPRI5, SK_OPT_RTOL, SK_OPT_ATOL};

/* S_EVENT, S_CONT: model exchange event and continuous-time modes */
enum { S_INSTANTIATED = 1, S_INIT = 2, S_STEP = 4, S_TERMINATED = 8, S_ERROR = 16,
       S_EVENT = 32, S_CONT = 64 };
#define S_RUNNING (S_STEP | S_EVENT | S_CONT)
#define S_ANY (S_INSTANTIATED | S_INIT | S_RUNNING | S_TERMINATED | S_ERROR)
#define S_READABLE (S_INIT | S_RUNNING | S_TERMINATED | S_ERROR)
#define S_ME_READ (S_INIT | S_EVENT | S_CONT | S_TERMINATED | S_ERROR)

typedef struct {
    SkModel m;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char name[128];
    int state;
    int logging;
    int model_exchange;
    SkStepping stepping;         /* exported, or with the importer's tolerance */
} Instance;

static const char *state_name(int s)
{
    switch (s) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT: return "initialization mode";
    case S_STEP: return "step mode";
    case S_TERMINATED: return "terminated";
    case S_EVENT: return "event mode";
    case S_CONT: return "continuous-time mode";
    default: return "error";
    }
}

static void logf_(Instance *c, fmi3Status status, const char *category, const char *fmt, ...)
{
    char text[768];
    va_list ap;
    if (!c || !c->log)
        return;
    if (status == fmi3OK && !c->logging)
        return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    c->log(c->env, status, category, text);
}

/* a notice (status fmi3OK, category SK_LOG_NOTICE): sent whether or not debug logging is on, as
   it tells of a setting the FMU does not use, not of its workings */
static void notice(Instance *c, const char *fn, const char *text)
{
    char line[768];
    if (!c || !c->log)
        return;
    snprintf(line, sizeof line, "%s: %s", fn, text);
    c->log(c->env, fmi3OK, SK_LOG_NOTICE, line);
}

static Instance *allowed(fmi3Instance inst, const char *fn, int states)
{
    Instance *c = (Instance *)inst;
    if (!c)
        return NULL;
    if (!(c->state & states)) {
        logf_(c, fmi3Error, "logStatusError", "%s is not allowed in state '%s'", fn,
              state_name(c->state));
        return NULL;
    }
    logf_(c, fmi3OK, "logCalls", "%s", fn);
    return c;
}

static fmi3Status from_runtime(Instance *c, int status, const char *fn)
{
    if (status == SK_OK)
        return fmi3OK;
    logf_(c, fmi3Error, "logStatusError", "%s: %s", fn, c->m.msg);
    if (status == SK_NONFINITE || status == SK_NESTED) {
        c->state = S_ERROR;
        c->m.dirty = 0; /* reads now return the values as they were at the failure */
    }
    return fmi3Error;
}

#if SK_NFMU > 0
/* messages of nested FMUs (sk_nest.c) go to the host's logMessage */
static void nested_log(void *env, int status, const char *category, const char *text)
{
    logf_((Instance *)env, (fmi3Status)status, category, "%s", text);
}

/* a model nesting FMUs has canGetAndSetFMUState = false */
#define NO_FMU_STATE(c, fn) do { \
        logf_(c, fmi3Error, "logStatusError", "%s: not supported: %s nests external FMUs " \
              "(canGetAndSetFMUState = false)", fn, SK_MODEL_NAME); \
        return fmi3Error; } while (0)
#else
#define NO_FMU_STATE(c, fn) do { (void)c; } while (0)
#endif

static fmi3Status unsupported(fmi3Instance inst, const char *fn)
{
    Instance *c = allowed(inst, fn, S_ANY);
    if (c)
        logf_(c, fmi3Error, "logStatusError", "%s is not supported by %s (co-simulation without "
              "event mode, clocks or model exchange)", fn, SK_MODEL_NAME);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    Instance *c = allowed(instance, "fmi3SetDebugLogging", S_ANY);
    (void)nCategories; (void)categories;
    if (!c) return fmi3Error;
    c->logging = loggingOn ? 1 : 0;
    return fmi3OK;
}

static Instance *create(fmi3String instanceName, fmi3String instantiationToken,
                        fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                        fmi3LogMessageCallback logMessage)
{
    Instance *c;
    if (!instantiationToken || strcmp(instantiationToken, SK_GUID) != 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "instantiation token does not match this binary's " SK_GUID);
        return NULL;
    }
    c = (Instance *)calloc(1, sizeof(Instance));
    if (!c)
        return NULL;
    c->env = instanceEnvironment;
    c->log = logMessage;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "?");
    c->logging = loggingOn ? 1 : 0;
    c->stepping = exported;
    sk_init(&c->m, 0.0);
    c->state = S_INSTANTIATED;
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    Instance *c;
    (void)resourcePath; (void)visible;
    if (!SK_MODEL_EXCHANGE) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       SK_MODEL_NAME " was exported for co-simulation only");
        return NULL;
    }
    c = create(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage);
    if (c)
        c->model_exchange = 1;
    return c;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Instance *c;
    (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       SK_MODEL_NAME " has no co-simulation event mode (hasEventMode = false)");
        return NULL;
    }
    c = create(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage);
#if SK_NFMU > 0
    if (c && sk_nest_open(&c->m, resourcePath, nested_log, c, c->logging) != SK_OK) {
        logf_(c, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: %s", c->m.msg);
        free(c);
        return NULL;
    }
#else
    (void)resourcePath;
#endif
    return c;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   SK_MODEL_NAME " supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
#if SK_NFMU > 0
    if (instance)
        sk_nest_close(&((Instance *)instance)->m);
#endif
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance *c = allowed(instance, "fmi3EnterInitializationMode", S_INSTANTIATED);
    SkStepping stepping = exported;
    int status = SK_OK;
    if (!c) return fmi3Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3EnterInitializationMode: bad times start "
              "%g, stop %g", startTime, stopTime);
        return fmi3Error;
    }
    if (toleranceDefined)
        status = sk_stepping_tolerance(&c->m, &stepping, &exported, tolerance);
    if (status == SK_ERROR) {
        logf_(c, fmi3Error, "logStatusError", "fmi3EnterInitializationMode: instance '%s' of "
              "%s: %s", c->name, SK_MODEL_NAME, c->m.msg);
        return fmi3Error;
    }
    if (status == SK_NOTICE)
        notice(c, "fmi3EnterInitializationMode", c->m.msg);
    c->stepping = stepping;
    c->m.time = startTime;
    c->m.dirty = 1;
#if SK_NFMU > 0
    status = sk_nest_begin(&c->m, startTime); /* the nested FMUs: start values,
                                                 setupExperiment, initialization mode */
    if (status != SK_OK)
        return from_runtime(c, status, "fmi3EnterInitializationMode");
#endif
    c->state = S_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Instance *c = allowed(instance, "fmi3ExitInitializationMode", S_INIT);
    int status;
    if (!c) return fmi3Error;
    c->m.dirty = 1;
    status = sk_refresh(&c->m);
    if (status != SK_OK)
        return from_runtime(c, status, "fmi3ExitInitializationMode");
    c->m.running = 1;
    c->state = c->model_exchange ? S_EVENT : S_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    Instance *c = allowed(instance, "fmi3EnterEventMode", S_EVENT | S_CONT);
    if (!c) return fmi3Error;
    c->state = S_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Instance *c = allowed(instance, "fmi3Terminate", S_RUNNING | S_ERROR);
    if (!c) return fmi3Error;
#if SK_NFMU > 0
    sk_nest_terminate(&c->m);
#endif
    c->state = S_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Instance *c = allowed(instance, "fmi3Reset", S_ANY);
    if (!c) return fmi3Error;
    {
        int status = sk_reset(&c->m);
        if (status != SK_OK)
            return from_runtime(c, status, "fmi3Reset");
    }
    c->stepping = exported; /* until the next enterInitializationMode's tolerance */
    c->state = S_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    Instance *c = allowed(instance, "fmi3GetFloat64", S_READABLE);
    if (!c) return fmi3Error;
    if (nValues != nValueReferences || (nValues > 0 && (!valueReferences || !values))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3GetFloat64: %lu values for %lu scalar "
              "references", (unsigned long)nValues, (unsigned long)nValueReferences);
        return fmi3Error;
    }
    return from_runtime(c, sk_get_real(&c->m, valueReferences, nValueReferences, values),
                        "fmi3GetFloat64");
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    Instance *c = allowed(instance, "fmi3SetFloat64", S_INSTANTIATED | S_INIT | S_RUNNING);
    if (!c) return fmi3Error;
    if (nValues != nValueReferences || (nValues > 0 && (!valueReferences || !values))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3SetFloat64: %lu values for %lu scalar "
              "references", (unsigned long)nValues, (unsigned long)nValueReferences);
        return fmi3Error;
    }
    return from_runtime(c, sk_set_real(&c->m, valueReferences, nValueReferences, values,
                                       !(c->state & S_RUNNING)), "fmi3SetFloat64");
}

/* all variables are Float64: other types exist for no value reference */
static fmi3Status no_variables(fmi3Instance instance, const char *fn, int states, size_t n)
{
    Instance *c = allowed(instance, fn, states);
    if (!c) return fmi3Error;
    if (n > 0) {
        logf_(c, fmi3Error, "logStatusError", "%s: %s has Float64 variables only", fn,
              SK_MODEL_NAME);
        return fmi3Error;
    }
    return fmi3OK;
}

#define SK_GETTER(NAME, TYPE) \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                    size_t nValueReferences, TYPE values[], size_t nValues) \
    { (void)valueReferences; (void)values; (void)nValues; \
      return no_variables(instance, #NAME, S_READABLE, nValueReferences); }
#define SK_SETTER(NAME, TYPE) \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                    size_t nValueReferences, const TYPE values[], size_t nValues) \
    { (void)valueReferences; (void)values; (void)nValues; \
      return no_variables(instance, #NAME, S_INSTANTIATED | S_INIT | S_RUNNING, nValueReferences); }

SK_GETTER(fmi3GetFloat32, fmi3Float32)
SK_GETTER(fmi3GetInt8, fmi3Int8)
SK_GETTER(fmi3GetUInt8, fmi3UInt8)
SK_GETTER(fmi3GetInt16, fmi3Int16)
SK_GETTER(fmi3GetUInt16, fmi3UInt16)
SK_GETTER(fmi3GetInt32, fmi3Int32)
SK_GETTER(fmi3GetUInt32, fmi3UInt32)
SK_GETTER(fmi3GetInt64, fmi3Int64)
SK_GETTER(fmi3GetUInt64, fmi3UInt64)
SK_GETTER(fmi3GetBoolean, fmi3Boolean)
SK_GETTER(fmi3GetString, fmi3String)
SK_SETTER(fmi3SetFloat32, fmi3Float32)
SK_SETTER(fmi3SetInt8, fmi3Int8)
SK_SETTER(fmi3SetUInt8, fmi3UInt8)
SK_SETTER(fmi3SetInt16, fmi3Int16)
SK_SETTER(fmi3SetUInt16, fmi3UInt16)
SK_SETTER(fmi3SetInt32, fmi3Int32)
SK_SETTER(fmi3SetUInt32, fmi3UInt32)
SK_SETTER(fmi3SetInt64, fmi3Int64)
SK_SETTER(fmi3SetUInt64, fmi3UInt64)
SK_SETTER(fmi3SetBoolean, fmi3Boolean)
SK_SETTER(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(instance, "fmi3GetBinary", S_READABLE, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(instance, "fmi3SetBinary", S_INSTANTIATED | S_INIT | S_RUNNING,
                        nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)valueReferences; (void)values;
    return no_variables(instance, "fmi3GetClock", S_READABLE, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)valueReferences; (void)values;
    return no_variables(instance, "fmi3SetClock", S_INSTANTIATED | S_INIT | S_RUNNING,
                        nValueReferences);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies (see ModelStructure)");
}

/* ---- FMU state (SkState: tied to this model by its instantiation token, checksummed) ---- */
/* a state the host hands back must be one of this model's (a pointer from another FMU is
   refused from its first bytes), and the machine state in it one this instance can be in */
static int usable_state(Instance *c, const char *fn, const SkState *s, size_t size)
{
    int kinds = c->model_exchange ? (S_INSTANTIATED | S_INIT | S_EVENT | S_CONT | S_TERMINATED |
                                     S_ERROR)
                                  : (S_INSTANTIATED | S_INIT | S_STEP | S_TERMINATED | S_ERROR);
    if (sk_state_check(&c->m, s, size, SK_GUID, kinds) == SK_OK)
        return 1;
    logf_(c, fmi3Error, "logStatusError", "%s: %s", fn, c->m.msg);
    return 0;
}

/* the state handed in is one of this model's by its header (NULL: no) */
static int our_state(Instance *c, const char *fn, const void *state)
{
    const char *why = state ? sk_state_foreign((const SkState *)state, sizeof(SkState), SK_GUID)
                            : "FMUState is NULL";
    if (why)
        logf_(c, fmi3Error, "logStatusError", "%s: %s", fn, why);
    return why == NULL;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance *c = allowed(instance, "fmi3GetFMUState", S_ANY);
    SkState *s;
    if (!c) return fmi3Error;
    NO_FMU_STATE(c, "fmi3GetFMUState");
    if (!FMUState) {
        logf_(c, fmi3Error, "logStatusError", "fmi3GetFMUState: null pointer");
        return fmi3Error;
    }
    s = (SkState *)*FMUState;
    if (s && !our_state(c, "fmi3GetFMUState (to overwrite)", s))
        return fmi3Error;
    if (!s && !(s = (SkState *)malloc(sizeof(SkState)))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    sk_state_take(s, &c->m, c->state, SK_GUID);
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    Instance *c = allowed(instance, "fmi3SetFMUState", S_ANY);
    SkState *s = (SkState *)FMUState;
    if (!c) return fmi3Error;
    NO_FMU_STATE(c, "fmi3SetFMUState");
    if (!our_state(c, "fmi3SetFMUState", s) || !usable_state(c, "fmi3SetFMUState", s, sizeof *s))
        return fmi3Error;
    sk_state_restore(&c->m, s);
    c->state = s->machine_state;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance *c = allowed(instance, "fmi3FreeFMUState", S_ANY);
    if (!c) return fmi3Error;
    if (FMUState && *FMUState) {
        if (!our_state(c, "fmi3FreeFMUState", *FMUState))
            return fmi3Error;
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    Instance *c = allowed(instance, "fmi3SerializedFMUStateSize", S_ANY);
    if (!c) return fmi3Error;
    NO_FMU_STATE(c, "fmi3SerializedFMUStateSize");
    if (!size) {
        logf_(c, fmi3Error, "logStatusError", "fmi3SerializedFMUStateSize: size is NULL");
        return fmi3Error;
    }
    if (!our_state(c, "fmi3SerializedFMUStateSize", FMUState))
        return fmi3Error;
    *size = sizeof(SkState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    Instance *c = allowed(instance, "fmi3SerializeFMUState", S_ANY);
    if (!c) return fmi3Error;
    NO_FMU_STATE(c, "fmi3SerializeFMUState");
    if (!our_state(c, "fmi3SerializeFMUState", FMUState))
        return fmi3Error;
    if (!serializedState || size < sizeof(SkState)) {
        logf_(c, fmi3Error, "logStatusError", "fmi3SerializeFMUState: %s buffer of %lu bytes "
              "(need %lu)", serializedState ? "a" : "a NULL", (unsigned long)size,
              (unsigned long)sizeof(SkState));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, sizeof(SkState));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    Instance *c = allowed(instance, "fmi3DeserializeFMUState", S_ANY);
    SkState tmp, *s;
    if (!c) return fmi3Error;
    NO_FMU_STATE(c, "fmi3DeserializeFMUState");
    if (!serializedState || !FMUState) {
        logf_(c, fmi3Error, "logStatusError", "fmi3DeserializeFMUState: %s is NULL",
              serializedState ? "FMUState" : "serializedState");
        return fmi3Error;
    }
    memset(&tmp, 0, sizeof tmp); /* aligned; a short blob is refused by its size */
    memcpy(&tmp, serializedState, size < sizeof tmp ? size : sizeof tmp);
    if (!usable_state(c, "fmi3DeserializeFMUState", &tmp, size))
        return fmi3Error;
    s = (SkState *)*FMUState;
    if (s && !our_state(c, "fmi3DeserializeFMUState (to overwrite)", s))
        return fmi3Error;
    if (!s && !(s = (SkState *)malloc(sizeof(SkState)))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    *s = tmp;
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    Instance *c = allowed(instance, "fmi3GetDirectionalDerivative", S_INIT | S_RUNNING | S_TERMINATED);
    if (!c) return fmi3Error;
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        logf_(c, fmi3Error, "logStatusError", "fmi3GetDirectionalDerivative: %lu seeds for %lu "
              "knowns, %lu sensitivities for %lu unknowns", (unsigned long)nSeed,
              (unsigned long)nKnowns, (unsigned long)nSensitivity, (unsigned long)nUnknowns);
        return fmi3Error;
    }
    return from_runtime(c, sk_directional_derivative(&c->m, unknowns, nUnknowns, knowns, nKnowns,
                                                     seed, sensitivity),
                        "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{ return unsupported(instance, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{ return unsupported(instance, "fmi3ExitConfigurationMode"); }

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{ return unsupported(instance, "fmi3EvaluateDiscreteStates"); }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    Instance *c = allowed(instance, "fmi3UpdateDiscreteStates", S_EVENT);
    if (!c) return fmi3Error;
    /* no discrete states: nothing changes at an event; the blocks' declared time events
       (sk_next_event) say when the next one is due */
    double te = sk_next_event(c->m.time, c->m.P);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = isfinite(te) ? fmi3True : fmi3False;
    if (nextEventTime) *nextEventTime = isfinite(te) ? te : 0.0;
    return fmi3OK;
}

/* ---- model exchange (instances from fmi3InstantiateModelExchange) ---- */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    Instance *c = allowed(instance, "fmi3EnterContinuousTimeMode", S_EVENT);
    if (!c) return fmi3Error;
    c->state = S_CONT;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    Instance *c = allowed(instance, "fmi3CompletedIntegratorStep", S_CONT);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi3Error;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    Instance *c = allowed(instance, "fmi3SetTime", S_EVENT | S_CONT);
    if (!c) return fmi3Error;
    if (!isfinite(time)) {
        logf_(c, fmi3Error, "logStatusError", "fmi3SetTime: time %g is not finite", time);
        return fmi3Error;
    }
    c->m.time = time;
    c->m.dirty = 1;
    return fmi3OK;
}

static int count_ok(Instance *c, const char *fn, size_t n, const void *array)
{
    if (n != (size_t)SK_NX || (n > 0 && !array)) {
        logf_(c, fmi3Error, "logStatusError", "%s: %lu values, %s has %d continuous states", fn,
              (unsigned long)n, SK_MODEL_NAME, SK_NX);
        return 0;
    }
    return 1;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    Instance *c = allowed(instance, "fmi3SetContinuousStates", S_EVENT | S_CONT);
    size_t i;
    if (!c || !count_ok(c, "fmi3SetContinuousStates", nContinuousStates, continuousStates))
        return fmi3Error;
    for (i = 0; i < nContinuousStates; i++) {
        if (!isfinite(continuousStates[i])) {
            logf_(c, fmi3Error, "logStatusError", "fmi3SetContinuousStates: %s = %g is not "
                  "finite", sk_var_name[sk_x_vr[i]], continuousStates[i]);
            return fmi3Error;
        }
    }
    for (i = 0; i < nContinuousStates; i++)
        c->m.X[i] = continuousStates[i];
    c->m.dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    Instance *c = allowed(instance, "fmi3GetContinuousStateDerivatives", S_ME_READ);
    size_t i;
    int status;
    if (!c || !count_ok(c, "fmi3GetContinuousStateDerivatives", nContinuousStates, derivatives))
        return fmi3Error;
    status = sk_derivatives(&c->m);
    if (status != SK_OK)
        return from_runtime(c, status, "fmi3GetContinuousStateDerivatives");
    for (i = 0; i < nContinuousStates; i++)
        derivatives[i] = c->m.DX[i];
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    Instance *c = allowed(instance, "fmi3GetEventIndicators", S_ME_READ);
    if (!c) return fmi3Error;
    if (nEventIndicators != (size_t)SK_NG_DECLARED || (nEventIndicators > 0 && !eventIndicators)) {
        logf_(c, fmi3Error, "logStatusError", "fmi3GetEventIndicators: %lu asked, %s has %d "
              "event indicators", (unsigned long)nEventIndicators, SK_MODEL_NAME,
              SK_NG_DECLARED);
        return fmi3Error;
    }
    if (nEventIndicators == 0)
        return fmi3OK;
    return from_runtime(c, sk_event_indicators(&c->m, eventIndicators),
                        "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    Instance *c = allowed(instance, "fmi3GetContinuousStates", S_ME_READ);
    size_t i;
    int status;
    if (!c || !count_ok(c, "fmi3GetContinuousStates", nContinuousStates, continuousStates))
        return fmi3Error;
    status = sk_refresh(&c->m); /* in initialization mode: states from the *_start values */
    if (status != SK_OK)
        return from_runtime(c, status, "fmi3GetContinuousStates");
    for (i = 0; i < nContinuousStates; i++)
        continuousStates[i] = c->m.X[i];
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    Instance *c = allowed(instance, "fmi3GetNominalsOfContinuousStates", S_INSTANTIATED | S_ME_READ);
    size_t i;
    if (!c || !count_ok(c, "fmi3GetNominalsOfContinuousStates", nContinuousStates, nominals))
        return fmi3Error;
    for (i = 0; i < nContinuousStates; i++)
        nominals[i] = sk_x_nominal[i];
    return fmi3OK;
}

static int not_null(Instance *c, const char *fn, const void *p, const char *what)
{
    if (!p)
        logf_(c, fmi3Error, "logStatusError", "%s: %s is NULL", fn, what);
    return p != NULL;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    Instance *c = allowed(instance, "fmi3GetNumberOfEventIndicators", S_ANY);
    if (!c || !not_null(c, "fmi3GetNumberOfEventIndicators", nEventIndicators,
                        "nEventIndicators"))
        return fmi3Error;
    *nEventIndicators = (size_t)SK_NG_DECLARED;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    Instance *c = allowed(instance, "fmi3GetNumberOfContinuousStates", S_ANY);
    if (!c || !not_null(c, "fmi3GetNumberOfContinuousStates", nContinuousStates,
                        "nContinuousStates"))
        return fmi3Error;
    *nContinuousStates = (size_t)SK_NX;
    return fmi3OK;
}

/* ---- co-simulation ---- */
fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{ return unsupported(instance, "fmi3EnterStepMode"); }

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences; (void)orders; (void)values; (void)nValues;
    if (nValueReferences == 0)
        return allowed(instance, "fmi3GetOutputDerivatives", S_STEP | S_TERMINATED | S_ERROR)
            ? fmi3OK : fmi3Error;
    return unsupported(instance, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance *c = allowed(instance, "fmi3DoStep", S_STEP);
    double t = currentCommunicationPoint, h = communicationStepSize;
    int n, status;
    fmi3Status result;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi3Error;
    if (!isfinite(t) || fabs(t - c->m.time) > 1e-9 * (1.0 + fabs(t))) {
        logf_(c, fmi3Error, "logStatusError", "fmi3DoStep: communication point %.17g s is not "
              "the FMU's time %.17g s", t, c->m.time);
        return fmi3Error;
    }
    /* DOPRI5 chooses its own steps (solver_step and max_substeps do not apply) */
    n = 1;
    status = c->stepping.dopri5 ? sk_check_step(&c->m, h) : sk_substeps(&c->m, t, h, &n);
    if (status == SK_OK)
        status = sk_step(&c->m, &c->stepping, t, h, n, t + h, SK_LEAN_STAGES);
    result = from_runtime(c, status, "fmi3DoStep");
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = result == fmi3OK ? t + h : t;
    return result;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
