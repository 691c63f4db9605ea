/* The limit of case 1: the compiled engine's generated step function (sk_model.c + the
   runtime's sk_advance_mode, the very code engine='compiled' runs: derivatives alone in the
   RK4 stages, outputs at the output points: the stage cut to the derivatives and the
   recorded outputs, sk_stage_cut.c, and the whole stage at the start, the stop and once per
   SK_WHOLE_STAGE_EVERY steps, as fmu/runtime/sk_engine.c) driven by a C loop, no Python.

   usage: loop_driver values.bin spec.txt out.bin
   values.bin: NP doubles (parameters) then NU doubles (inputs, fixed part), as the engine
               loads them. spec.txt: start_tick stop_tick step_ticks output_ticks D substeps
               repeats n_rec, then n_rec pairs (array code, index) of the recorded columns.
   Prints the best wall time of `repeats` runs [s] and writes the recorded rows of the last
   run (time + n_rec columns, doubles) to out.bin. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sk_runtime.h"

/* sk_stage_cut.c (fmu.stage_cut.stage_cut_source for the recorded outputs) */
void sk_stage_cut_fn(double t, const double *X, const double *U, double *Y, const double *P,
                     const double *K, const double *TF, double *DX);
extern const int sk_stage_cut_all_time_functions;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    long long start, stop, step, out_ticks, D;
    int substeps, repeats, n_rec;
    FILE *fv, *fs, *fo;
    double P[SK_DIM(SK_NP)], U[SK_DIM(SK_NU)];
    if (argc != 4) {
        fprintf(stderr, "usage: %s values.bin spec.txt out.bin\n", argv[0]);
        return 2;
    }
    fv = fopen(argv[1], "rb");
    fs = fopen(argv[2], "r");
    if (!fv || !fs) {
        fprintf(stderr, "cannot open inputs\n");
        return 2;
    }
    if (fread(P, sizeof(double), SK_NP, fv) != (size_t)SK_NP ||
        fread(U, sizeof(double), SK_NU, fv) != (size_t)SK_NU) {
        fprintf(stderr, "values.bin too short\n");
        return 2;
    }
    fclose(fv);
    if (fscanf(fs, "%lld %lld %lld %lld %lld %d %d %d", &start, &stop, &step, &out_ticks, &D,
               &substeps, &repeats, &n_rec) != 8) {
        fprintf(stderr, "bad spec\n");
        return 2;
    }
    int *rec_array = malloc(sizeof(int) * (size_t)(n_rec + 1));
    int *rec_index = malloc(sizeof(int) * (size_t)(n_rec + 1));
    for (int j = 0; j < n_rec; j++)
        if (fscanf(fs, "%d %d", &rec_array[j], &rec_index[j]) != 2) {
            fprintf(stderr, "bad spec\n");
            return 2;
        }
    fclose(fs);
    long long capacity = (stop - start) / out_ticks + 2;
    int width = n_rec + 1;
    double *out = malloc(sizeof(double) * (size_t)(capacity * width));
    SkModel *m = malloc(sizeof(SkModel));
    if (!out || !m || !rec_array || !rec_index) {
        fprintf(stderr, "out of memory\n");
        return 2;
    }
    double best = 1e300;
    long long rows = 0;
    for (int rep = 0; rep < repeats; rep++) {
        double t0 = now();
        long long tick = start;
        rows = 0;
        sk_init(m, (double)start / (double)D);
        memcpy(m->P, P, sizeof P);
        memcpy(m->U, U, sizeof U);
        sk_start(m->P, m->X, m->U);
        if (sk_refresh(m) != SK_OK) {
            fprintf(stderr, "%s\n", m->msg);
            return 1;
        }
        m->running = 1;
        double *row = out;
        row[0] = m->time;
        for (int j = 0; j < n_rec; j++)
            row[j + 1] = rec_array[j] == SK_ARRAY_X ? m->X[rec_index[j]] : m->Y[rec_index[j]];
        rows = 1;
        long long k = 0, whole_at = 0;
        while (tick < stop) {
            long long h = step < stop - tick ? step : stop - tick;
            long long next = tick + h;
            int output = (next - start) % out_ticks == 0 || next == stop;
            int by_cut = output && next != stop && ++k - whole_at < SK_WHOLE_STAGE_EVERY;
            if (!(output && next != stop))
                k++;
            if (output && !by_cut)
                whole_at = k;
            if (sk_advance_mode(m, (double)tick / (double)D, (double)h / (double)D, substeps,
                                (double)next / (double)D,
                                !output ? SK_LEAN_STAGES | SK_STATES_ONLY :
                                by_cut ? SK_LEAN_STAGES | SK_NO_OUTPUTS : SK_LEAN_STAGES)
                != SK_OK) {
                fprintf(stderr, "%s\n", m->msg);
                return 1;
            }
            if (by_cut) { /* the engine's check (cut_outputs): the whole stage if one is not
                             finite */
                double s0 = 0.0, s1 = 0.0;
                sk_stage_cut(m, sk_stage_cut_fn, sk_stage_cut_all_time_functions);
                for (int i = 0; i < SK_NX; i++)
                    s0 += m->DX[i];
                for (int j = 0; j < n_rec; j++)
                    if (rec_array[j] == SK_ARRAY_Y)
                        s1 += m->Y[rec_index[j]];
                if (!isfinite(s0 + s1)) {
                    m->dirty = 1;
                    if (sk_refresh(m) != SK_OK) {
                        fprintf(stderr, "%s\n", m->msg);
                        return 1;
                    }
                }
            }
            if (output) {
                row = out + rows * width;
                row[0] = (double)next / (double)D;
                for (int j = 0; j < n_rec; j++)
                    row[j + 1] = rec_array[j] == SK_ARRAY_X ? m->X[rec_index[j]]
                                                            : m->Y[rec_index[j]];
                rows++;
            }
            tick = next;
        }
        double el = now() - t0;
        if (el < best)
            best = el;
    }
    fo = fopen(argv[3], "wb");
    if (!fo || fwrite(out, sizeof(double), (size_t)(rows * width), fo) != (size_t)(rows * width)) {
        fprintf(stderr, "cannot write %s\n", argv[3]);
        return 2;
    }
    fclose(fo);
    printf("%.9f %lld\n", best, rows);
    free(out);
    free(m);
    free(rec_array);
    free(rec_index);
    return 0;
}
