/* The realistic walker's whole step in C: RealisticWalker.walk_step (no trace, no record, no
 * friction, the constant push-off) as one call, on mechanics_run.c's runs.
 *
 * The heel strike, the push-off run, the swing's start (the knee's latch swapped for its stop,
 * the trajectory planned from the state there), the swing's phases with the swing foot's change
 * of floor between them, the fall tests and the relabelling: every branch and every
 * floating-point operation follows the Python in the same order, so that both give the same
 * step bit for bit.  What is left to Python is what it only formats: a fall's reason, the
 * events' names.  Written once for both: the swing's knots (symbolic.realistic_walker.swing_knots)
 * come in as the controller's numbers, the rules as data (Witness packing, Landing, FootOffFloor).
 */
#include <math.h>
#include <string.h>

#include "walk_step.h"

/* RealisticWalker's state-dependent parts of swing_parameters: the template's start angle
 * and rate, the time left to T*, the join, the extra knot and the swing start */
static void swing_law(const MR_Walk *w, double start_angle, double start_rate, double s, double *law) {
    double join, knot_time, knot_angle, angle = w->spring ? w->swing_law[6] : start_angle;
    double a = w->knot_fraction * w->step_time, b = s + w->minimum_swing * w->step_time;
    memcpy(law, w->swing_law, MR_WALK_LAW * sizeof(double));
    /* Python's max(a, b): the first unless the second is larger */
    join = (b > a ? b : a) - s;
    a = w->extra_knot_time * w->step_time - s;
    b = w->extra_knot_share * join;
    knot_time = b > a ? b : a;
    knot_angle = angle + w->extra_knot_way * (w->interleg_angle - angle);
    if (!w->spring) {
        law[6] = start_angle;
        law[7] = start_rate;
        law[13] = knot_angle;
    }
    law[8] = w->step_time - s;
    law[11] = join;
    law[12] = knot_time;
    law[14] = s;
}

/* Witness.affine(((END_Q + i, 1), (END_Q + j, -1)), (c,)) and friends, packed as step_loop.c reads them */
static int pack_ankle(double *p, double ankle_end) {
    double v[] = {1, 1, 2, MC_END_Q + 8, 1.0, MC_END_Q + 7, -1.0, 1, -ankle_end};
    memcpy(p, v, sizeof v);
    return 9;
}

static int pack_hip(double *p, double fall_height) {
    double v[] = {1, 1, 1, MC_END_Q + 1, 1.0, 1, -fall_height};
    memcpy(p, v, sizeof v);
    return 7;
}

/* the hip's witness, or the larger of the heel's and the toe's heights above the landing floor */
static int pack_landing(double *p, double fall_height, double foot_floor, double landing_floor) {
    double v[] = {2,  1, 1, MC_END_Q + 1, 1.0, 1, -fall_height, 2, 1, MC_END_GAPS + 8, -1.0, 2, -foot_floor, landing_floor,
                  1, MC_END_GAPS + 10, -1.0, 2, -foot_floor, landing_floor};
    memcpy(p, v, sizeof v);
    return 20;
}

static int swapped(int id) {
    static const int other[MC_N_CONSTRAINTS] = {MC_HIP,    MC_KNEE_STOP_2, MC_KNEE_STOP_1, MC_KNEE_LATCH_2,
                                                MC_KNEE_LATCH_1, MC_HEEL_2, MC_TOE_2, MC_HEEL_1,
                                                MC_TOE_1,  MC_FLEXION_2,   MC_FLEXION_1};
    return other[id];
}

/* one run of simulate_until, its events appended to the step's */
static int run(MR_Mechanics *m, MR_Walk *w, double *q, double *qd, double t, double duration, const double *law,
               const double *witness, int stop, int landing) {
    MR_Until *u = &w->until;
    int rc;
    u->law = law;
    u->n_law = MR_WALK_LAW;
    u->witness = witness;
    u->stop_off_floor = stop;
    u->landing = landing;
    u->project = 1;
    u->events = w->events + w->n_events;
    u->max_events = w->max_events - w->n_events;
    rc = mr_simulate_until(m, q, qd, t, duration, u);
    if (rc == MC_OK) w->n_events += u->n_events;
    return rc;
}

static MR_Event *add(MR_Walk *w, int kind, double t) {
    MR_Event *e;
    if (w->n_events == w->max_events) return NULL;
    e = &w->events[w->n_events++];
    e->time = t;
    e->loss = 0.0;
    e->kind = kind;
    e->n_names = 0;
    return e;
}

#define FAILED(rc_, t_) return (w->outcome = MR_WALK_FAILED, w->failure = (rc_), w->time = (t_), (rc_))
/* a fall: Python names it and forgets the views, as RealisticWalker.walk_step's fall_of */
#define FELL(kind_, t_) return (w->outcome = (kind_), w->time = (t_), MC_OK)

int mr_walk_step(MR_Mechanics *m, double *q, double *qd, MR_Walk *w) {
    static const double zero_u[3] = {0};
    double push[MR_WALK_LAW], law[MR_WALK_LAW], hip[8], ankle[9], landing_witness[20];
    double t = 0.0, swing_start, landing_floor = -w->floor_height, r = w->foot_radius;
    int rc, i, phase, n_phases = 0, witnesses[3], stops[3], last = 0;
    MC_Terms terms;
    w->n_events = 0;
    w->loss = 0.0;
    w->outcome = MR_WALK_FAILED;
    if (w->n_pending) {
        MR_Event *e = add(w, MR_EVENT_IMPACT, 0.0);
        if (!e) FAILED(MC_TOO_MANY_EVENTS, 0.0);
        if ((rc = mr_strike(m, q, qd, w->pending, w->n_pending, e))) FAILED(rc, 0.0);
        w->loss = e->loss;
    }
    memcpy(push, w->push_law, sizeof push);
    pack_ankle(ankle, q[8] - q[7] - w->push_off_range);
    if ((rc = run(m, w, q, qd, 0.0, w->max_time, push, ankle, 0, 0))) FAILED(rc, m->failure_time);
    t = w->until.time;
    if (t >= w->max_time - 1e-12) {
        w->fall_rate = qd[0];
        FELL(MR_WALK_PUSH_OFF_LONG, t);
    }
    swing_start = t;
    if (!add(w, MR_EVENT_SWING, t)) FAILED(MC_TOO_MANY_EVENTS, t);
    for (i = 0; i < m->n_active; i++)
        if (m->active[i] == MC_KNEE_LATCH_2) m->active[i] = MC_KNEE_STOP_2;
    swing_law(w, q[6] - q[3], qd[6] - qd[3], swing_start, law);
    w->swing_start = swing_start;
    pack_hip(hip, w->fall_height);
    pack_landing(landing_witness, w->fall_height, m->anchors[5], landing_floor);
    /* the phases: 0 the hip's witness stopped by the foot leaving the floor, 1 the landing
     * floor's witness, 2 the hip's witness */
    if (mr_foot_on_floor(m, 2)) witnesses[n_phases] = 0, stops[n_phases++] = 2;
    if (landing_floor != m->anchors[5]) witnesses[n_phases] = 1, stops[n_phases++] = 0;
    witnesses[n_phases] = 0, stops[n_phases++] = 0;
    for (phase = 0; phase < n_phases; phase++) {
        int landing_phase = witnesses[phase] == 1;
        if (landing_phase) {
            double lowest;
            if ((rc = mc_terms(q, qd, zero_u, m->anchors, &terms))) FAILED(rc, t);
            lowest = terms.phi[10] < terms.phi[8] ? terms.phi[10] : terms.phi[8]; /* Python's min */
            if (landing_floor - (lowest + m->anchors[5]) <= 0) { /* already above the landing floor */
                m->anchors[5] = landing_floor;
                continue;
            }
        }
        if ((rc = run(m, w, q, qd, t, swing_start + w->max_time - t, law, landing_phase ? landing_witness : hip,
                      stops[phase], 2)))
            FAILED(rc, m->failure_time);
        t = w->until.time;
        last = w->until.n_events ? w->events[w->n_events - 1].kind : 0;
        if (!w->until.n_events || last == MR_EVENT_PENDING || q[1] - w->fall_height <= 0) break;
        if (landing_phase) m->anchors[5] = landing_floor;
    }
    w->time = t;
    w->fall_rate = qd[0];
    if (q[1] - w->fall_height <= 0) FELL(MR_WALK_HIP_LOW, t);
    if (!(w->until.n_events && last == MR_EVENT_PENDING)) FELL(MR_WALK_NO_STRIKE, t);
    if (m->anchors[5] != landing_floor) {
        w->landing_floor = landing_floor;
        w->foot_floor = m->anchors[5];
        FELL(landing_floor > m->anchors[5] ? MR_WALK_TRIP : MR_WALK_NEVER_LEFT, t);
    }
    {
        const MR_Event *e = &w->events[w->n_events - 1];
        int heel = 0, toe = 0, active[MC_N_CONSTRAINTS];
        double q0[MC_N], qd0[MC_N], anchors[MC_N_ANCHORS];
        static const int swap[MC_N] = {0, 1, 2, 6, 7, 8, 3, 4, 5};
        for (i = 0; i < e->n_names; i++) {
            heel |= e->names[i] == MC_HEEL_2;
            toe |= e->names[i] == MC_TOE_2;
        }
        w->n_pending = 0;
        if (heel) w->pending[w->n_pending++] = MC_HEEL_1;
        if (toe) w->pending[w->n_pending++] = MC_TOE_1;
        if ((rc = mc_terms(q, qd, zero_u, m->anchors, &terms))) FAILED(rc, t);
        w->step_length = (terms.rolled[2] - r * q[8]) - (terms.rolled[0] - r * q[5]);
        w->interleg_angle_at_strike = q[6] - q[3];
        memcpy(q0, q, sizeof q0);
        memcpy(qd0, qd, sizeof qd0);
        for (i = 0; i < MC_N; i++) q[i] = q0[swap[i]], qd[i] = qd0[swap[i]];
        for (i = 0; i < m->n_active; i++) active[i] = swapped(m->active[i]);
        memcpy(m->active, active, (size_t)m->n_active * sizeof(int));
        anchors[0] = m->anchors[2], anchors[1] = m->anchors[3], anchors[2] = m->anchors[0];
        anchors[3] = m->anchors[1], anchors[4] = m->anchors[5], anchors[5] = m->anchors[4];
        q[1] -= anchors[4]; /* the new stance floor becomes height 0 */
        m->anchors[0] = anchors[0], m->anchors[1] = anchors[1], m->anchors[2] = anchors[2];
        m->anchors[3] = anchors[3];
        m->anchors[4] = anchors[4] - anchors[4];
        m->anchors[5] = anchors[5] - anchors[4];
    }
    w->outcome = MR_WALK_STEP;
    return MC_OK;
}

/* mr_walk_step over the floors floors[0 .. n), each step from where the one before ended, until
 * one ends otherwise than in a step (a fall or a failure, in w): the steps walked in *done. The
 * trials of a random floor walk here in one call instead of one call a step. A step whose events
 * outgrow the list is put back as it started (the state, the contacts, their anchors, the
 * pending ones) and ends the call with MC_TOO_MANY_EVENTS, *done at it: the caller walks that
 * step on its longer lists and calls again for the rest. */
int mr_walk_steps(MR_Mechanics *m, double *q, double *qd, MR_Walk *w, const double *floors, int n, int *done) {
    double q0[MC_N], qd0[MC_N], anchors0[MC_N_ANCHORS];
    int active0[MC_N_CONSTRAINTS], pending0[4], n_active0, n_pending0, k, rc = MC_OK;
    for (k = 0; k < n; k++) {
        memcpy(q0, q, sizeof q0);
        memcpy(qd0, qd, sizeof qd0);
        memcpy(anchors0, m->anchors, sizeof anchors0);
        memcpy(active0, m->active, sizeof active0);
        memcpy(pending0, w->pending, sizeof pending0);
        n_active0 = m->n_active;
        n_pending0 = w->n_pending;
        w->floor_height = floors[k];
        rc = mr_walk_step(m, q, qd, w);
        if (rc == MC_TOO_MANY_EVENTS) {
            memcpy(q, q0, sizeof q0);
            memcpy(qd, qd0, sizeof qd0);
            memcpy(m->anchors, anchors0, sizeof anchors0);
            memcpy(m->active, active0, sizeof active0);
            memcpy(w->pending, pending0, sizeof pending0);
            m->n_active = n_active0;
            w->n_pending = n_pending0;
            break;
        }
        if (rc || w->outcome != MR_WALK_STEP) break;
    }
    *done = k;
    return rc;
}

/* the size of MR_Walk, which symbolic.seven_link.CWalk lays out again */
long mr_walk_size(void) { return (long)sizeof(MR_Walk); }
