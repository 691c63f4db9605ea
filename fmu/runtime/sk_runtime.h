/* skidsteer-cosim runtime: the model instance, fixed-step RK4 and variable access shared by
   the FMI 2.0 and FMI 3.0 co-simulation wrappers and the in-process compiled engine.
   Needs only libc and libm. No global mutable state: every instance is independent. */
#ifndef SK_RUNTIME_H
#define SK_RUNTIME_H

#include <stddef.h>
#include <string.h>
#include "sk_model.h"

/* a and b are the same double bit for bit: f(a) is then f(b) (the generated stage shares a
   costly call between arguments that turn out equal, fmu/stage.py _share_calls) */
static inline int sk_same(double a, double b)
{
    unsigned long long x, y;
    memcpy(&x, &a, sizeof x);
    memcpy(&y, &b, sizeof y);
    return x == y;
}

/* zero-length arrays are not C: size at least 1 */
#define SK_DIM(n) ((n) > 0 ? (n) : 1)

/* status codes of the runtime functions */
#define SK_OK 0
#define SK_ERROR 1          /* bad call or argument: m->msg says why */
#define SK_NONFINITE 2      /* a NaN/inf appeared: m->msg, m->fail_* say where */
#define SK_NESTED 3         /* a nested FMU returned Discard/Error/Fatal: m->msg names it */
#define SK_NOTICE 4         /* done; m->msg holds a notice for the host's log (status OK) */
/* the log category of the FMI wrappers' notices (SK_NOTICE), declared in the model description
   (fmu.export LOG_CATEGORIES) */
#define SK_LOG_NOTICE "logStatusWarning"

/* number of event indicators (sk_indicators); 0 unless sk_model.h says */
#ifndef SK_NG
#define SK_NG 0
#endif

/* the event indicators an FMU declares: those of the model-exchange interface */
#define SK_NG_DECLARED (SK_MODEL_EXCHANGE ? SK_NG : 0)

/* number of external FMUs nested in the model (sk_nest.c); 0 unless sk_model.h says */
#ifndef SK_NFMU
#define SK_NFMU 0
#endif

/* m->dirty: the outputs are stale but DX holds the derivatives at (time, X) (a step of
   sk_advance_mode with SK_STATES_ONLY) */
#define SK_DIRTY_OUTPUTS 2

/* modes of sk_advance_mode (bits) */
#define SK_LEAN_STAGES 1    /* RK4 stages no one reads the outputs of: derivatives only */
#define SK_STATES_ONLY 2    /* after the step, the derivatives only (outputs left stale) */
#define SK_NO_OUTPUTS 4     /* after the step nothing (RK4 only): the caller evaluates the
                               derivatives and outputs at the step's end (sk_stage_cut) */

/* the compiled engine with a stage cut (sk_engine.c) evaluates the whole stage at an output
   point at least this many steps after the last time it did (and at the start and the stop) */
#define SK_WHOLE_STAGE_EVERY 1000

/* which value failed: an output (index into Y) or a state (index into X) */
#define SK_FAIL_OUTPUT 1
#define SK_FAIL_STATE 2
#define SK_FAIL_NESTED 3   /* a nested FMU (index into sk_nest_info) */

/* codes of the generated variable table */
#define SK_ARRAY_T 0
#define SK_ARRAY_P 1
#define SK_ARRAY_U 2
#define SK_ARRAY_Y 3
#define SK_ARRAY_X 4
#define SK_ARRAY_DX 5       /* state derivatives (model exchange: der(x) variables) */
#define SK_ARRAY_G 6        /* event indicators (model exchange) */
#define SK_CAUS_INDEPENDENT 0
#define SK_CAUS_PARAMETER 1
#define SK_CAUS_INPUT 2
#define SK_CAUS_OUTPUT 3
#define SK_CAUS_LOCAL 4

#define SK_MAGIC 0x534b4d31u /* "SKM1": tags a model instance */
#define SK_STATE_MAGIC 0x534b5332u /* "SKS2": tags an FMU state (SkState) */

typedef struct {
    unsigned magic;
    double time;                 /* [s] */
    int running;                 /* 0: states follow the *_start parameters (before/at init) */
    int dirty;                   /* outputs must be re-evaluated before they are read;
                                    SK_DIRTY_OUTPUTS: only they, DX is that at (time, X) */
    double P[SK_DIM(SK_NP)];
    double X[SK_DIM(SK_NX)];
    double U[SK_DIM(SK_NU)];
    double Y[SK_DIM(SK_NY)];
    double DX[SK_DIM(SK_NX)];    /* derivatives at (time, X), evaluated with the outputs */
    /* the parts of sk_stage that change less often than it is evaluated (no nested FMUs) */
    double K[SK_DIM(SK_NK)];     /* constants: set by the refresh while not running; after
                                    that, the parameters they come from are fixed */
    double TF[SK_DIM(SK_NTF)];   /* time functions at time tf_time (NaN: none): all of them
                                    if tf_all, else those the derivatives read (the others
                                    stale) */
    double tf_time;
    int tf_all;
    /* RK4 work */
    double k1[SK_DIM(SK_NX)], k2[SK_DIM(SK_NX)], k3[SK_DIM(SK_NX)], k4[SK_DIM(SK_NX)];
    double xs[SK_DIM(SK_NX)];
    /* Dormand-Prince 5(4) work (sk_dopri5): three more stages and the new state */
    double k5[SK_DIM(SK_NX)], k6[SK_DIM(SK_NX)], k7[SK_DIM(SK_NX)], x5[SK_DIM(SK_NX)];
    /* stepping carried from one macro step to the next (sk_step): the Dormand-Prince step to
       try next [s] (0: none yet) and the blocks' next time event found last [s] (-HUGE_VAL:
       none looked up yet; valid while it lies ahead: events depend on time and fixed
       parameters only) */
    double h_next, te_next;
    /* state events (sk_step with land): the indicators at g_time (NaN: none), and the work of
       locating a crossing (the states, derivatives and indicators at the piece's start, at
       the bracket's low end, at its high end and at a trial) */
    double G[SK_DIM(SK_NG)], g_time;
    double ev_x0[SK_DIM(SK_NX)], ev_dx0[SK_DIM(SK_NX)], ev_xlo[SK_DIM(SK_NX)],
        ev_dxlo[SK_DIM(SK_NX)];
    double ev_g0[SK_DIM(SK_NG)], ev_glo[SK_DIM(SK_NG)], ev_ghi[SK_DIM(SK_NG)],
        ev_gt[SK_DIM(SK_NG)];
    /* failure report */
    int fail_kind, fail_index;
    double fail_time, fail_value;
    char msg[512];
    void *nest;                  /* nested FMU instances (sk_nest.c), NULL without any */
} SkModel;

/* An FMU state (FMI get/set/serialize): the instance and the wrapper's state machine, tied
   to one model by `identity` (a hash of its GUID) and guarded by a checksum of everything
   after it. Its bytes are the serialized form. The leading fields come first so that a state
   of another model is recognized from them alone, before its body is read. */
typedef struct {
    unsigned magic;              /* SK_STATE_MAGIC */
    unsigned size;               /* sizeof(SkState) */
    unsigned long long identity; /* sk_hash of the model's GUID / instantiation token */
    unsigned long long checksum; /* sk_hash of the bytes from machine_state to the end */
    int machine_state;           /* the FMI wrapper's state (instantiated, step mode...) */
    SkModel m;
} SkState;

/* generated (sk_model.c) */
/* models without nested FMUs: the constants (functions of fixed parameters only), the time
   functions (of time and fixed parameters only) and the outputs, connected inputs and state
   derivatives at (t, X) */
void sk_constants(const double *P, double *K);
void sk_time_functions(double t, const double *P, const double *K, double *TF);
/* the time functions sk_derivatives_only reads (the lines of sk_time_functions they need: the
   same bits), the other TF elements left as they were */
void sk_derivative_time_functions(double t, const double *P, const double *K, double *TF);
void sk_stage(double t, const double *X, double *U, double *Y, const double *P, const double *K,
              const double *TF, double *DX);
/* the derivatives of sk_stage alone (the lines of sk_stage they need: the same bits) */
void sk_derivatives_only(double t, const double *X, const double *U, const double *P,
                         const double *K, const double *TF, double *DX);
void sk_start(const double *P, double *X, double *U);
/* sk_stage cut to the state derivatives and some outputs, no U stores (the lines of sk_stage
   they need: the same bits): generated per recorded selection (fmu/stage_cut.py stage_cut_source)
   into a library of its own, whose function the compiled engine is handed */
typedef void (*SkStageFn)(double t, const double *X, const double *U, double *Y,
                          const double *P, const double *K, const double *TF, double *DX);
/* the earliest time event of the blocks strictly after t [s], HUGE_VAL if none */
double sk_next_event(double t, const double *P);
/* the SK_NG event indicators at (t, X) into G (state events: the switching functions of the
   blocks' Piecewise conditions); U: the connected inputs of the stage at (t, X) */
void sk_indicators(double t, const double *X, const double *U, const double *P, double *G);
void sk_directional(double t, const double *X, double *U, const double *P, const double *Y,
                    const double *dX, double *dU, double *dY, double *C, double *D);
extern const double sk_p_default[SK_DIM(SK_NP)], sk_p_min[SK_DIM(SK_NP)], sk_p_max[SK_DIM(SK_NP)];
extern const int sk_p_flags[SK_DIM(SK_NP)];
extern const double sk_u_default[SK_DIM(SK_NU)];
extern const int sk_var_array[SK_NVARS], sk_var_index[SK_NVARS], sk_var_causality[SK_NVARS];
extern const int sk_y_vr[SK_DIM(SK_NY)], sk_x_vr[SK_DIM(SK_NX)];
extern const int sk_y_order[SK_DIM(SK_NY)]; /* the outputs in the plan's evaluation order */
extern const double sk_x_nominal[SK_DIM(SK_NX)];
extern const char *const sk_var_name[SK_NVARS];

/* runtime (sk_runtime.c) */
void sk_init(SkModel *m, double start_time);
int sk_reset(SkModel *m); /* fmiReset: defaults back, nested FMUs reset */
int sk_refresh(SkModel *m);
int sk_outputs(SkModel *m, double t);
int sk_derivatives(SkModel *m);
/* all_tf nonzero: `cut` reads time functions sk_derivatives_only does not (the stage cut's
   sk_stage_cut_all_time_functions) */
void sk_stage_cut(SkModel *m, SkStageFn cut, int all_tf);
int sk_event_indicators(SkModel *m, double *g); /* the SK_NG indicators at (time, X) */
int sk_advance(SkModel *m, double t, double h, int substeps, double t_end);
int sk_advance_mode(SkModel *m, double t, double h, int substeps, double t_end, int mode);
int sk_dopri5(SkModel *m, double t, double t_end, double rtol, double atol, double *h_next,
              int mode);
int sk_check_step(SkModel *m, double h); /* a communication step: finite and >= 0 */
int sk_substeps(SkModel *m, double t, double h, int *n);
/* how macro steps are integrated (sk_step): fixed-step RK4 (`substeps` per macro step) or,
   dopri5 nonzero, Dormand-Prince 5(4) with error control (rtol, atol); land nonzero: split
   at the blocks' time events (sk_next_event) */
typedef struct {
    int land, dopri5;
    double rtol, atol;
} SkStepping;
void sk_stepping_reset(SkModel *m); /* forget h_next, te_next, G (a new run) */
/* the stepping of an instance given the importer's relative tolerance (FMI toleranceDefined):
   SK_OK, SK_NOTICE (RK4: ignored, m->msg says so) or SK_ERROR (m->msg says why) */
int sk_stepping_tolerance(SkModel *m, SkStepping *s, const SkStepping *exported,
                          double tolerance);
int sk_step(SkModel *m, const SkStepping *s, double t, double h, int substeps, double t_end,
            int mode);
int sk_get_real(SkModel *m, const unsigned *vr, size_t n, double *values);
int sk_set_real(SkModel *m, const unsigned *vr, size_t n, const double *values, int allow_params);
int sk_directional_derivative(SkModel *m, const unsigned *unknowns, size_t n_unknowns,
                              const unsigned *knowns, size_t n_knowns, const double *seed,
                              double *sensitivity);
unsigned long long sk_hash(const void *data, size_t n);
void sk_state_take(SkState *s, const SkModel *m, int machine_state, const char *guid);
const char *sk_state_foreign(const SkState *s, size_t size, const char *guid);
int sk_state_check(SkModel *m, const SkState *s, size_t size, const char *guid,
                   int machine_states);
void sk_state_restore(SkModel *m, const SkState *s);

#if SK_NFMU > 0
/* ---- nested external FMUs (FMI 2.0 / 3.0 co-simulation), sk_nest.c ---- */
#define SK_NEST_REAL 0
#define SK_NEST_INTEGER 1
#define SK_NEST_BOOLEAN 2
/* FMI 3.0 only (INTEGER is Int32 there) */
#define SK_NEST_FLOAT32 3
#define SK_NEST_INT8 4
#define SK_NEST_UINT8 5
#define SK_NEST_INT16 6
#define SK_NEST_UINT16 7
#define SK_NEST_UINT32 8
#define SK_NEST_INT64 9
#define SK_NEST_UINT64 10
typedef struct {
    unsigned vr;
    int type;                    /* SK_NEST_REAL, _INTEGER, _BOOLEAN, ... (FMI type) */
    int index;                   /* into U (inputs) or Y (outputs) */
    double scale, offset;        /* ours = scale * FMU's + offset */
    const char *name;            /* the FMU's variable name */
} SkNestVar;
typedef struct {
    unsigned vr;
    int type;
    double value;
    const char *name;
} SkNestStart;
typedef struct {
    int fmi_version;             /* 2 or 3 (co-simulation) */
    const char *instance;        /* component name = folder under the resource root */
    const char *file;            /* the FMU file it came from (for messages) */
    const char *identifier, *guid; /* binary: binaries/<platform>/<identifier>.so|.dll */
    int n_in, n_out, n_start;
    const SkNestVar *in, *out;
    const SkNestStart *start;
    int tolerance_defined;       /* the relative tolerance its component was loaded with */
    double tolerance;            /* (fmu.load's: the DefaultExperiment's by default), given
                                    to its setupExperiment / enterInitializationMode */
} SkNestInfo;
/* generated (sk_model.c) */
extern const SkNestInfo sk_nest_info[SK_NFMU];
int sk_mixed_outputs(SkModel *m, double t);
/* one macro step from t over h, ending at t_end (the host's end time, which t + h may miss
   by a rounding); n: RK4 steps per macro step of every native block, times the block's own
   substeps */
int sk_mixed_step(SkModel *m, double t, double h, double t_end, int n);
/* runtime (sk_nest.c) */
typedef void (*SkNestLogger)(void *env, int status, const char *category, const char *text);
int sk_nest_open(SkModel *m, const char *resource_location, SkNestLogger logger, void *env,
                 int logging_on);
void sk_nest_close(SkModel *m);
int sk_nest_begin(SkModel *m, double start_time);
int sk_nest_reset(SkModel *m);
void sk_nest_terminate(SkModel *m);
int sk_nest_write(SkModel *m, int f, double t);
int sk_nest_read(SkModel *m, int f, double t, const int *which, int n);
int sk_nest_step(SkModel *m, int f, double t, double h);
const char *sk_nest_log(SkModel *m, int *warnings);
typedef void (*SkDerivFn)(double t, const double *x, const double *u, const double *p, double *dx);
void sk_rk4_held(SkDerivFn f, double t, double h, int n, double *x, int nx, const double *u,
                 const double *p, SkModel *work);
#endif

#endif
