/* The in-process compiled engine (fmu.compiled): the master's run loop in C.
   Time in integer ticks of 1/D s exactly as cosim.clock.Clock; recording in C. */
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

/* Run from start_tick to stop_tick. P and the fixed part of U must be set; states start from
   the *_start parameters. Writes up to `capacity` rows of (time, recorded...) into out and
   the row count into *rows, also on failure (the rows before the failure are kept). */
SK_ENGINE_API int sk_engine_run(SkModel *m, long long start_tick, long long stop_tick,
                                long long step_ticks, long long output_ticks, long long D,
                                int substeps, int n_rec, const int *rec_array,
                                const int *rec_index, double *out, long long capacity,
                                long long *rows, double *fail_step_time)
{
    long long tick = start_tick;
    double t = (double)start_tick / (double)D;
    int status;
    *rows = 0;
    *fail_step_time = t;
    m->time = t;
    m->running = 0;
    m->dirty = 1;
    m->msg[0] = '\0';
    m->fail_kind = 0;
    sk_start(m->P, m->X, m->U);
#if SK_NFMU > 0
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
    while (tick < stop_tick) {
        long long h = step_ticks < stop_tick - tick ? step_ticks : stop_tick - tick;
        long long next = tick + h;
        t = (double)tick / (double)D;
        *fail_step_time = t;
        status = sk_advance(m, t, (double)h / (double)D, substeps, (double)next / (double)D);
        if (status != SK_OK)
            return status;
        if ((next - start_tick) % output_ticks == 0 || next == stop_tick) {
            if (*rows >= capacity) {
                strcpy(m->msg, "output buffer full");
                return SK_ERROR;
            }
            record(m, (double)next / (double)D, n_rec, rec_array, rec_index,
                   out + (*rows)++ * (n_rec + 1));
        }
        tick = next;
    }
    return SK_OK;
}
