/* Mass-spring-damper (model exchange) driven by a force: x' = v, m v' = F - c v - k x, where
   in the variant msdhold (built with -DWITH_HOLD) the Boolean input hold disconnects the
   force (F counts as 0).
   Outputs x and v (no direct feedthrough); exact partial derivatives. */
#ifdef WITH_HOLD /* the variant msdhold: one more input */
#define MODEL_GUID "{a3d9e5f1-2c47-4b8e-9f60-7e1d2c3b4a56}"
enum { VR_TIME, VR_X, VR_DER_X, VR_V, VR_DER_V, VR_F, VR_M, VR_C, VR_K, VR_HOLD, NV };
#define HELD(m) ((m)->v[VR_HOLD] != 0.0)
#else
#define MODEL_GUID "{a3d9e5f1-2c47-4b8e-9f60-7e1d2c3b4a55}"
enum { VR_TIME, VR_X, VR_DER_X, VR_V, VR_DER_V, VR_F, VR_M, VR_C, VR_K, NV };
#define HELD(m) 0
#endif
#define NV NV
#define NX 2
#define NZ 0
#define STATE_VRS {VR_X, VR_V}
#define DER_VRS {VR_DER_X, VR_DER_V}
#include "model.h"

static void model_reset(Model *m) {
    m->v[VR_X] = 0.1;
    m->v[VR_M] = 1.0;
    m->v[VR_C] = 0.4;
    m->v[VR_K] = 4.0;
}

static void model_initialize(Model *m) {}

static void model_update(Model *m) {
    double *v = m->v;
    double F = HELD(m) ? 0.0 : v[VR_F];
    v[VR_TIME] = m->time;
    v[VR_DER_X] = v[VR_V];
    v[VR_DER_V] = (F - v[VR_C] * v[VR_V] - v[VR_K] * v[VR_X]) / v[VR_M];
}

static void model_indicators(Model *m, double z[]) {}
static int model_event(Model *m) { return 0; }
static int model_step(Model *m, double h) { return ST_ERROR; }

static double model_partial(Model *m, int unknown, int known) {
    const double *v = m->v;
    if (unknown == VR_DER_X) return known == VR_V ? 1.0 : 0.0;
    if (unknown == VR_DER_V) {
        if (known == VR_X) return -v[VR_K] / v[VR_M];
        if (known == VR_V) return -v[VR_C] / v[VR_M];
        if (known == VR_F) return HELD(m) ? 0.0 : 1.0 / v[VR_M];
        return 0.0;
    }
    if (unknown == known && (unknown == VR_X || unknown == VR_V)) return 1.0;
    return 0.0;
}

#if FMI_VERSION == 3
#include "fmi3.c"
#else
#include "fmi2.c"
#endif
