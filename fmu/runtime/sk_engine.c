/* The in-process compiled engine (fmu.compiled): the master's run loop in C.
   Time in integer ticks of 1/D s exactly as cosim.clock.Clock (128-bit), the home of the rule
   (macro_steps: every step `step` long but the last, which ends at the stop tick;
   is_output_tick: every output_every steps and at the stop); the time column equals the
   Clock's bit for bit (tests/test_compiled_engine.py). Recording in C. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sk_runtime.h"

#if defined(_WIN32)
#define SK_ENGINE_API __declspec(dllexport)
#else
#define SK_ENGINE_API __attribute__((visibility("default")))
#endif

SK_ENGINE_API SkModel *sk_engine_new(void)
{
    SkModel *m = (SkModel *)malloc(sizeof(SkModel));
    if (m)
        sk_init(m, 0.0);
    return m;
}

SK_ENGINE_API void sk_engine_free(SkModel *m)
{
#if SK_NFMU > 0
    if (m)
        sk_nest_close(m);
#endif
    free(m);
}

/* Nested FMUs (sk_nest.c): load them from `folder` (one sub-folder per instance). Their
   messages are kept for sk_engine_nest_log. Without nested FMUs: nothing to do. */
SK_ENGINE_API int sk_engine_nest_open(SkModel *m, const char *folder, int logging_on)
{
#if SK_NFMU > 0
    return sk_nest_open(m, folder, NULL, NULL, logging_on);
#else
    (void)m; (void)folder; (void)logging_on;
    return SK_OK;
#endif
}

SK_ENGINE_API const char *sk_engine_nest_log(SkModel *m, int *warnings)
{
#if SK_NFMU > 0
    return sk_nest_log(m, warnings);
#else
    (void)m;
    *warnings = 0;
    return "";
#endif
}


SK_ENGINE_API int sk_engine_sizes(int *out)
{
    out[0] = SK_NP; out[1] = SK_NX; out[2] = SK_NU; out[3] = SK_NY; out[4] = SK_NVARS;
    return (int)sizeof(SkModel);
}

SK_ENGINE_API double *sk_engine_array(SkModel *m, int which)
{
    switch (which) {
    case SK_ARRAY_P: return m->P;
    case SK_ARRAY_U: return m->U;
    case SK_ARRAY_Y: return m->Y;
    case SK_ARRAY_X: return m->X;
    default: return NULL;
    }
}

SK_ENGINE_API const char *sk_engine_message(SkModel *m)
{
    return m->msg;
}

SK_ENGINE_API void sk_engine_failure(SkModel *m, int *kind, int *index, double *time, double *value)
{
    *kind = m->fail_kind; *index = m->fail_index; *time = m->fail_time; *value = m->fail_value;
}

static void record(const SkModel *m, double t, int n_rec, const int *rec_array,
                   const int *rec_index, double *row)
{
    row[0] = t;
    for (int j = 0; j < n_rec; j++)
        row[j + 1] = rec_array[j] == SK_ARRAY_X ? m->X[rec_index[j]] : m->Y[rec_index[j]];
}

/* Ticks of cosim.clock.Clock: with a step such as 1/600 s (the decimal 0.0016666666666666668)
   a tick is 4e-19 s and 60 s are 1.5e20 ticks, more than 64 bits hold. 128 bits where the
   compiler has them; the Python side checks that the run fits (Clock.check_width). */
#if defined(__SIZEOF_INT128__)
__extension__ typedef __int128 sk_tick;
__extension__ typedef unsigned __int128 sk_utick;
#else
typedef long long sk_tick;
typedef unsigned long long sk_utick;
#endif

SK_ENGINE_API int sk_engine_tick_bits(void)
{
    return (int)(8 * sizeof(sk_tick));
}

/* tick from its two 64-bit halves (two's complement; the high half is the sign extension of
   the low one when ticks are 64 bits) */
static sk_tick tick_of(const long long *words)
{
    sk_utick lo = (sk_utick)(unsigned long long)words[0];
#if defined(__SIZEOF_INT128__)
    return (sk_tick)(((sk_utick)(unsigned long long)words[1] << 64) | lo);
#else
    return (sk_tick)lo;
#endif
}

static int bit_length(sk_utick v)
{
#if defined(__GNUC__) && defined(__SIZEOF_INT128__)
    unsigned long long hi = (unsigned long long)(v >> 64), lo = (unsigned long long)v;
    return hi ? 128 - __builtin_clzll(hi) : lo ? 64 - __builtin_clzll(lo) : 0;
#else
    int n = 0;
    while (v) {
        v >>= 1;
        n++;
    }
    return n;
#endif
}

/* tick / D [s] rounded once, to nearest even, as Python's int / int: exact when both fit a
   double's 53 bits, else an integer quotient of 55 or more significant bits (one division of
   the tick shifted left, or long division where that would overflow) and a sticky bit for
   the remainder */
static double tick_time(sk_tick tick, sk_tick D)
{
    const sk_tick exact53 = (sk_tick)1 << 53;
    const int width = (int)(8 * sizeof(sk_utick));
    sk_utick n, d, q, r, keep, rest, half;
    int shift, e, sticky;
    double value;
    if (tick == 0 || (tick > -exact53 && tick < exact53 && D < exact53))
        /* both exact in 64 bits: converted from them (a 128-bit conversion is a call) */
        return (double)(long long)tick / (double)(long long)D;
    n = (sk_utick)(tick < 0 ? -tick : tick);
    d = (sk_utick)D;
    e = 55 - (bit_length(n) - bit_length(d)); /* (n << e) / d has 55 or 56 bits */
    if (e > 0 && bit_length(n) + e < width) {
        q = (n << e) / d;
        r = (n << e) - q * d;
    } else {
        e = 0;
        q = n / d;
        r = n - q * d;
        while (bit_length(q) < 55) { /* r < d < 2^(width - 2): 2 r does not overflow */
            r <<= 1;
            q <<= 1;
            if (r >= d) {
                q |= 1;
                r -= d;
            }
            e++;
        }
    }
    sticky = r != 0;
    shift = bit_length(q) - 53;
    keep = q >> shift;
    rest = q & (((sk_utick)1 << shift) - 1);
    half = (sk_utick)1 << (shift - 1);
    if (rest > half || (rest == half && (sticky || (keep & 1))))
        keep++;
    value = ldexp((double)(unsigned long long)keep, shift - e);
    return tick < 0 ? -value : value;
}

/* Run `n_steps` macro steps from the start tick: each `step` ticks long but the last, which
   ends at the stop tick (ticks[0..7]: start, stop, step, D, each as low and high 64-bit
   words). Outputs at the start, every `output_every` steps and at the stop. P and the fixed
   part of U must be set; states start from the *_start parameters. Writes up to `capacity`
   rows of (time, recorded...) into out and the row count into *rows, also on failure (the
   rows before the failure are kept). `lean` nonzero: the RK4 stages evaluate the state
   derivatives alone and the outputs are evaluated at the output points only (the same
   states and recorded values bit for bit; an output that feeds no derivative is checked for
   non-finite values where it is evaluated, see `cut`); 0: the whole stage at every RK4 stage
   and every step (the reference the tests compare with). `land` nonzero: the steps are split
   at the blocks' time events and land on the state events located. `dopri5` nonzero: each
   macro step is integrated by Dormand-Prince 5(4) with error control (rtol, atol; sk_dopri5)
   instead of RK4. Each step goes through sk_step (sk_runtime.c), as the exported FMUs'
   doStep. */
/* `flush` (may be NULL): called with the number of rows in `out` when it is full; it takes
   them (a streaming writer: cosim.results.ResultWriter) and returns 0, and recording starts
   again at the top of `out`; nonzero stops the run (SK_ERROR). Without it a full buffer is
   an error. */
typedef int (*sk_flush_fn)(long long rows);

/* `cut` (may be NULL; used with lean RK4 stages and without nested FMUs): sk_stage cut to
   the state derivatives and the recorded outputs (fmu/stage_cut.py stage_cut_source), evaluated
   at the output points instead of the whole stage, the same bits. The whole stage still
   runs at the start, at the stop and at the first output point at least SK_WHOLE_STAGE_EVERY
   steps after the last one (SK_WHOLE_STAGE_EVERY, sk_runtime.h), so that an output neither
   recorded nor feeding a derivative is still checked for non-finite values there.
   `cut_all_tf` nonzero: the cut reads time functions the derivatives do not (its
   sk_stage_cut_all_time_functions), all of them are evaluated for it. */

#if SK_NFMU == 0
/* the outputs at an output point by the cut: DX and the recorded outputs; if one is not
   finite, the whole stage, which names the first non-finite output in the plan's order */
static int cut_outputs(SkModel *m, SkStageFn cut, int all_tf, int n_rec,
                       const int *rec_array, const int *rec_index)
{
    double s0 = 0.0, s1 = 0.0; /* two partial sums: the additions overlap */
    int i;
    sk_stage_cut(m, cut, all_tf);
    for (i = 0; i < SK_NX; i++)
        s0 += m->DX[i];
    for (i = 0; i < n_rec; i++)
        if (rec_array[i] == SK_ARRAY_Y)
            s1 += m->Y[rec_index[i]];
    if (isfinite(s0 + s1)) /* a sum with a NaN or an infinity in it is never finite */
        return SK_OK;
    m->dirty = 1;
    return sk_refresh(m);
}
#endif

SK_ENGINE_API int sk_engine_run(SkModel *m, const long long *ticks, long long n_steps,
                                long long output_every, int substeps, int lean, int land,
                                int dopri5, double rtol, double atol, int n_rec,
                                const int *rec_array, const int *rec_index, double *out,
                                long long capacity, long long *rows, double *fail_step_time,
                                sk_flush_fn flush, SkStageFn cut, int cut_all_tf)
{
    const sk_tick start = tick_of(ticks), stop = tick_of(ticks + 2), step = tick_of(ticks + 4),
        D = tick_of(ticks + 6);
    const double h_full = tick_time(step, D);
    sk_tick tick = start;
    double t = tick_time(start, D), t_next;
    SkStepping stepping;
    long long k, whole_at = 0; /* the step after which the whole stage ran last */
    long long until_output = output_every; /* steps to the next output point */
    int status;
    *rows = 0;
    *fail_step_time = t;
    m->time = t;
    m->running = 0;
    m->dirty = 1;
    m->msg[0] = '\0';
    m->fail_kind = 0;
    if (substeps < 1 || output_every < 1 || n_steps < 0 || step <= 0 || D <= 0) {
        snprintf(m->msg, sizeof m->msg, "bad run arguments: %d substeps, output every %lld "
                 "steps, %lld steps", substeps, output_every, n_steps);
        return SK_ERROR;
    }
    stepping.land = land;
    stepping.dopri5 = dopri5;
    stepping.rtol = rtol;
    stepping.atol = atol;
    sk_stepping_reset(m);
    sk_start(m->P, m->X, m->U);
#if SK_NFMU > 0
    (void)cut_all_tf; /* no cut with nested FMUs */
    status = sk_nest_begin(m, t); /* start values, setupExperiment, initialization mode */
    if (status != SK_OK)
        return status;
#endif
    status = sk_refresh(m);
    if (status != SK_OK)
        return status;
    m->running = 1;
    if (*rows < capacity)
        record(m, t, n_rec, rec_array, rec_index, out + (*rows)++ * (n_rec + 1));
    for (k = 1; k <= n_steps; k++) {
        /* an output point every output_every steps: counted down (a division is slower) */
        int last = k == n_steps, output = last || --until_output == 0;
        sk_tick next = last ? stop : tick + step;
        t_next = tick_time(next, D);
        *fail_step_time = t;
        const double h = last ? tick_time(next - tick, D) : h_full;
        const int by_cut = cut && lean && !dopri5 && output && !last &&
            k - whole_at < SK_WHOLE_STAGE_EVERY;
        const int mode = !lean ? 0 : !output ? SK_LEAN_STAGES | SK_STATES_ONLY :
            by_cut ? SK_LEAN_STAGES | SK_NO_OUTPUTS : SK_LEAN_STAGES;
        /* the Python side refuses land and dopri5 with nested FMUs, and passes no cut */
        status = sk_step(m, &stepping, t, h, substeps, t_next, mode);
#if SK_NFMU == 0
        if (status == SK_OK && by_cut)
            status = cut_outputs(m, cut, cut_all_tf, n_rec, rec_array, rec_index);
#endif
        if (status != SK_OK)
            return status;
        if (output && !by_cut)
            whole_at = k;
        if (output) {
            until_output = output_every;
            if (*rows >= capacity) {
                if (!flush) {
                    strcpy(m->msg, "output buffer full");
                    return SK_ERROR;
                }
                if (flush(*rows) != 0) {
                    strcpy(m->msg, "the result writer failed");
                    return SK_ERROR;
                }
                *rows = 0;
            }
            record(m, t_next, n_rec, rec_array, rec_index, out + (*rows)++ * (n_rec + 1));
        }
        tick = next;
        t = t_next;
    }
    return SK_OK;
}
