/* The part of the FMU that both FMI wrappers share: the variables and the calls of the
 * CasADi-generated step function.  It holds no equations.  model_config.h (written by
 * fmu/export.py) gives the sizes, the start values and the GUID; value references index
 * one array of reals laid out as [parameters | inputs | outputs | states].
 */
#ifndef DRIVE_CORE_H
#define DRIVE_CORE_H

#include <stdlib.h>
#include <string.h>

#include "model_config.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

typedef long long casadi_int;
int STEP_FUNCTION(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int CAT(STEP_FUNCTION, _work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

#define N_REALS (N_PARAMETERS + N_INPUTS + N_OUTPUTS + N_STATES)
#define VR_INPUTS N_PARAMETERS
#define VR_OUTPUTS (N_PARAMETERS + N_INPUTS)
#define VR_STATES (N_PARAMETERS + N_INPUTS + N_OUTPUTS)

typedef struct {
    double r[N_REALS];
    double time;
    int outputs_stale;
    int stepping;          /* after initialization: parameters and start states are fixed */
    casadi_int* iw;
    double* w;
    const double** arg;
    double** res;
} DriveCore;

static void core_start_values(DriveCore* core) {
    static const double parameters[] = PARAMETER_START;
    static const double inputs[] = INPUT_START;
    static const double states[] = STATE_START;
    memcpy(core->r, parameters, sizeof(parameters));
    memcpy(core->r + VR_INPUTS, inputs, sizeof(inputs));
    memset(core->r + VR_OUTPUTS, 0, N_OUTPUTS * sizeof(double));
    memcpy(core->r + VR_STATES, states, sizeof(states));
    core->time = 0.0;
    core->outputs_stale = 1;
    core->stepping = 0;
}

static int core_init(DriveCore* core) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    CAT(STEP_FUNCTION, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    core->arg = (const double**)calloc(sz_arg > 4 ? sz_arg : 4, sizeof(double*));
    core->res = (double**)calloc(sz_res > 2 ? sz_res : 2, sizeof(double*));
    core->iw = (casadi_int*)calloc(sz_iw > 0 ? sz_iw : 1, sizeof(casadi_int));
    core->w = (double*)calloc(sz_w > 0 ? sz_w : 1, sizeof(double));
    core_start_values(core);
    return core->arg && core->res && core->iw && core->w;
}

static void core_free(DriveCore* core) {
    free(core->arg); free(core->res); free(core->iw); free(core->w);
}

static int core_finite(const double* v, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) if (!(v[i] == v[i]) || v[i] > 1e300 || v[i] < -1e300) return 0;
    return 1;
}

/* one call of the generated function over h; h = 0 only refreshes the outputs */
static int core_advance(DriveCore* core, double h) {
    double x_next[N_STATES];
    core->arg[0] = core->r + VR_STATES;
    core->arg[1] = core->r + VR_INPUTS;
    core->arg[2] = core->r;
    core->arg[3] = &h;
    core->res[0] = x_next;
    core->res[1] = core->r + VR_OUTPUTS;
    if (STEP_FUNCTION(core->arg, core->res, core->iw, core->w, 0) != 0) return 0;
    memcpy(core->r + VR_STATES, x_next, sizeof(x_next));
    core->outputs_stale = 0;
    return 1;
}

/* the end of initialization; returns an error message or NULL */
static const char* core_exit_initialization(DriveCore* core) {
    if (!core_finite(core->r, VR_OUTPUTS) || !core_finite(core->r + VR_STATES, N_STATES))
        return "a parameter, input or state start value is not finite";
    core->stepping = 1;
    return core_advance(core, 0.0) ? NULL : "the step function failed";
}

static const char* core_get(DriveCore* core, const unsigned int vr[], size_t n, double value[]) {
    size_t i;
    if (core->outputs_stale && core->stepping && !core_advance(core, 0.0)) return "the step function failed";
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return "unknown value reference";
        value[i] = core->r[vr[i]];
    }
    return NULL;
}

static const char* core_set(DriveCore* core, const unsigned int vr[], size_t n, const double value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REALS || (vr[i] >= VR_OUTPUTS && vr[i] < VR_STATES))
            return "only parameters, inputs and (before initialization) states can be set";
        if ((vr[i] < VR_INPUTS || vr[i] >= VR_STATES) && core->stepping)
            return "parameters and start states are fixed after initialization";
        if (!core_finite(&value[i], 1)) return "values must be finite";
        core->r[vr[i]] = value[i];
    }
    core->outputs_stale = 1;
    return NULL;
}

static const char* core_do_step(DriveCore* core, double t, double step) {
    double left = step, h;
    if (!core->stepping || step < 0) return "doStep needs an initialized FMU and a non-negative step";
    while (left > 0) {
        h = left < MAX_STEP ? left : MAX_STEP;
        if (!core_advance(core, h)) return "the step function failed";
        left -= h;
    }
    if (!core_finite(core->r + VR_STATES, N_STATES)) return "the drive states diverged";
    core->time = t + step;
    return NULL;
}

#endif
