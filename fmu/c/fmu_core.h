/* The part of an FMU that both FMI wrappers share, for every FMU of the project (the drives,
 * the controller): the variables, the state machine, the checks of steps and values, and the
 * calls of the CasADi-generated functions.  It holds no equations.  model_config.h (written by
 * fmu/export.py) gives the sizes, the start values, the GUID and the parameters' admissible
 * ranges; value references index one array of reals laid out as
 * [parameters | inputs | outputs | states].
 *
 * The generated functions are STEP_FUNCTION(x, u, p, h, t) -> (x after h, y) and
 * OUTPUT_FUNCTION(x, u, p, t) -> y, t the time at the start of the call: a model whose
 * functions take fewer inputs (the drives' take no time) never reads the pointers after its
 * own.  Optional, from model_config.h:
 *   SAMPLE_PERIOD(r)          a sampled model: a step is a whole number of samples of this
 *                             period [s] (otherwise equal substeps of at most MAX_STEP);
 *   OUTPUTS_FOLLOW_TIME       the outputs depend on the time: they are computed at the FMU's
 *                             time on the next read after a step, not taken from the step;
 *   PARAMETERS_CONSISTENT(r)  NULL, or the message of a rule that joins several parameters;
 *   STEP_FAILURE_MESSAGE()    why the step function failed, for the logger (otherwise a
 *                             generic message).
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model_config.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

typedef long long casadi_int;
int STEP_FUNCTION(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int CAT(STEP_FUNCTION, _work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
int OUTPUT_FUNCTION(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int CAT(OUTPUT_FUNCTION, _work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

#define N_REALS (N_PARAMETERS + N_INPUTS + N_OUTPUTS + N_STATES)
#define VR_INPUTS N_PARAMETERS
#define VR_OUTPUTS (N_PARAMETERS + N_INPUTS)
#define VR_STATES (N_PARAMETERS + N_INPUTS + N_OUTPUTS)

/* a communication point may differ from the FMU's time by the rounding of the master's own
 * time arithmetic (fmpy: n h - (n - 1) h; libcosim: integer nanoseconds), not by more */
#define TIME_TOLERANCE 1e-9

/* the states of both standards' co-simulation state machines that this FMU can be in */
typedef enum {
    CORE_INSTANTIATED,      /* parameters, start states and inputs can be set */
    CORE_INITIALIZATION,    /* the same, and outputs can be read */
    CORE_STEPPING,          /* inputs can be set, outputs read, steps taken */
    CORE_FAILED,            /* a step diverged: outputs can be read, the FMU terminated or reset */
    CORE_TERMINATED         /* outputs can be read, the FMU reset or freed */
} CoreState;

typedef struct {
    double r[N_REALS];
    double time;
    int outputs_stale;
    CoreState state;
    char message[256];      /* the last error, formatted for the logger */
    casadi_int* iw;
    double* w;
    const double** arg;
    double** res;
} FmuCore;

static void core_start_values(FmuCore* core) {
    static const double parameters[] = PARAMETER_START;
    static const double inputs[] = INPUT_START;
    static const double states[] = STATE_START;
    memcpy(core->r, parameters, sizeof(parameters));
    memcpy(core->r + VR_INPUTS, inputs, sizeof(inputs));
    memset(core->r + VR_OUTPUTS, 0, N_OUTPUTS * sizeof(double));
    memcpy(core->r + VR_STATES, states, sizeof(states));
    core->time = 0.0;
    core->outputs_stale = 1;
    core->state = CORE_INSTANTIATED;
}

static casadi_int larger(casadi_int a, casadi_int b) { return a > b ? a : b; }

static int core_init(FmuCore* core) {
    casadi_int arg, res, iw, w, arg2, res2, iw2, w2;
    CAT(STEP_FUNCTION, _work)(&arg, &res, &iw, &w);
    CAT(OUTPUT_FUNCTION, _work)(&arg2, &res2, &iw2, &w2);
    /* one work space serves both functions: they are never called at once */
    core->arg = (const double**)calloc(larger(larger(arg, arg2), 5), sizeof(double*));
    core->res = (double**)calloc(larger(larger(res, res2), 2), sizeof(double*));
    core->iw = (casadi_int*)calloc(larger(larger(iw, iw2), 1), sizeof(casadi_int));
    core->w = (double*)calloc(larger(larger(w, w2), 1), sizeof(double));
    core_start_values(core);
    return core->arg && core->res && core->iw && core->w;
}

static void core_free(FmuCore* core) {
    free(core->arg); free(core->res); free(core->iw); free(core->w);
}

static int core_finite(const double* v, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) if (!isfinite(v[i])) return 0;
    return 1;
}

/* a formatted error message, kept in the core until the wrapper has logged it */
static const char* core_error(FmuCore* core, const char* format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(core->message, sizeof(core->message), format, args);
    va_end(args);
    return core->message;
}

static const char* state_name(CoreState state) {
    static const char* names[] = {"instantiated (not yet initialized)", "in initialization mode", "in step mode",
                                  "failed (a step diverged)", "terminated"};
    return names[state];
}

/* NULL if the current state is one of the allowed, else the error */
static const char* core_allowed(FmuCore* core, const char* function, unsigned allowed) {
    if (allowed & (1u << core->state)) return NULL;
    return core_error(core, "%s is not allowed when the FMU is %s", function, state_name(core->state));
}
#define IN(s) (1u << (s))
/* where values can be read: from initialization on, also after an error or terminate */
#define CORE_GET_STATES (IN(CORE_INITIALIZATION) | IN(CORE_STEPPING) | IN(CORE_FAILED) | IN(CORE_TERMINATED))

/* the outputs from the states, inputs and parameters as they are now (no time passes) */
static int core_refresh_outputs(FmuCore* core) {
    core->arg[0] = core->r + VR_STATES;
    core->arg[1] = core->r + VR_INPUTS;
    core->arg[2] = core->r;
    core->arg[3] = &core->time;
    core->res[0] = core->r + VR_OUTPUTS;
    if (OUTPUT_FUNCTION(core->arg, core->res, core->iw, core->w, 0) != 0) return 0;
    core->outputs_stale = 0;
    return 1;
}

/* one call of the generated step function from t over h > 0, inputs held */
static int core_advance(FmuCore* core, double t, double h) {
    double x_next[N_STATES];
    core->arg[0] = core->r + VR_STATES;
    core->arg[1] = core->r + VR_INPUTS;
    core->arg[2] = core->r;
    core->arg[3] = &h;
    core->arg[4] = &t;
    core->res[0] = x_next;
    core->res[1] = core->r + VR_OUTPUTS;
    if (STEP_FUNCTION(core->arg, core->res, core->iw, core->w, 0) != 0) return 0;
    memcpy(core->r + VR_STATES, x_next, sizeof(x_next));
    core->outputs_stale = 0;
    return 1;
}

static const char* core_enter_initialization(FmuCore* core) {
    const char* error = core_allowed(core, "enterInitializationMode", IN(CORE_INSTANTIATED));
    if (error) return error;
    core->state = CORE_INITIALIZATION;
    return NULL;
}

/* the end of initialization: every parameter in its range (hardware/parameters.py's rules),
 * every start value finite; returns an error message or NULL */
static const char* core_exit_initialization(FmuCore* core) {
    static const char* names[] = PARAMETER_NAMES;
    static const char* rules[] = PARAMETER_RULES;
    int k;
    const char* error = core_allowed(core, "exitInitializationMode", IN(CORE_INITIALIZATION));
    if (error) return error;
    for (k = 0; k < N_PARAMETERS; k++)
        if (!parameter_admissible(k, core->r[k]))
            return core_error(core, "parameter %s must be %s, got %.17g", names[k], rules[k], core->r[k]);
#ifdef PARAMETERS_CONSISTENT
    error = PARAMETERS_CONSISTENT(core->r);
    if (error) return core_error(core, "%s", error);
#endif
    if (!core_finite(core->r, VR_OUTPUTS) || !core_finite(core->r + VR_STATES, N_STATES))
        return "an input or state start value is not finite";
    if (!core_refresh_outputs(core)) return "the output function failed";
    core->state = CORE_STEPPING;
    return NULL;
}

static const char* core_terminate(FmuCore* core) {
    const char* error = core_allowed(core, "terminate", IN(CORE_STEPPING) | IN(CORE_FAILED));
    if (error) return error;
    core->state = CORE_TERMINATED;
    return NULL;
}

static const char* core_set_start_time(FmuCore* core, const char* function, double start) {
    const char* error = core_allowed(core, function, IN(CORE_INSTANTIATED));
    if (error) return error;
    if (!isfinite(start)) return core_error(core, "the start time must be finite, got %g", start);
    core->time = start;
    return NULL;
}

static const char* core_get(FmuCore* core, const unsigned int vr[], size_t n, double value[]) {
    size_t i;
    const char* error = core_allowed(core, "get", CORE_GET_STATES);
    if (error) return error;
    /* outputs follow every change of an input, a parameter or a start state at once */
    if (core->outputs_stale && core->state != CORE_FAILED && !core_refresh_outputs(core))
        return "the output function failed";
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return core_error(core, "unknown value reference %u", vr[i]);
        value[i] = core->r[vr[i]];
    }
    return NULL;
}

static const char* core_set(FmuCore* core, const unsigned int vr[], size_t n, const double value[]) {
    size_t i;
    const char* error = core_allowed(core, "set", IN(CORE_INSTANTIATED) | IN(CORE_INITIALIZATION)
                                                  | IN(CORE_STEPPING));
    if (error) return error;
    /* check all before changing any, so that a refused call leaves the FMU as it was */
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return core_error(core, "unknown value reference %u", vr[i]);
        if (vr[i] >= VR_OUTPUTS && vr[i] < VR_STATES)
            return core_error(core, "value reference %u is an output: only parameters, inputs and (before "
                                    "initialization ends) states can be set", vr[i]);
        if ((vr[i] < VR_INPUTS || vr[i] >= VR_STATES) && core->state == CORE_STEPPING)
            return core_error(core, "value reference %u: parameters and start states are fixed after "
                                    "initialization", vr[i]);
        if (!isfinite(value[i]))
            return core_error(core, "value reference %u: values must be finite, got %g", vr[i], value[i]);
    }
    for (i = 0; i < n; i++) core->r[vr[i]] = value[i];
    if (n > 0) core->outputs_stale = 1;
    return NULL;
}

#ifdef SAMPLE_PERIOD
/* a sampled model: the number of whole samples that make the step, or 0 if it is none */
static long long substeps(FmuCore* core, double step) {
    double period = SAMPLE_PERIOD(core->r), n = nearbyint(step / period);
    return n >= 1 && fabs(n * period - step) <= 1e-9 * step ? (long long)n : 0;
}
#define LONGEST_STEP(core) (MAX_SUBSTEPS * SAMPLE_PERIOD((core)->r))
#else
/* the number of substeps of at most MAX_STEP (up to rounding) that cover the step */
static long long substeps(FmuCore* core, double step) {
    long long n = (long long)ceil(step / MAX_STEP * (1.0 - 1e-9));
    (void)core;
    return n < 1 ? 1 : n;
}
#define LONGEST_STEP(core) (MAX_SUBSTEPS * MAX_STEP)
#endif

static const char* core_do_step(FmuCore* core, double t, double step) {
    long long n, k;
    double h;
    const char* error = core_allowed(core, "doStep", IN(CORE_STEPPING));
    if (error) return error;
    if (!isfinite(t) || fabs(t - core->time) > TIME_TOLERANCE * fmax(1.0, fabs(core->time)))
        return core_error(core, "doStep: the communication point %.17g s is not the FMU's time %.17g s",
                          t, core->time);
    if (!isfinite(step) || step < 0)
        return core_error(core, "doStep: the step size must be finite and not negative, got %g s", step);
    if (step > LONGEST_STEP(core))
        return core_error(core, "doStep: a step of %g s is longer than the longest this FMU takes, %g s",
                          step, LONGEST_STEP(core));
    if (step == 0) return NULL;
    n = substeps(core, step);
#ifdef SAMPLE_PERIOD
    if (n == 0)
        return core_error(core, "doStep: a step of %.17g s is not a whole number of samples of %.17g s",
                          step, SAMPLE_PERIOD(core->r));
#endif
    h = step / (double)n;
    for (k = 0; k < n; k++) {
        if (!core_advance(core, t + (double)k * h, h)) {
            core->state = CORE_FAILED;
#ifdef STEP_FAILURE_MESSAGE
            return core_error(core, "%s", STEP_FAILURE_MESSAGE());
#else
            return "the step function failed";
#endif
        }
    }
    if (!core_finite(core->r + VR_STATES, N_STATES)) {
        core->state = CORE_FAILED;
        return "the states diverged";
    }
    core->time = t + step;
#ifdef OUTPUTS_FOLLOW_TIME
    core->outputs_stale = 1;
#endif
    return NULL;
}

#endif
