/* Bouncing ball (model exchange): h' = v, v' = -g; state event h = 0 with v < 0 sets
   v := -e*v; time event at t_push adds dv_push to v. */
#define MODEL_GUID "{1b2f3a9c-7d4e-4f11-a0c2-6e5d4c3b2a10}"
enum { VR_TIME, VR_H, VR_DER_H, VR_V, VR_DER_V, VR_G, VR_E, VR_T_PUSH, VR_DV_PUSH, VR_BOUNCES, NV };
#define NV NV
#define NX 2
#define NZ 1
#define STATE_VRS {VR_H, VR_V}
#define DER_VRS {VR_DER_H, VR_DER_V}
#include "model.h"

static void model_reset(Model *m) {
    m->v[VR_H] = 1.0;
    m->v[VR_G] = 9.81;
    m->v[VR_E] = 0.7;
    m->v[VR_T_PUSH] = 1e9;
}

static void model_initialize(Model *m) {
    m->next_event_defined = m->v[VR_T_PUSH] > m->time;
    m->next_event_time = m->v[VR_T_PUSH];
}

static void model_update(Model *m) {
    m->v[VR_TIME] = m->time;
    m->v[VR_DER_H] = m->v[VR_V];
    m->v[VR_DER_V] = -m->v[VR_G];
}

static void model_indicators(Model *m, double z[]) { z[0] = m->v[VR_H]; }

static int model_event(Model *m) {
    int changed = 0;
    if (m->next_event_defined && m->time >= m->next_event_time - 1e-12) {
        m->v[VR_V] += m->v[VR_DV_PUSH];
        m->next_event_defined = 0;
        changed = 1;
    }
    if (m->v[VR_H] <= 0.0 && m->v[VR_V] < 0.0) {
        m->v[VR_H] = 0.0;
        m->v[VR_V] = -m->v[VR_E] * m->v[VR_V];
        m->v[VR_BOUNCES] += 1;
        changed = 1;
    }
    return changed;
}

static int model_step(Model *m, double h) { return ST_ERROR; }

static double model_partial(Model *m, int unknown, int known) {
    if (unknown == VR_DER_H && known == VR_V) return 1.0;
    if ((unknown == VR_H && known == VR_H) || (unknown == VR_V && known == VR_V)) return 1.0;
    return 0.0;
}

#if FMI_VERSION == 3
#include "fmi3.c"
#else
#include "fmi2.c"
#endif
