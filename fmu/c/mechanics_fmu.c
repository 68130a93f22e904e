/* The seven-link mechanics' FMU: the step and output functions the shared core (fmu_core.h)
 * calls, in the calling convention of CasADi's generated code, hand-written around
 * mechanics_run.c.  One call is one sample of co_simulate's mechanics: the knee latch
 * released on a rising edge of knee_k.release (the swing begins), or else the swing foot
 * moved to its landing floor once it is clear of both floors, then simulate_until over the
 * sample with the couplings' springs and dampers pulling each joint towards its drive's
 * position at the sample's start, extrapolated with the drive's rate.
 *
 * The state is reals, as the core keeps it: q, qd, the active set (constraint id + 1 per
 * slot in its order, 0 past its end), the contact constants, the swing's bookkeeping.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "mechanics_run.h"
#include "model_config.h"

typedef long long int casadi_int;

/* parameters */
#define P_STIFFNESS 0
#define P_DAMPING 3
#define P_SAMPLE 6
#define P_EVENT_TOLERANCE 7
#define P_FLOORS 8
/* inputs */
#define U_DRIVE_ANGLE 0
#define U_DRIVE_RATE 3
#define U_RELEASE 6
/* states */
#define X_Q 0
#define X_QD 9
#define X_ACTIVE 18
#define X_ANCHORS (X_ACTIVE + MC_N_CONSTRAINTS)
#define X_SWING (X_ANCHORS + MC_N_ANCHORS)
#define X_LEVEL_SET (X_SWING + 1)
#define X_SWINGS (X_SWING + 2)
#define X_RELEASE (X_SWING + 3)
#define X_EVENTS (X_SWING + 5)
#define X_DISSIPATED (X_SWING + 6)
#define X_LAST_IMPACT (X_SWING + 7)
#define X_SIZE (X_SWING + 8)
/* outputs */
#define Y_ANGLES 0
#define Y_RATES 6
#define Y_HEEL 12
#define Y_LATCHED 14
#define Y_JOINT_ANGLE 16
#define Y_JOINT_RATE 19
#define Y_HIP 22
#define Y_BODY 24
#define Y_EVENTS 25
#define Y_DISSIPATED 26
#define Y_LAST_IMPACT 27
#define Y_SIZE 28

#if X_SIZE != N_STATES || Y_SIZE != N_OUTPUTS || P_FLOORS + N_FLOORS != N_PARAMETERS || N_FLOORS > MR_MAX_FLOORS
#error "model_config.h does not describe this FMU's layout"
#endif

static __thread char failure[200];

const char *mechanics_fmu_failure(void) { return failure; }

static const char *reason(int code) {
    switch (code) {
        case MC_SINGULAR: return "a singular contact set";
        case MC_TOO_MANY: return "more unilateral contacts than the compiled step's four";
        case MC_NO_ADMISSIBLE_SET: return "no admissible set of contacts for this impact";
        case MC_DIVERGED: return "the integration diverged (a non-finite state, or a rate beyond 10000 rad/s or m/s)";
        case MC_ERROR: return "a generated function failed";
        default: return "an unknown failure";
    }
}

static int load(MR_Mechanics *m, const double *x, const double *p) {
    int k;
    memset(m, 0, sizeof *m);
    for (k = 0; k < MC_N_CONSTRAINTS && x[X_ACTIVE + k] > 0.5; k++) {
        int id = (int)nearbyint(x[X_ACTIVE + k]) - 1;
        if (id < 0 || id >= MC_N_CONSTRAINTS) return MC_ERROR;
        m->active[k] = id;
    }
    m->n_active = k;
    memcpy(m->anchors, x + X_ANCHORS, MC_N_ANCHORS * sizeof(double));
    memcpy(m->law + 6, p + P_STIFFNESS, 3 * sizeof(double));
    memcpy(m->law + 9, p + P_DAMPING, 3 * sizeof(double));
    m->n_end = N_END;
    m->event_tolerance = p[P_EVENT_TOLERANCE];
    m->swing_side = (int)nearbyint(x[X_SWING]);
    m->level_set = x[X_LEVEL_SET] > 0.5;
    m->swings = (int)nearbyint(x[X_SWINGS]);
    m->n_floor_heights = N_FLOORS;
    memcpy(m->floor_heights, p + P_FLOORS, N_FLOORS * sizeof(double));
    m->n_events = (long)nearbyint(x[X_EVENTS]);
    m->dissipated = x[X_DISSIPATED];
    m->last_impact_time = x[X_LAST_IMPACT];
    return MC_OK;
}

static void store(const MR_Mechanics *m, double *x) {
    int k;
    for (k = 0; k < MC_N_CONSTRAINTS; k++) x[X_ACTIVE + k] = k < m->n_active ? m->active[k] + 1.0 : 0.0;
    memcpy(x + X_ANCHORS, m->anchors, MC_N_ANCHORS * sizeof(double));
    x[X_SWING] = m->swing_side;
    x[X_LEVEL_SET] = m->level_set;
    x[X_SWINGS] = m->swings;
    x[X_EVENTS] = (double)m->n_events;
    x[X_DISSIPATED] = m->dissipated;
    x[X_LAST_IMPACT] = m->last_impact_time;
}

static void outputs(const double *x, double *y) {
    static const int distal[3] = {6, 5, 8}, proximal[3] = {3, 4, 7};
    int k, heel[2] = {0, 0}, latched[2] = {0, 0};
    for (k = 0; k < 6; k++) {
        y[Y_ANGLES + k] = x[X_Q + 3 + k];
        y[Y_RATES + k] = x[X_QD + 3 + k];
    }
    for (k = 0; k < MC_N_CONSTRAINTS && x[X_ACTIVE + k] > 0.5; k++) {
        int id = (int)nearbyint(x[X_ACTIVE + k]) - 1;
        if (id == MC_HEEL_1) heel[0] = 1;
        if (id == MC_HEEL_2) heel[1] = 1;
        if (id == MC_KNEE_LATCH_1) latched[0] = 1;
        if (id == MC_KNEE_LATCH_2) latched[1] = 1;
    }
    for (k = 0; k < 2; k++) {
        y[Y_HEEL + k] = heel[k];
        y[Y_LATCHED + k] = latched[k];
    }
    for (k = 0; k < 3; k++) {
        y[Y_JOINT_ANGLE + k] = x[X_Q + distal[k]] - x[X_Q + proximal[k]];
        y[Y_JOINT_RATE + k] = x[X_QD + distal[k]] - x[X_QD + proximal[k]];
    }
    y[Y_HIP] = x[X_Q + 0];
    y[Y_HIP + 1] = x[X_Q + 1];
    y[Y_BODY] = x[X_Q + 2];
    y[Y_EVENTS] = x[X_EVENTS];
    y[Y_DISSIPATED] = x[X_DISSIPATED];
    y[Y_LAST_IMPACT] = x[X_LAST_IMPACT];
}

/* (x, u, p, h, t) -> (x after h, y) */
int mechanics_fmu_step(const double **arg, double **res, casadi_int *iw, double *w, int mem) {
    static __thread MR_Mechanics m;
    const double *x = arg[0], *u = arg[1], *p = arg[2];
    double h = *arg[3], t = *arg[4], *next = res[0], q[MC_N], qd[MC_N];
    int rc, side, released = 0;
    (void)iw;
    (void)w;
    (void)mem;
    failure[0] = '\0';
    m.failure_time = t;
    if ((rc = load(&m, x, p))) goto failed;
    m.failure_time = t;
    memcpy(next, x, X_SIZE * sizeof(double));
    memcpy(q, x + X_Q, sizeof q);
    memcpy(qd, x + X_QD, sizeof qd);
    /* co_simulate's order: a swing that starts this sample, else the swing's landing floor */
    for (side = 1; side <= 2; side++) {
        int now = u[U_RELEASE + side - 1] > 0.5, before = x[X_RELEASE + side - 1] > 0.5;
        next[X_RELEASE + side - 1] = now;
        if (now && !before) {
            if ((rc = mr_release_knee(&m, side, q))) goto failed;
            released = 1;
        }
    }
    if (!released && m.swing_side) {
        if (mr_heel(&m, m.swing_side) && mr_latched(&m, m.swing_side))
            m.swing_side = 0; /* the heel strike: the swing is over */
        else if ((rc = mr_landing_floor(&m, q, qd)))
            goto failed;
    }
    memcpy(m.law, u + U_DRIVE_ANGLE, 3 * sizeof(double));
    memcpy(m.law + 3, u + U_DRIVE_RATE, 3 * sizeof(double));
    m.law[12] = t;
    if ((rc = mr_simulate(&m, q, qd, t, h, h))) goto failed;
    memcpy(next + X_Q, q, sizeof q);
    memcpy(next + X_QD, qd, sizeof qd);
    store(&m, next);
    if (res[1]) outputs(next, res[1]);
    return 0;
failed:
    snprintf(failure, sizeof failure, "the mechanics cannot go on: %s (at t = %.9g s)", reason(rc), m.failure_time);
    return 1;
}

int mechanics_fmu_step_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
    *sz_arg = 5;
    *sz_res = 2;
    *sz_iw = 0;
    *sz_w = 0;
    return 0;
}

/* (x, u, p, t) -> y */
int mechanics_fmu_output(const double **arg, double **res, casadi_int *iw, double *w, int mem) {
    (void)iw;
    (void)w;
    (void)mem;
    outputs(arg[0], res[0]);
    return 0;
}

int mechanics_fmu_output_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
    *sz_arg = 4;
    *sz_res = 1;
    *sz_iw = 0;
    *sz_w = 0;
    return 0;
}
