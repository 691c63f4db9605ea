/* Co-simulation integrator x' = u, exact for the held input, that fails on request:
   fail_mode 1 discards every step ending after fail_time, 2 returns Error there, 3 returns
   Warning for the step that crosses fail_time, 4 returns Fatal, 5 asks to terminate the
   simulation (FMI 3.0: terminateSimulation; FMI 2.0: Discard with fmi2Terminated); any step
   longer than max_step
   is discarded (the master must retry with smaller steps). */
#define MODEL_GUID "{5f7a2a34-5d0e-4c36-9d5e-0b9a1c3e7a01}"
enum { VR_TIME, VR_U, VR_X, VR_FAIL_TIME, VR_FAIL_MODE, VR_MAX_STEP, NV };
#define NV NV
#define NX 0
#define NZ 0
#include "model.h"

static void model_reset(Model *m) {
    m->v[VR_FAIL_TIME] = 1e9;
    m->v[VR_MAX_STEP] = 1e9;
}

static void model_initialize(Model *m) {}
static void model_update(Model *m) { m->v[VR_TIME] = m->time; }
static void model_indicators(Model *m, double z[]) {}
static int model_event(Model *m) { return 0; }
static double model_partial(Model *m, int unknown, int known) { return 0.0; }

static int model_step(Model *m, double h) {
    double t = m->time, t_fail = m->v[VR_FAIL_TIME];
    int mode = (int)m->v[VR_FAIL_MODE], status = ST_OK;
    int crosses = t + h > t_fail * (1 + 1e-12);
    if (crosses && mode == 1) {
        model_log(m, ST_DISCARD, "cannot step from t=%g to t=%g past fail_time=%g", t, t + h, t_fail);
        return ST_DISCARD;
    }
    if (crosses && mode == 2) {
        model_log(m, ST_ERROR, "simulated failure in step from t=%g (fail_time=%g)", t, t_fail);
        return ST_ERROR;
    }
    if (crosses && mode == 4) {
        model_log(m, ST_FATAL, "simulated fatal failure at t=%g", t);
        return ST_FATAL;
    }
    if (crosses && mode == 5) {
        model_log(m, ST_OK, "terminating the simulation at t=%g", t);
        m->terminate = 1;
        if (FMI_VERSION == 2) return ST_DISCARD;
    }
    if (mode == 3 && t < t_fail && t + h >= t_fail) {
        model_log(m, ST_WARNING, "passing fail_time=%g in step from t=%g", t_fail, t);
        status = ST_WARNING;
    }
    if (h > m->v[VR_MAX_STEP] * (1 + 1e-12)) {
        model_log(m, ST_DISCARD, "step %g exceeds max_step=%g", h, m->v[VR_MAX_STEP]);
        return ST_DISCARD;
    }
    m->v[VR_X] += m->v[VR_U] * h;
    return status;
}

#if FMI_VERSION == 3
#include "fmi3.c"
#else
#include "fmi2.c"
#endif
