/* The seven-link mechanics' run (mechanics_run.c): simulate_until and co_simulate's part,
 * shared by the step library (symbolic.seven_link) and the mechanics' FMU. */
#ifndef MECHANICS_RUN_H
#define MECHANICS_RUN_H

#include "mechanics_core.h"

#define MR_MAX_END 256
#define MR_MAX_MODE 256
#define MR_START_WORK 8192
#define MR_MAX_FLOORS 4096

enum { MR_EVENT_RELEASE = 1, MR_EVENT_IMPACT = 2, MR_EVENT_CONTACT = 3, MR_EVENT_WITNESS = 4, MR_EVENT_PENDING = 5 };

/* how a run of mr_simulate_until ended */
enum { MR_END = 0, MR_WITNESS = 1, MR_STOPPED = 2, MR_PENDING = 3 };

/* one entry of simulate_until's event list: the constraints it names, an impact's released ones
 * as -1 - id after the ones it made */
typedef struct {
    double time;
    double loss;
    int kind;
    int n_names;
    int names[2 * MC_N_CONSTRAINTS];
} MR_Event;

/* what simulate_until takes beyond the mechanics' state: the torque law's parameters and the
 * hold flag, the witness (packed, or NULL), the stop and before-contact rules as data, the
 * time step, and the event list it fills */
typedef struct {
    const double *law;
    int n_law;
    int hold;
    const double *witness;
    int stop_off_floor; /* 0, or the leg whose foot off the floor after an event ends the run */
    int landing;        /* 0, or the leg whose heel or toe, about to land on a latched knee with its
                         * ankle ahead of the stance ankle, ends the run before the contact */
    double upper_leg_length, lower_leg_length;
    double dt;
    int project; /* project the start onto the active constraints first (SevenLinkMechanics.project) */
    MR_Event *events;
    int max_events;
    int n_events;
    int outcome; /* MR_END ... MR_PENDING */
    double time; /* the run's end */
} MR_Until;

typedef struct {
    int active[MC_N_CONSTRAINTS];
    int n_active;
    double anchors[MC_N_ANCHORS];
    double law[13]; /* coupling_law's parameters: drive angles, rates, stiffnesses, dampings, t0 */
    MC_View view;
    double mode[MR_MAX_MODE];
    int n_end; /* the length of a compiled end */
    double event_tolerance;
    /* co_simulate's part: the swing (0 between swings), whether its foot has moved to its
     * landing floor, how many swings began, the floor under each step's landing foot */
    int swing_side;
    int level_set;
    int swings;
    int n_floor_heights;
    double floor_heights[MR_MAX_FLOORS];
    /* what happened: events handled, the last one's kind and time, the last impact's time,
     * energy lost in impacts, the time of a failure */
    long n_events;
    int last_event;
    double last_event_time;
    double last_impact_time;
    double dissipated;
    double failure_time;
} MR_Mechanics;

int mr_same_name(int a, int b);
int mr_set_active(MR_Mechanics *m, const int *active, int n, const double *q);
int mr_simulate(MR_Mechanics *m, double *q, double *qd, double t, double duration, double dt);
int mr_simulate_until(MR_Mechanics *m, double *q, double *qd, double t, double duration, MR_Until *u);
void mr_sizes(long *out);
int mr_strike(MR_Mechanics *m, double *q, double *qd, const int *new_, int n_new, MR_Event *event);
int mr_heel(const MR_Mechanics *m, int side);
int mr_foot_on_floor(const MR_Mechanics *m, int side);
int mr_latched(const MR_Mechanics *m, int side);
int mr_release_knee(MR_Mechanics *m, int side, const double *q);
int mr_landing_floor(MR_Mechanics *m, const double *q, const double *qd);

#endif
