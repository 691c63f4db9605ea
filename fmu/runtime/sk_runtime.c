/* skidsteer-cosim runtime: instance setup, RK4 with outputs re-evaluated at every stage
   (as cosim.engines.MonolithicEngine interprets the plan of cosim.plan), variable access with
   checks, state serialization. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "sk_runtime.h"
#include "sk_math.h"

static const char *causality_name(int c)
{
    switch (c) {
    case SK_CAUS_INDEPENDENT: return "the independent variable";
    case SK_CAUS_PARAMETER: return "a parameter";
    case SK_CAUS_INPUT: return "an input";
    case SK_CAUS_OUTPUT: return "an output";
    default: return "a local variable";
    }
}

static int check_vr(SkModel *m, unsigned vr)
{
    if (vr >= (unsigned)SK_NVARS) {
        snprintf(m->msg, sizeof m->msg, "value reference %u does not exist (model %s has %d "
                 "variables, 0..%d)", vr, SK_MODEL_NAME, SK_NVARS, SK_NVARS - 1);
        return SK_ERROR;
    }
    return SK_OK;
}

void sk_init(SkModel *m, double start_time)
{
    memset(m, 0, sizeof *m);
    m->magic = SK_MAGIC;
    m->time = start_time;
    memcpy(m->P, sk_p_default, sizeof m->P);
    memcpy(m->U, sk_u_default, sizeof m->U);
    sk_start(m->P, m->X, m->U);
#if SK_NFMU == 0
    sk_constants(m->P, m->K);
    m->tf_time = NAN; /* no time functions evaluated yet */
#endif
    m->running = 0;
    m->dirty = 1;
    sk_stepping_reset(m);
}

void sk_stepping_reset(SkModel *m)
{
    m->h_next = 0.0;
    m->te_next = -HUGE_VAL;
    m->g_time = NAN;
}

/* The stepping of one FMU instance whose importer passed a relative `tolerance` (FMI
   toleranceDefined), from the `exported` one: Dormand-Prince takes rtol = tolerance and
   atol = the exported atol times tolerance / the exported rtol (the exported ratio kept, so
   the tolerance tightens the error of states near zero too; tolerance = the exported rtol
   gives the exported atol bit for bit); fixed-step RK4 keeps its step and returns SK_NOTICE
   with m->msg saying the tolerance is ignored. A tolerance that is not finite and > 0 (or
   whose atol would not be) is SK_ERROR, *s unchanged. */
int sk_stepping_tolerance(SkModel *m, SkStepping *s, const SkStepping *exported,
                          double tolerance)
{
    double atol;
    if (!(isfinite(tolerance) && tolerance > 0.0)) {
        snprintf(m->msg, sizeof m->msg, "tolerance %.9g is not a positive finite number",
                 tolerance);
        return SK_ERROR;
    }
    *s = *exported;
    if (!exported->dopri5) {
        snprintf(m->msg, sizeof m->msg, "tolerance %.9g ignored: %s integrates by fixed-step "
                 "RK4 at solver_step (exported without solver='dopri5')", tolerance,
                 SK_MODEL_NAME);
        return SK_NOTICE;
    }
    atol = exported->atol * (tolerance / exported->rtol);
    if (!(isfinite(atol) && atol > 0.0)) {
        snprintf(m->msg, sizeof m->msg, "tolerance %.9g gives the absolute tolerance %.9g "
                 "(exported atol %.9g x tolerance / exported rtol %.9g), not a positive finite "
                 "number", tolerance, atol, exported->atol, exported->rtol);
        return SK_ERROR;
    }
    s->rtol = tolerance;
    s->atol = atol;
    return SK_OK;
}

int sk_reset(SkModel *m)
{
#if SK_NFMU > 0
    void *nest = m->nest; /* the nested instances stay; they are reset, not reloaded */
    sk_init(m, 0.0);
    m->nest = nest;
    return sk_nest_reset(m);
#else
    sk_init(m, 0.0);
    return SK_OK;
#endif
}

/* SK_OK if every output is finite, else SK_NONFINITE, reporting the first that is not in
   the plan's evaluation order (sk_y_order): the rule of cosim.component.first_non_finite
   and check_outputs (its one home), which the Python engines apply group by group in that
   order; tests/test_rk4.py checks that both name the same output. The quick test runs at
   every stage: a sum with a NaN or an infinity in it is never finite (a finite sum can
   overflow: then the search finds nothing). Four partial sums keep the additions
   independent. */
static int check_outputs(SkModel *m, double t)
{
    const double *y = m->Y;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0, k;
    for (; i + 4 <= SK_NY; i += 4) {
        s0 += y[i]; s1 += y[i + 1]; s2 += y[i + 2]; s3 += y[i + 3];
    }
    for (; i < SK_NY; i++)
        s0 += y[i];
    if (isfinite((s0 + s1) + (s2 + s3)))
        return SK_OK;
    for (k = 0; k < SK_NY; k++) {
        i = sk_y_order[k];
        if (!isfinite(y[i])) {
            m->fail_kind = SK_FAIL_OUTPUT;
            m->fail_index = i;
            m->fail_time = t;
            m->fail_value = y[i];
            snprintf(m->msg, sizeof m->msg, "%s is %g at t = %.9g s", sk_var_name[sk_y_vr[i]],
                     y[i], t);
            return SK_NONFINITE;
        }
    }
    return SK_OK;
}

#if SK_NFMU == 0
/* the time functions at t: those of the last stage if it was at the same t */
static void time_functions_at(SkModel *m, double t)
{
    if (t != m->tf_time || !m->tf_all) { /* also when tf_time is NaN: none yet */
        sk_time_functions(t, m->P, m->K, m->TF);
        m->tf_time = t;
        m->tf_all = 1;
    }
}

/* the time functions the derivatives read at t (sk_derivative_time_functions: the values of
   time_functions_at bit for bit): those of the last stage if it was at the same t; the
   others are then stale (tf_all 0) until time_functions_at evaluates them all */
static void derivative_time_functions_at(SkModel *m, double t)
{
    if (t != m->tf_time) {
        sk_derivative_time_functions(t, m->P, m->K, m->TF);
        m->tf_time = t;
        m->tf_all = 0;
    }
}

/* The stage at (t, x): outputs and connected inputs into m->Y and m->U, derivatives into dx;
   SK_NONFINITE if an output is not finite. The time functions are those of the last stage if
   it was at the same t (RK4's two midpoint stages; its last stage and the refresh after the
   step, often). */
static int stage(SkModel *m, double t, const double *x, double *dx)
{
    time_functions_at(m, t);
    sk_stage(t, x, m->U, m->Y, m->P, m->K, m->TF, dx);
    return check_outputs(m, t);
}

/* 1 if the SK_NX values v are all finite: a sum with a NaN or an infinity in it is never
   finite (a finite sum can overflow: then a caller's search finds nothing); two partial sums
   keep the additions independent */
static int states_finite(const double *v)
{
    double s0 = 0.0, s1 = 0.0;
    int i = 0;
    for (; i + 2 <= SK_NX; i += 2) {
        s0 += v[i]; s1 += v[i + 1];
    }
    for (; i < SK_NX; i++)
        s0 += v[i];
    return isfinite(s0 + s1);
}

/* The derivatives alone at (t, x) into dx (sk_derivatives_only: the values of stage() bit
   for bit, without the outputs no derivative needs). If one is not finite, the whole stage
   is evaluated again, so that a non-finite output is reported as stage() reports it; an
   output that feeds no derivative is checked where the outputs are evaluated (the output
   points). */
static int derivatives_at(SkModel *m, double t, const double *x, double *dx)
{
    derivative_time_functions_at(m, t);
    sk_derivatives_only(t, x, m->U, m->P, m->K, m->TF, dx);
    if (states_finite(dx))
        return SK_OK;
    return stage(m, t, x, dx);
}

/* The derivatives and the outputs that `cut` evaluates (a stage cut, SkStageFn: the lines of
   sk_stage they need, the same bits) at (m->time, X); the other outputs and the connected
   inputs are left stale (m->dirty = SK_DIRTY_OUTPUTS: DX holds the derivatives). The caller
   checks what it reads and evaluates the whole stage (sk_refresh with m->dirty = 1) to
   report a non-finite value as the stage reports it. all_tf: `cut` reads time functions
   that the derivatives do not. */
void sk_stage_cut(SkModel *m, SkStageFn cut, int all_tf)
{
    if (all_tf)
        time_functions_at(m, m->time);
    else
        derivative_time_functions_at(m, m->time);
    cut(m->time, m->X, m->U, m->Y, m->P, m->K, m->TF, m->DX);
    m->dirty = SK_DIRTY_OUTPUTS;
}
#endif

int sk_outputs(SkModel *m, double t)
{
#if SK_NFMU > 0
    int status = sk_mixed_outputs(m, t); /* native groups and nested FMUs, the plan's order */
    if (status != SK_OK)
        return status;
    return check_outputs(m, t);
#else
    return stage(m, t, m->X, m->DX); /* the derivatives at (time, X) come with the outputs */
#endif
}

int sk_refresh(SkModel *m)
{
    int status;
    if (!m->dirty)
        return SK_OK;
    if (!m->running) { /* parameters may still change: states and constants follow them */
        sk_start(m->P, m->X, m->U);
#if SK_NFMU == 0
        sk_constants(m->P, m->K);
        m->tf_time = NAN;
#endif
    }
    status = sk_outputs(m, m->time);
    if (status == SK_OK)
        m->dirty = 0;
    return status;
}

#if SK_NFMU > 0
/* A model nesting FMUs is co-simulation only (see sk_nest.c): no derivatives to ask for. */
int sk_derivatives(SkModel *m)
{
    snprintf(m->msg, sizeof m->msg, "%s nests external FMUs: it is co-simulation only and has "
             "no state derivatives", SK_MODEL_NAME);
    return SK_ERROR;
}
#else
int sk_derivatives(SkModel *m)
{
    int status = sk_refresh(m), i; /* it evaluates the derivatives with the outputs */
    if (status != SK_OK)
        return status;
    for (i = 0; i < SK_NX; i++) {
        if (!isfinite(m->DX[i])) {
            m->fail_kind = SK_FAIL_STATE;
            m->fail_index = i;
            m->fail_time = m->time;
            m->fail_value = m->DX[i];
            snprintf(m->msg, sizeof m->msg, "derivative of %s is %g at t = %.9g s",
                     sk_var_name[sk_x_vr[i]], m->DX[i], m->time);
            return SK_NONFINITE;
        }
    }
    return SK_OK;
}
#endif

int sk_event_indicators(SkModel *m, double *g)
{
    int status = sk_refresh(m); /* the stage at (time, X): the connected inputs U */
    if (status == SK_OK)
        sk_indicators(m->time, m->X, m->U, m->P, g);
    return status;
}

/* Number of RK4 substeps of a communication step h from t: h / solver_step rounded to the
   nearest integer when it is within rounding of one, else rounded up. A host passes h as a
   difference of its times (fmpy: (n+1) dt - n dt; OMSimulator: stopTime - time, time
   accumulated), each time rounded to eps |t|: the ratio is off by about eps |t| /
   solver_step (4e-10 at t = 1e4 s with solver_step = 1 ms), which must not turn one substep
   into two. The bound max_substeps is checked before any work starts. */
int sk_check_step(SkModel *m, double h)
{
    if (!(h >= 0.0) || !isfinite(h)) {
        snprintf(m->msg, sizeof m->msg, "communication step %g s must be finite and >= 0", h);
        return SK_ERROR;
    }
    return SK_OK;
}

int sk_substeps(SkModel *m, double t, double h, int *n)
{
    double step = m->P[SK_P_STEP], limit = m->P[SK_P_MAX_SUBSTEPS], ratio, nearest, count;
    if (sk_check_step(m, h) != SK_OK)
        return SK_ERROR;
    ratio = h / step;
    nearest = floor(ratio + 0.5);
    if (nearest >= 1.0 &&
        fabs(ratio - nearest) <= 1e-12 * ratio + 4.0 * DBL_EPSILON * (fabs(t) + h) / step)
        count = nearest;
    else
        count = ceil(ratio);
    if (count < 1.0)
        count = 1.0; /* h = 0: nothing to integrate */
    if (!(count <= limit)) {
        snprintf(m->msg, sizeof m->msg, "communication step %g s from t = %.9g s needs %.6g RK4 "
                 "substeps of solver_step = %g s, more than max_substeps = %.6g (a parameter): "
                 "take shorter communication steps or raise max_substeps", h, t, count, step,
                 limit);
        return SK_ERROR;
    }
    *n = (int)count;
    return SK_OK;
}

#if SK_NFMU > 0
/* Held-input co-simulation of native blocks and nested FMUs, as cosim.engines.CosimEngine
   (Gauss-Seidel): the generated sk_mixed_step steps every component in the plan's order
   (cosim.plan, its steps and refreshes), then all outputs are evaluated at t_end. */
int sk_advance_mode(SkModel *m, double t, double h, int substeps, double t_end, int mode)
{
    (void)mode; /* the held-input steps have no stage to lean */
    return sk_advance(m, t, h, substeps, t_end);
}

/* no landing or DOPRI5 with nested FMUs (fmu.stepping refuses them): held-input steps */
int sk_step(SkModel *m, const SkStepping *s, double t, double h, int substeps, double t_end,
            int mode)
{
    (void)s;
    return sk_advance_mode(m, t, h, substeps, t_end, mode);
}

int sk_advance(SkModel *m, double t, double h, int substeps, double t_end)
{
    if (h > 0.0) {
        int status = sk_mixed_step(m, t, h, t_end, substeps);
        if (status != SK_OK)
            return status;
    }
    m->time = t_end;
    m->dirty = 1;
    return sk_refresh(m);
}
#else
int sk_advance(SkModel *m, double t, double h, int substeps, double t_end)
{
    return sk_advance_mode(m, t, h, substeps, t_end, SK_LEAN_STAGES);
}

/* 1 (and the failure recorded in m) if a state is not finite after a step ending at t_end. */
static int check_states(SkModel *m, double t_end)
{
    int i;
    for (i = 0; i < SK_NX; i++) {
        if (!isfinite(m->X[i])) {
            m->fail_kind = SK_FAIL_STATE;
            m->fail_index = i;
            m->fail_time = t_end;
            m->fail_value = m->X[i];
            snprintf(m->msg, sizeof m->msg, "state %s is %g at t = %.9g s",
                     sk_var_name[sk_x_vr[i]], m->X[i], t_end);
            return 1;
        }
    }
    return 0;
}

typedef int (*SkEval)(SkModel *, double, const double *, double *);

/* `substeps` RK4 steps of dt from t, each stage by `eval` (nonzero: not finite, reported):
   the operation order of blocks.rk4 (STAGES, UPDATE: its one home), so results agree with
   the Python engines to rounding; tests/test_rk4.py checks it bit for bit */
static inline int rk4_steps(SkModel *m, double t, double dt, int substeps, SkEval eval)
{
    double *X = m->X, *k1 = m->k1, *k2 = m->k2, *k3 = m->k3, *k4 = m->k4, *xs = m->xs;
    int i, k;
    for (k = 0; k < substeps; k++) {
        double tk = t + k * dt;
        if (k == 0 && t == m->time) {
            /* k1 = the derivatives at (time, X), which the refresh at the end of the
               previous step already evaluated (again only if an input changed since) */
            if (m->dirty != SK_DIRTY_OUTPUTS) {
                int status = sk_refresh(m);
                if (status != SK_OK) return status;
            }
            memcpy(k1, m->DX, sizeof(double) * SK_NX);
        } else if (eval(m, tk, X, k1)) return SK_NONFINITE;
        for (i = 0; i < SK_NX; i++) xs[i] = X[i] + dt / 2 * k1[i];
        if (eval(m, tk + dt / 2, xs, k2)) return SK_NONFINITE;
        for (i = 0; i < SK_NX; i++) xs[i] = X[i] + dt / 2 * k2[i];
        if (eval(m, tk + dt / 2, xs, k3)) return SK_NONFINITE;
        for (i = 0; i < SK_NX; i++) xs[i] = X[i] + dt * k3[i];
        if (eval(m, tk + dt, xs, k4)) return SK_NONFINITE;
        for (i = 0; i < SK_NX; i++) X[i] = X[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    return SK_OK;
}

/* The derivatives alone at (t, x), unchecked: a non-finite derivative makes the states
   non-finite (x + dt * NaN or inf never is finite), which sk_advance_mode finds after the
   step and then runs the step again with derivatives_at, which reports it */
static int derivatives_unchecked(SkModel *m, double t, const double *x, double *dx)
{
    derivative_time_functions_at(m, t);
    sk_derivatives_only(t, x, m->U, m->P, m->K, m->TF, dx);
    return 0;
}

/* RK4 from t over h in `substeps` equal substeps, ending at t_end. Modes (bits):
   SK_LEAN_STAGES: the stages evaluate the derivatives alone (derivatives_at), else the whole
   stage (the outputs at every stage; the same states bit for bit); SK_STATES_ONLY: after the
   step only the derivatives at (t_end, X) are evaluated (the next step's first stage), the
   outputs are left stale (m->dirty = SK_DIRTY_OUTPUTS) for a refresh at an output point;
   SK_NO_OUTPUTS (without SK_STATES_ONLY): nothing after the step (m->dirty = 1), the caller
   evaluates the derivatives and the outputs it needs there (sk_stage_cut). Lean stages run
   unchecked first (derivatives_unchecked); a step ending non-finite runs again on the
   checking path, which reports it. */
int sk_advance_mode(SkModel *m, double t, double h, int substeps, double t_end, int mode)
{
    double *X = m->X;
    double dt = h / substeps;
    int status;
    if (SK_NX > 0 && h > 0.0) {
        if (mode & SK_LEAN_STAGES) { /* unchecked first: one finite sum for the checks */
            double x0[SK_DIM(SK_NX)];
            memcpy(x0, X, sizeof(double) * SK_NX);
            status = rk4_steps(m, t, dt, substeps, derivatives_unchecked);
            if (status != SK_OK) /* a refresh's failure, as the checking path has it */
                return status;
            if (!states_finite(X)) { /* again from x0 on the checking path, which reports */
                memcpy(X, x0, sizeof(double) * SK_NX);
                status = rk4_steps(m, t, dt, substeps, derivatives_at);
                if (status != SK_OK) return status;
                if (check_states(m, t_end)) return SK_NONFINITE;
            }
        } else {
            status = rk4_steps(m, t, dt, substeps, stage);
            if (status != SK_OK) return status;
            if (check_states(m, t_end)) return SK_NONFINITE;
        }
        if (mode & SK_STATES_ONLY) {
            m->time = t_end;
            m->dirty = SK_DIRTY_OUTPUTS;
            return derivatives_at(m, t_end, X, m->DX);
        }
    }
    m->time = t_end; /* the caller's exact end time, not t + h rounded */
    m->dirty = 1;
    if (mode & SK_NO_OUTPUTS) /* the caller evaluates them (sk_stage_cut) */
        return SK_OK;
    return sk_refresh(m);
}

/* Dormand-Prince 5(4) from t to t_end with error control (the local error of the 4th-order
   embedded solution within atol + rtol |x| per state, RMS over the states) and the 5th-order
   solution kept; *h_next: the step to try first (<= 0: chosen here), on return the step to
   try next. The last step ends at t_end exactly. The last stage is the derivative at the new
   state (first same as last), so a step costs six derivative evaluations. `mode` as
   sk_advance_mode (its stages are always the derivatives alone). */
int sk_dopri5(SkModel *m, double t, double t_end, double rtol, double atol, double *h_next,
              int mode)
{
    static const double a21 = 1.0 / 5, a31 = 3.0 / 40, a32 = 9.0 / 40, a41 = 44.0 / 45,
        a42 = -56.0 / 15, a43 = 32.0 / 9, a51 = 19372.0 / 6561, a52 = -25360.0 / 2187,
        a53 = 64448.0 / 6561, a54 = -212.0 / 729, a61 = 9017.0 / 3168, a62 = -355.0 / 33,
        a63 = 46732.0 / 5247, a64 = 49.0 / 176, a65 = -5103.0 / 18656, b1 = 35.0 / 384,
        b3 = 500.0 / 1113, b4 = 125.0 / 192, b5 = -2187.0 / 6784, b6 = 11.0 / 84,
        e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920, e5 = -17253.0 / 339200,
        e6 = 22.0 / 525, e7 = -1.0 / 40;
    double *X = m->X, *k1 = m->k1, *k2 = m->k2, *k3 = m->k3, *k4 = m->k4, *k5 = m->k5,
        *k6 = m->k6, *k7 = m->k7, *xs = m->xs, *x5 = m->x5;
    double h = *h_next;
    int i, status;
    if (!(rtol > 0.0) || !(atol > 0.0)) {
        snprintf(m->msg, sizeof m->msg, "tolerances rtol = %g, atol = %g must be > 0", rtol,
                 atol);
        return SK_ERROR;
    }
    if (SK_NX > 0 && t_end > t) {
        if (!(t == m->time && m->dirty == SK_DIRTY_OUTPUTS)) {
            status = t == m->time ? sk_refresh(m) : derivatives_at(m, t, X, m->DX);
            if (status != SK_OK) return status;
        }
        memcpy(k1, m->DX, sizeof(double) * SK_NX);
        if (!(h > 0.0)) { /* a first step of 1 % of x / x' in the scaled norm (Hairer) */
            double d0 = 0.0, d1 = 0.0;
            for (i = 0; i < SK_NX; i++) {
                double sc = atol + rtol * fabs(X[i]);
                d0 += (X[i] / sc) * (X[i] / sc);
                d1 += (k1[i] / sc) * (k1[i] / sc);
            }
            h = (d0 > 1e-10 && d1 > 1e-10) ? 0.01 * sqrt(d0 / d1) : 1e-6;
        }
        while (t < t_end) {
            double err = 0.0, hh = h, t1, fac;
            int last = 0;
            if (t + hh >= t_end || t + 1.01 * hh >= t_end) { /* no sliver left at the end */
                hh = t_end - t;
                last = 1;
            }
            if (!(hh > 64.0 * DBL_EPSILON * fabs(t))) {
                snprintf(m->msg, sizeof m->msg, "the Dormand-Prince step fell to %g s at "
                         "t = %.9g s (rtol %g, atol %g)", hh, t, rtol, atol);
                return SK_ERROR;
            }
            t1 = last ? t_end : t + hh;
            for (i = 0; i < SK_NX; i++) xs[i] = X[i] + hh * (a21 * k1[i]);
            if (derivatives_at(m, t + hh / 5, xs, k2)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++) xs[i] = X[i] + hh * (a31 * k1[i] + a32 * k2[i]);
            if (derivatives_at(m, t + 3 * hh / 10, xs, k3)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++)
                xs[i] = X[i] + hh * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
            if (derivatives_at(m, t + 4 * hh / 5, xs, k4)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++)
                xs[i] = X[i] + hh * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
            if (derivatives_at(m, t + 8 * hh / 9, xs, k5)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++)
                xs[i] = X[i] + hh * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] +
                                     a65 * k5[i]);
            if (derivatives_at(m, t1, xs, k6)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++)
                x5[i] = X[i] + hh * (b1 * k1[i] + b3 * k3[i] + b4 * k4[i] + b5 * k5[i] +
                                     b6 * k6[i]);
            if (derivatives_at(m, t1, x5, k7)) return SK_NONFINITE;
            for (i = 0; i < SK_NX; i++) {
                double e = hh * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] +
                                 e6 * k6[i] + e7 * k7[i]);
                double sc = atol + rtol * fmax(fabs(X[i]), fabs(x5[i]));
                err += (e / sc) * (e / sc);
            }
            err = sqrt(err / SK_DIM(SK_NX)); /* SK_NX > 0 here; SK_DIM: no 0 to divide by */
            if (!isfinite(err)) {
                err = 1e10; /* a state overflowed: a much shorter step */
            }
            /* sk_pow, not libm pow: the same step sizes on every platform */
            fac = err > 0.0 ? 0.9 * sk_pow(err, -0.2) : 10.0;
            if (err <= 1.0) {
                memcpy(X, x5, sizeof(double) * SK_NX);
                memcpy(k1, k7, sizeof(double) * SK_NX); /* first same as last */
                t = t1;
                if (!last || hh >= h) /* the shortened last step says nothing of h */
                    h = hh * (fac > 10.0 ? 10.0 : fac < 0.2 ? 0.2 : fac);
            } else {
                h = hh * (fac < 0.2 ? 0.2 : fac > 1.0 ? 1.0 : fac);
            }
        }
        *h_next = h;
        memcpy(m->DX, k1, sizeof(double) * SK_NX);
        if (check_states(m, t_end)) return SK_NONFINITE;
        if (mode & SK_STATES_ONLY) { /* DX is the derivative at (t_end, X): the last stage */
            m->time = t_end;
            m->dirty = SK_DIRTY_OUTPUTS;
            return SK_OK;
        }
    }
    m->time = t_end;
    m->dirty = 1;
    return sk_refresh(m);
}

/* [a, b] by the run's solver; n: RK4 substeps */
static int integrate(SkModel *m, const SkStepping *s, double a, double b, int n, int mode)
{
    if (s->dopri5)
        return sk_dopri5(m, a, b, s->rtol, s->atol, &m->h_next, mode);
    return sk_advance_mode(m, a, b - a, n, b, mode);
}

#if SK_NG > 0
/* at most this many state events located in one piece between time events; the rest of it
   is integrated without (an indicator chattering on its boundary would else take steps of
   the location's width) */
#define SK_MAX_STATE_EVENTS 64

/* the indicators at (t, X) into g: the whole stage there unless it is current (U, Y and DX
   at (t, X); the outputs are then current too) */
static int indicators_at(SkModel *m, double t, double *g)
{
    if (!(m->time == t && m->dirty == 0)) {
        int status = stage(m, t, m->X, m->DX);
        if (status != SK_OK)
            return status;
        m->time = t;
        m->dirty = 0;
    }
    sk_indicators(t, m->X, m->U, m->P, g);
    return SK_OK;
}

/* 1 if an indicator has another sign in b than in a (0 counts as negative) */
static int crossed(const double *a, const double *b)
{
    int i;
    for (i = 0; i < SK_NG; i++)
        if ((a[i] > 0.0) != (b[i] > 0.0))
            return 1;
    return 0;
}

/* [a, b] by the run's solver (n RK4 substeps), its state events located and landed on: if
   an indicator changed sign over the piece, the earliest crossing is bracketed by the
   Illinois variant of regula falsi on the step length, each trial re-integrated from a,
   until the bracket [lo, hi] is within the width w of the time events' crossing; then the
   states at lo (a smooth piece), one short RK4 step across [lo, hi] and the rest of the
   piece from hi as a new piece. An indicator that crosses and returns within one piece is
   not seen. */
static int integrate_locating(SkModel *m, const SkStepping *s, double a, double b, int n,
                              int mode)
{
    const double w = 1e-12 + 256.0 * DBL_EPSILON * fabs(b);
    const double density = n / (b - a); /* RK4 substeps per second of the piece */
    const size_t nx = sizeof(double) * SK_DIM(SK_NX), ng = sizeof(double) * SK_NG;
    int events = 0, status;
    while (1) {
        double L = b - a, lo = 0.0, hi = L, flo = 1.0, fhi = 1.0, h0, hlo;
        int it, side = 0, have_lo = 0;
        if (!(m->g_time == a && m->dirty != 1)) { /* dirty 1: an input or state was set */
            status = indicators_at(m, a, m->G);
            if (status != SK_OK)
                return status;
            m->g_time = a;
        }
        memcpy(m->ev_g0, m->G, ng);
        memcpy(m->ev_x0, m->X, nx);
        memcpy(m->ev_dx0, m->DX, nx);
        h0 = hlo = m->h_next;
        status = integrate(m, s, a, b, n, mode);
        if (status != SK_OK)
            return status;
        status = indicators_at(m, b, m->G);
        if (status != SK_OK)
            return status;
        m->g_time = b;
        if (!crossed(m->ev_g0, m->G) || events >= SK_MAX_STATE_EVENTS || !(L > 4.0 * w))
            return SK_OK;
        memcpy(m->ev_glo, m->ev_g0, ng);
        memcpy(m->ev_ghi, m->G, ng);
        for (it = 0; it < 200 && hi - lo > w; it++) {
            double tau = -1.0;
            int i, nt;
            for (i = 0; i < SK_NG; i++) { /* the earliest crossing by the secants */
                double gl = flo * m->ev_glo[i], gh = fhi * m->ev_ghi[i];
                if ((m->ev_glo[i] > 0.0) != (m->ev_ghi[i] > 0.0) && gl != gh) {
                    double c = lo + (hi - lo) * (gl / (gl - gh));
                    if (tau < 0.0 || c < tau)
                        tau = c;
                }
            }
            if (!(tau > lo && tau < hi))
                tau = 0.5 * (lo + hi); /* no secant inside: bisect */
            else if (tau < lo + 0.5 * w) /* the secant has converged on one end: a trial */
                tau = lo + 0.5 * w;      /* half the width past it closes the bracket */
            else if (tau > hi - 0.5 * w)
                tau = hi - 0.5 * w;
            memcpy(m->X, m->ev_x0, nx); /* a trial from a over tau */
            memcpy(m->DX, m->ev_dx0, nx);
            m->time = a;
            m->dirty = SK_DIRTY_OUTPUTS;
            m->h_next = h0;
            nt = (int)ceil(density * tau - 1e-9);
            status = integrate(m, s, a, a + tau, nt < 1 ? 1 : nt,
                               (mode & SK_LEAN_STAGES) | SK_STATES_ONLY);
            if (status == SK_OK)
                status = indicators_at(m, a + tau, m->ev_gt);
            if (status != SK_OK)
                return status;
            if (crossed(m->ev_g0, m->ev_gt)) { /* the crossing is before a + tau */
                hi = tau;
                memcpy(m->ev_ghi, m->ev_gt, ng);
                fhi = 1.0;
                if (side == 1) flo *= 0.5; /* Illinois: the end kept twice counts half */
                side = 1;
            } else {
                lo = tau;
                memcpy(m->ev_glo, m->ev_gt, ng);
                memcpy(m->ev_xlo, m->X, nx);
                memcpy(m->ev_dxlo, m->DX, nx);
                hlo = m->h_next;
                have_lo = 1;
                flo = 1.0;
                if (side == -1) fhi *= 0.5;
                side = -1;
            }
        }
        /* land: the states at a + lo, one short RK4 step across the crossing */
        memcpy(m->X, have_lo ? m->ev_xlo : m->ev_x0, nx);
        memcpy(m->DX, have_lo ? m->ev_dxlo : m->ev_dx0, nx);
        m->time = a + lo;
        m->dirty = SK_DIRTY_OUTPUTS;
        m->h_next = hlo;
        status = sk_advance_mode(m, a + lo, hi - lo, 1, a + hi,
                                 (mode & SK_LEAN_STAGES) | SK_STATES_ONLY);
        if (status != SK_OK)
            return status;
        events++;
        /* the indicators past the crossing; one that crossed but reads its old sign there
           by rounding (|g| ~ 1e-15) takes its value at hi, lest the next piece locate the
           same crossing again */
        status = indicators_at(m, a + hi, m->G);
        if (status != SK_OK)
            return status;
        for (it = 0; it < SK_NG; it++)
            if ((m->ev_g0[it] > 0.0) != (m->ev_ghi[it] > 0.0) &&
                (m->G[it] > 0.0) == (m->ev_g0[it] > 0.0))
                m->G[it] = m->ev_ghi[it];
        m->g_time = a + hi;
        a += hi;
        n = (int)ceil(density * (b - a) - 1e-9);
        if (n < 1)
            n = 1;
    }
}
#else
static int integrate_locating(SkModel *m, const SkStepping *s, double a, double b, int n,
                              int mode)
{
    return integrate(m, s, a, b, n, mode);
}
#endif

static int bad_event(SkModel *m, double t, double te)
{
    snprintf(m->msg, sizeof m->msg, "the blocks' next time event after t = %.17g s is %.17g "
             "s, not after it (eq.next_event must be strictly after the time it is asked at)",
             t, te);
    return SK_ERROR;
}

/* One macro step from t over h (`substeps` RK4 substeps) ending at t_end, split at the
   blocks' declared time events (sk_next_event) so that no stage sees both sides of a
   switch: a piece ends `gap` before each event te, one short step crosses
   [te - gap, te + gap] (its stages may see either side: it moves the states by O(gap)), and
   the next piece starts at te + gap. Comparisons of time made in floating point round to
   either side of te itself, hence the gap, well above the rounding of t (1e-12 s plus 256
   ulps of t_end). m->te_next: the next event after the last lookup. `mode` as
   sk_advance_mode: SK_STATES_ONLY applies to the step's end, the pieces before it always
   leave the outputs stale. */
static int advance_landing(SkModel *m, const SkStepping *s, double t, double h, int substeps,
                           double t_end, int mode)
{
    const double gap = 1e-12 + 256.0 * DBL_EPSILON * fabs(t_end);
    double cur = t;
    int status;
    while (1) {
        double te, end;
        int n;
        if (!(m->te_next > cur - gap)) { /* the cached event is behind: the next one */
            double after = cur - gap;
            m->te_next = sk_next_event(after, m->P);
            if (!(m->te_next > after)) /* NaN, or not after: a wrong declaration */
                return bad_event(m, after, m->te_next);
        }
        te = m->te_next;
        if (te - gap >= t_end) { /* no event in reach: the rest of the step in one piece */
            n = (int)ceil(substeps * ((t_end - cur) / h) - 1e-9);
            return integrate_locating(m, s, cur, t_end, cur == t ? substeps : n < 1 ? 1 : n, mode);
        }
        end = te - gap > cur ? te - gap : te + gap < t_end ? te + gap : t_end;
        if (!(end > cur)) { /* rounding: te + gap == cur; the event is behind after all */
            m->te_next = sk_next_event(te, m->P);
            if (!(m->te_next > te))
                return bad_event(m, te, m->te_next);
            continue;
        }
        n = (int)ceil(substeps * ((end - cur) / h) - 1e-9);
        status = integrate_locating(m, s, cur, end, n < 1 ? 1 : n,
                           end == t_end ? mode : (mode & SK_LEAN_STAGES) | SK_STATES_ONLY);
        if (status != SK_OK || end == t_end)
            return status;
        cur = end;
    }
}

/* One macro step by the stepping rule `s`, the one home of it: the compiled engine's run
   loop (sk_engine.c) and the exported FMUs' doStep (fmi2_cs.c, fmi3_cs.c) both step
   through here. */
int sk_step(SkModel *m, const SkStepping *s, double t, double h, int substeps, double t_end,
            int mode)
{
    if (s->land && h > 0.0)
        return advance_landing(m, s, t, h, substeps, t_end, mode);
    if (s->dopri5)
        return sk_dopri5(m, t, t_end, s->rtol, s->atol, &m->h_next, mode);
    return sk_advance_mode(m, t, h, substeps, t_end, mode); /* h: the caller's, not t_end - t */
}
#endif

int sk_get_real(SkModel *m, const unsigned *vr, size_t n, double *values)
{
    double G[SK_DIM(SK_NG)];
    size_t k;
    int status;
    if (n > 0 && (!vr || !values)) {
        snprintf(m->msg, sizeof m->msg, "a NULL array (%s) for %lu values",
                 vr ? "values" : "value references", (unsigned long)n);
        return SK_ERROR;
    }
    for (k = 0; k < n; k++)
        if (check_vr(m, vr[k]))
            return SK_ERROR;
    status = sk_refresh(m);
    for (k = 0; k < n && status == SK_OK; k++) {
        if (sk_var_array[vr[k]] == SK_ARRAY_DX) {
            status = sk_derivatives(m);
            break; /* all derivatives are computed at once */
        }
    }
    for (k = 0; k < n && status == SK_OK; k++) {
        if (sk_var_array[vr[k]] == SK_ARRAY_G) {
            status = sk_event_indicators(m, G);
            break;
        }
    }
    if (status != SK_OK)
        return status;
    for (k = 0; k < n; k++) {
        int i = sk_var_index[vr[k]];
        switch (sk_var_array[vr[k]]) {
        case SK_ARRAY_T: values[k] = m->time; break;
        case SK_ARRAY_P: values[k] = m->P[i]; break;
        case SK_ARRAY_U: values[k] = m->U[i]; break;
        case SK_ARRAY_Y: values[k] = m->Y[i]; break;
        case SK_ARRAY_DX: values[k] = m->DX[i]; break;
        case SK_ARRAY_G: values[k] = G[i]; break;
        default: values[k] = m->X[i]; break;
        }
    }
    return SK_OK;
}

int sk_set_real(SkModel *m, const unsigned *vr, size_t n, const double *values, int allow_params)
{
    size_t k;
    if (n > 0 && (!vr || !values)) {
        snprintf(m->msg, sizeof m->msg, "a NULL array (%s) for %lu values",
                 vr ? "values" : "value references", (unsigned long)n);
        return SK_ERROR;
    }
    for (k = 0; k < n; k++) { /* check everything first: a failed call changes nothing */
        unsigned v = vr[k];
        int caus;
        if (check_vr(m, v))
            return SK_ERROR;
        caus = sk_var_causality[v];
        if (caus != SK_CAUS_PARAMETER && caus != SK_CAUS_INPUT) {
            snprintf(m->msg, sizeof m->msg, "%s is %s and cannot be set", sk_var_name[v],
                     causality_name(caus));
            return SK_ERROR;
        }
        if (caus == SK_CAUS_PARAMETER && !allow_params) {
            snprintf(m->msg, sizeof m->msg, "parameter %s is fixed: it can only be set before "
                     "initialization ends", sk_var_name[v]);
            return SK_ERROR;
        }
        if (!isfinite(values[k])) {
            snprintf(m->msg, sizeof m->msg, "value %g for %s is not finite", values[k],
                     sk_var_name[v]);
            return SK_ERROR;
        }
        if (sk_var_array[v] == SK_ARRAY_P) { /* parameters, also those exposed as inputs */
            int i = sk_var_index[v], f = sk_p_flags[i];
            double lo = sk_p_min[i], hi = sk_p_max[i], x = values[k];
            if (x < lo || ((f & 1) && x == lo) || x > hi || ((f & 2) && x == hi)) {
                snprintf(m->msg, sizeof m->msg, "parameter %s = %g is out of its range %s%g, "
                         "%g%s", sk_var_name[v], x, (f & 1) ? "(" : "[", lo, hi,
                         (f & 2) ? ")" : "]");
                return SK_ERROR;
            }
        }
    }
    for (k = 0; k < n; k++) {
        int i = sk_var_index[vr[k]];
        if (sk_var_array[vr[k]] == SK_ARRAY_P)
            m->P[i] = values[k];
        else
            m->U[i] = values[k];
    }
    if (n > 0)
        m->dirty = 1;
    return SK_OK;
}

int sk_directional_derivative(SkModel *m, const unsigned *unknowns, size_t n_unknowns,
                              const unsigned *knowns, size_t n_knowns, const double *seed,
                              double *sensitivity)
{
    double dX[SK_DIM(SK_NX)], dU[SK_DIM(SK_NU)], dY[SK_DIM(SK_NY)];
    double C[SK_DIM(SK_NCD)], D[SK_DIM(SK_NCD)];
    size_t k;
    int status;
    if ((n_unknowns > 0 && (!unknowns || !sensitivity)) || (n_knowns > 0 && (!knowns || !seed))) {
        snprintf(m->msg, sizeof m->msg, "a NULL array (%s) for %lu unknowns and %lu knowns",
                 !unknowns && n_unknowns ? "unknowns" : !sensitivity && n_unknowns ?
                 "sensitivities" : !knowns ? "knowns" : "seeds", (unsigned long)n_unknowns,
                 (unsigned long)n_knowns);
        return SK_ERROR;
    }
    for (k = 0; k < n_unknowns; k++) {
        if (check_vr(m, unknowns[k]))
            return SK_ERROR;
        if (sk_var_array[unknowns[k]] != SK_ARRAY_Y) {
            snprintf(m->msg, sizeof m->msg, "directional derivatives are of outputs; %s is %s",
                     sk_var_name[unknowns[k]], causality_name(sk_var_causality[unknowns[k]]));
            return SK_ERROR;
        }
    }
    memset(dX, 0, sizeof dX);
    memset(dU, 0, sizeof dU);
    for (k = 0; k < n_knowns; k++) {
        unsigned v = knowns[k];
        if (check_vr(m, v))
            return SK_ERROR;
        if (sk_var_causality[v] == SK_CAUS_INPUT && sk_var_array[v] == SK_ARRAY_P) {
            snprintf(m->msg, sizeof m->msg, "directional derivatives with respect to %s, a "
                     "parameter exposed as an input, are not provided", sk_var_name[v]);
            return SK_ERROR;
        }
        if (sk_var_causality[v] == SK_CAUS_INPUT)
            dU[sk_var_index[v]] += seed[k];
        else if (sk_var_array[v] == SK_ARRAY_X)
            dX[sk_var_index[v]] += seed[k];
        else {
            snprintf(m->msg, sizeof m->msg, "directional derivatives are with respect to inputs "
                     "or states; %s is %s", sk_var_name[v], causality_name(sk_var_causality[v]));
            return SK_ERROR;
        }
    }
    status = sk_refresh(m);
    if (status != SK_OK)
        return status;
#if SK_NFMU > 0
    (void)C; (void)D; (void)dY; (void)sensitivity;
    snprintf(m->msg, sizeof m->msg, "directional derivatives are not provided: %s nests "
             "external FMUs", SK_MODEL_NAME);
    return SK_ERROR;
#else
    memset(dY, 0, sizeof dY);
    sk_directional(m->time, m->X, m->U, m->P, m->Y, dX, dU, dY, C, D);
    for (k = 0; k < n_unknowns; k++)
        sensitivity[k] = dY[sk_var_index[unknowns[k]]];
    return SK_OK;
#endif
}

/* ---- FMU states ---- */
/* 64-bit hash of n bytes (FNV-1a over 8-byte words, then a final mix): the identity of a
   model and the checksum of a state's body. It detects a damaged or foreign blob; it is not
   cryptographic. */
unsigned long long sk_hash(const void *data, size_t n)
{
    const unsigned char *p = (const unsigned char *)data;
    unsigned long long h = 0xcbf29ce484222325ULL, w;
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        memcpy(&w, p + i, 8);
        h = (h ^ w) * 0x100000001b3ULL;
        h ^= h >> 29;
    }
    for (; i < n; i++)
        h = (h ^ p[i]) * 0x100000001b3ULL;
    h ^= h >> 33;
    h *= 0xff51afd7ed558ccdULL;
    h ^= h >> 33;
    return h;
}

static unsigned long long body_checksum(const SkState *s)
{
    const size_t start = offsetof(SkState, machine_state);
    return sk_hash((const char *)s + start, sizeof *s - start);
}

void sk_state_take(SkState *s, const SkModel *m, int machine_state, const char *guid)
{
    memset(s, 0, sizeof *s); /* padding included: equal states have equal bytes */
    s->magic = SK_STATE_MAGIC;
    s->size = (unsigned)sizeof *s;
    s->identity = sk_hash(guid, strlen(guid));
    s->machine_state = machine_state;
    memcpy(&s->m, m, sizeof *m);
    s->m.nest = NULL; /* never part of a state */
    s->checksum = body_checksum(s);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* NULL if `s` (of `size` bytes) is a state of this model by its header, else why not. The
   fields are read in order, so a state of another model is refused from its identity,
   before anything past it is read. */
const char *sk_state_foreign(const SkState *s, size_t size, const char *guid)
{
    if (size < offsetof(SkState, checksum) || s->magic != SK_STATE_MAGIC)
        return "it is not an FMU state of this exporter";
    if (s->identity != sk_hash(guid, strlen(guid)))
        return "it belongs to another model (identity differs)";
    if (s->size != sizeof *s || size != sizeof *s)
        return "its size differs";
    return NULL;
}

/* SK_OK if `s` (of `size` bytes) is an intact state of this model whose values are all
   finite and whose machine state is one of the bits of `machine_states` (what the restoring
   instance can be in); else SK_ERROR with the reason in m->msg. */
int sk_state_check(SkModel *m, const SkState *s, size_t size, const char *guid,
                   int machine_states)
{
    const char *bad = sk_state_foreign(s, size, guid);
    if (!bad && s->checksum != body_checksum(s))
        bad = "its checksum does not match (damaged)";
    if (!bad && (s->m.magic != SK_MAGIC || (s->m.running != 0 && s->m.running != 1) ||
                 (s->m.dirty != 0 && s->m.dirty != 1 && s->m.dirty != SK_DIRTY_OUTPUTS) ||
                 s->m.msg[sizeof s->m.msg - 1] != '\0'))
        bad = "its instance fields are not valid";
    if (!bad && (!isfinite(s->m.time) || !all_finite(s->m.P, SK_NP) ||
                 !all_finite(s->m.X, SK_NX) || !all_finite(s->m.U, SK_NU) ||
                 !all_finite(s->m.Y, SK_NY)))
        bad = "it holds a time or values that are not finite";
    if (!bad && (!(s->machine_state & machine_states) ||
                 (s->machine_state & (s->machine_state - 1))))
        bad = "its machine state is not one this instance can be in";
    if (bad) {
        snprintf(m->msg, sizeof m->msg, "refused FMU state for %s: %s", SK_MODEL_NAME, bad);
        return SK_ERROR;
    }
    return SK_OK;
}

void sk_state_restore(SkModel *m, const SkState *s)
{
    void *nest = m->nest; /* the instance's own nested FMUs, if any */
    memcpy(m, &s->m, sizeof *m);
    m->nest = nest;
}
