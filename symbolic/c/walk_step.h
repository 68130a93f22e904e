/* The realistic walker's whole step (walk_step.c), in the step library beside mechanics_run.c. */
#ifndef WALK_STEP_H
#define WALK_STEP_H

#include "mechanics_run.h"

#define MR_WALK_LAW 15 /* symbolic.realistic_walker.LAW_PARAMETERS */

/* how a step ended: a step, a fall (its kind decided by Python from fall_rate), or a failure */
enum {
    MR_WALK_STEP = 0,
    MR_WALK_PUSH_OFF_LONG = 1, /* the push-off did not end within max_time */
    MR_WALK_HIP_LOW = 2,       /* the hip dropped below fall_height */
    MR_WALK_NO_STRIKE = 3,     /* no heel strike within max_time of the swing start */
    MR_WALK_TRIP = 4,          /* landed before clearing a raised floor */
    MR_WALK_NEVER_LEFT = 5,    /* never left the old floor before a step-down */
    MR_WALK_FAILED = 6         /* a run failed (failure: the C core's code, time: when) */
};

typedef struct {
    /* the controller (RealisticControl, written once in Python: the push-off's parameters with
     * its torque, swing_parameters' entries that do not depend on the swing's start, and
     * swing_knots' numbers) */
    double push_law[MR_WALK_LAW];
    double swing_law[MR_WALK_LAW];
    int spring; /* hip_spring: the trajectory is the rest angle's, whatever the start */
    double step_time, knot_fraction, minimum_swing, extra_knot_time, extra_knot_way, extra_knot_share;
    double interleg_angle, push_off_range, foot_radius;
    /* the step: the floor under the landing foot [m, step-down positive], the longest phase [s],
     * the hip's height [m] below which the walker has fallen, the contacts the heel strike makes
     * (relabelled ones on return: the next step's) */
    double floor_height, max_time, fall_height;
    int pending[4];
    int n_pending;
    /* the runs' settings (dt, hold, the landing rule's leg lengths) and the step's event list */
    MR_Until until;
    MR_Event *events;
    int max_events;
    int n_events;
    /* what happened */
    int outcome;
    int failure;
    double time, swing_start, loss, step_length, interleg_angle_at_strike, fall_rate;
    double landing_floor, foot_floor;
} MR_Walk;

#define MR_EVENT_SWING 6 /* the swing's start, in a step's event list */

int mr_walk_step(MR_Mechanics *m, double *q, double *qd, MR_Walk *w);
int mr_walk_steps(MR_Mechanics *m, double *q, double *qd, MR_Walk *w, const double *floors, int n, int *done);
long mr_walk_size(void);

#endif
