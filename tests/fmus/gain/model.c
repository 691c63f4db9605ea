/* Gain with discrete inputs: y = enable ? k*u + n : 0 (direct feedthrough), plus unit probes:
   L_inch = L / 25.4 (L in mm, L_inch in inch), T = 20 degC. Co-simulation: nothing to integrate. */
#define MODEL_GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
enum { VR_TIME, VR_U, VR_N, VR_ENABLE, VR_K, VR_Y, VR_L, VR_L_INCH, VR_T, VR_Y32, VR_N8, NV };
#define NV NV
#define NX 0
#define NZ 0
#include "model.h"

static void model_reset(Model *m) {
    m->v[VR_K] = 2.0;
    m->v[VR_ENABLE] = 1.0;
}

static void model_initialize(Model *m) {}

static void model_update(Model *m) {
    double *v = m->v;
    v[VR_TIME] = m->time;
    v[VR_Y] = v[VR_ENABLE] != 0.0 ? v[VR_K] * v[VR_U] + v[VR_N] : 0.0;
    v[VR_L_INCH] = v[VR_L] / 25.4;
    v[VR_T] = 20.0;
    v[VR_Y32] = (float)v[VR_Y];
    v[VR_N8] = v[VR_N] > 127 ? 127 : (v[VR_N] < -128 ? -128 : v[VR_N]);
}

static void model_indicators(Model *m, double z[]) {}
static int model_event(Model *m) { return 0; }
static int model_step(Model *m, double h) { return ST_OK; }

static double model_partial(Model *m, int unknown, int known) {
    if (unknown == VR_Y && known == VR_U) return m->v[VR_ENABLE] != 0.0 ? m->v[VR_K] : 0.0;
    if (unknown == VR_Y32 && known == VR_U) return m->v[VR_ENABLE] != 0.0 ? m->v[VR_K] : 0.0;
    if (unknown == VR_L_INCH && known == VR_L) return 1.0 / 25.4;
    return 0.0;
}

#if FMI_VERSION == 3
#include "fmi3.c"
#else
#include "fmi2.c"
#endif
