/* The seven-link mechanics' run in C: SevenLinkMechanics.simulate_until (the compiled
 * branch, with hold = False, as fmu.cosimulation.co_simulate calls it every communication
 * step) around step_loop.c's seven_link_run, and co_simulate's own part of the mechanics
 * (the knee latch released for a swing, the swing foot moved to its landing floor).
 *
 * Every branch follows the Python in the same order; mechanics_core.c's decisions stand in
 * for the Python ones between the compiled calls.
 */
#include <math.h>
#include <string.h>

#include "mechanics_run.h"

typedef long long int casadi_int;

int seven_link_start(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int seven_link_start_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int seven_link_step(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int seven_link_step_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

typedef int (*mr_function)(const double **arg, double **res, casadi_int *iw, double *w, int mem);
typedef int (*mr_work)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int seven_link_run_with(mr_function step, mr_work work, double *now, const double *mode, double *clock,
                        const double *settings, const double *witness);

enum { RUN_END = 0, RUN_RELEASE = 1, RUN_EVENT = 2, RUN_WITNESS = 3, RUN_DIVERGED = 4 };

#define HEAD (2 * MC_ROWS * MC_MAX_FLOOR + MC_ROWS) /* the mode's masks before the anchors */
#define N_LAW 13                                    /* fmu.cosimulation.coupling_law's parameters */

/* SevenLinkMechanics.fill_mode: the view's masks, the anchors, the law's parameters, the hold
 * flag, the view's event rows */
static int fill_mode(MR_Mechanics *m, const MR_Until *u) {
    double *mode = m->mode;
    int law = HEAD + MC_N_ANCHORS, hold = law + u->n_law;
    if (hold + 1 + (MC_PACKED - HEAD) > MR_MAX_MODE) return MC_ERROR;
    memcpy(mode, m->view.packed, HEAD * sizeof(double));
    memcpy(mode + HEAD, m->anchors, MC_N_ANCHORS * sizeof(double));
    memcpy(mode + law, u->law, (size_t)u->n_law * sizeof(double));
    mode[hold] = u->hold ? 1.0 : 0.0;
    memcpy(mode + hold + 1, m->view.packed + HEAD, (MC_PACKED - HEAD) * sizeof(double));
    return MC_OK;
}

/* ------------------------------------------------------------------ steps specialized to a set
 *
 * A set's own step and start (symbolic.seven_link: only its independent rows in the solves, only
 * its own release sets) give the generic step's numbers bit for bit at a fraction of its work.
 * Python compiles them in libraries of their own and registers their addresses here
 * (mr_add_variant), keyed by the set's packed view; a run takes the generic step for a set that
 * has none yet, and asks for one (mr_request) once the set has been entered
 * mr_specialize_after times. */
typedef struct {
    double packed[MC_PACKED];
    mr_function step, start;
    mr_work step_work, start_work;
} Variant;

#define MR_MAX_VARIANTS 128
#define MR_MAX_REQUESTS 256
static const Variant generic = {{0}, seven_link_step, seven_link_start, seven_link_step_work, seven_link_start_work};
static Variant variants[MR_MAX_VARIANTS];
static int n_variants; /* stored after its entry is written: a run on another thread reads whole entries */
static double requests[MR_MAX_REQUESTS][MC_PACKED];
static char table_lock;
int mr_n_requests;           /* read by Python after a run */
long mr_specialized_runs;    /* loop calls on a specialized step (racy across threads: a count for tests) */
int mr_generic_only;         /* symbolic.seven_link.GENERIC_STEP */
int mr_specialize_after = 0; /* 0: never ask (Python sets its SPECIALIZE_AFTER) */

static void lock(void) {
    while (__atomic_test_and_set(&table_lock, __ATOMIC_ACQUIRE)) {
    }
}
static void unlock(void) { __atomic_clear(&table_lock, __ATOMIC_RELEASE); }

int mr_add_variant(const double *packed, void *step, void *step_work, void *start, void *start_work) {
    Variant *v;
    int n;
    lock();
    n = n_variants;
    if (n == MR_MAX_VARIANTS) {
        unlock();
        return MC_TOO_MANY;
    }
    v = &variants[n];
    memcpy(v->packed, packed, sizeof v->packed);
    v->step = (mr_function)step;
    v->step_work = (mr_work)step_work;
    v->start = (mr_function)start;
    v->start_work = (mr_work)start_work;
    __atomic_store_n(&n_variants, n + 1, __ATOMIC_RELEASE);
    unlock();
    return MC_OK;
}

/* the packed view of request i, MC_OK, or MC_ERROR past the last */
int mr_request(int i, double *packed) {
    if (i < 0 || i >= __atomic_load_n(&mr_n_requests, __ATOMIC_ACQUIRE)) return MC_ERROR;
    memcpy(packed, requests[i], sizeof requests[i]);
    return MC_OK;
}

static void ask(const double *packed) {
    lock();
    if (mr_n_requests < MR_MAX_REQUESTS) {
        memcpy(requests[mr_n_requests], packed, sizeof requests[0]);
        __atomic_store_n(&mr_n_requests, mr_n_requests + 1, __ATOMIC_RELEASE);
    }
    unlock();
}

/* the views of the active sets met so far, as SevenLinkMechanics.masks caches them: the rank
 * pattern of a contact set does not change within it, so a set's view is computed at the
 * first state it is met in (per thread, the oldest entry replaced when full) */
#define VIEW_CACHE 32
typedef struct {
    int n_active;
    int active[MC_N_CONSTRAINTS];
    MC_View view;
    int entries;            /* how often a run entered it */
    int asked;              /* whether its own step has been asked for */
    int looked_up;          /* how many variants there were when `variant` was looked up */
    const Variant *variant; /* its own step, or NULL */
} CachedView;
static __thread CachedView view_cache[VIEW_CACHE];
static __thread int n_cached, next_slot;

/* A run that fails, or a step that falls (Python calls mr_forget_views), may have met sets
 * first at the wild states of a falling or diverging walker, where a rank decided there need
 * not be the set's: its thread forgets every view, so that the runs after it decide theirs
 * again at their own states and do not depend on the falls before them. */
static void forget_views(void) { n_cached = next_slot = 0; }
void mr_forget_views(void) { forget_views(); } /* Python's, where its own part of a run failed */
int mr_cached_views(void) { return n_cached; } /* for the tests */

/* the step a run takes in the cached set c: its own where registered, else the generic one */
static const Variant *variant_of(CachedView *c) {
    int n = __atomic_load_n(&n_variants, __ATOMIC_ACQUIRE), i;
    c->entries++;
    if (c->looked_up != n) {
        c->variant = NULL;
        for (i = 0; i < n && !c->variant; i++)
            if (!memcmp(variants[i].packed, c->view.packed, sizeof c->view.packed)) c->variant = &variants[i];
        c->looked_up = n;
    }
    if (!c->variant && !c->asked && mr_specialize_after > 0 && c->entries >= mr_specialize_after) {
        c->asked = 1;
        ask(c->view.packed);
    }
    return c->variant && !mr_generic_only ? c->variant : &generic;
}

/* m->view of m's active set; with `variant`, the step a run takes in it too (a run entering it) */
static int view_at(MR_Mechanics *m, const double *q, const Variant **variant) {
    static const double zero[MC_N] = {0}, zero_u[3] = {0};
    MC_Terms t;
    CachedView *c;
    int rc, i;
    for (i = 0; i < n_cached; i++) {
        c = &view_cache[i];
        if (c->n_active == m->n_active && !memcmp(c->active, m->active, (size_t)m->n_active * sizeof(int))) {
            m->view = c->view;
            if (variant) *variant = variant_of(c);
            return MC_OK;
        }
    }
    for (i = 0; i < MC_N; i++) /* a view decided at a non-finite state would be anyone's */
        if (!isfinite(q[i])) return MC_DIVERGED;
    if ((rc = mc_terms(q, zero, zero_u, m->anchors, &t)) || (rc = mc_masks(&t, m->active, m->n_active, &m->view)))
        return rc;
    c = &view_cache[next_slot];
    next_slot = (next_slot + 1) % VIEW_CACHE;
    if (n_cached < VIEW_CACHE) n_cached++;
    memset(c, 0, sizeof *c);
    c->n_active = m->n_active;
    memcpy(c->active, m->active, (size_t)m->n_active * sizeof(int));
    c->view = m->view;
    c->looked_up = -1;
    if (variant) *variant = variant_of(c);
    return MC_OK;
}

/* simulate_until's fresh(): the compiled start at (q, qd) at time t */
static int fresh(MR_Mechanics *m, const Variant *v, const double *q, const double *qd, double t, double *out) {
    static __thread casadi_int iw[64];
    static __thread double w[MR_START_WORK];
    double start[29], total = 0.0;
    const double *arg[8];
    double *res[8];
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    int i;
    v->start_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > 64 || sz_w > MR_START_WORK) return MC_ERROR;
    memcpy(start, q, MC_N * sizeof(double));
    memcpy(start + MC_N, qd, MC_N * sizeof(double));
    memset(start + 2 * MC_N, 0, MC_N * sizeof(double));
    start[27] = 0.0;
    start[28] = t;
    arg[0] = start;
    arg[1] = m->mode;
    res[0] = out;
    if (v->start(arg, res, iw, w, 0)) return MC_ERROR;
    for (i = 0; i < 27; i++) total += out[i];
    if (!isfinite(total)) return MC_DIVERGED;
    for (i = MC_N; i < 2 * MC_N; i++)
        if (fabs(out[i]) > MC_MAX_RATE) return MC_DIVERGED;
    return MC_OK;
}

/* SevenLinkMechanics._violations: the inactive candidates whose gap is negative, by side
 * (heel, toe, hyperextension stop, flexion stop) */
static int violations(const MR_Mechanics *m, const double *gaps, int *hits) {
    static const int candidates[8] = {MC_HEEL_1, MC_TOE_1, MC_KNEE_STOP_1, MC_FLEXION_1,
                                      MC_HEEL_2, MC_TOE_2, MC_KNEE_STOP_2, MC_FLEXION_2};
    int i, n = 0;
    for (i = 0; i < 8; i++) {
        int c = candidates[i], named = 0, j;
        for (j = 0; j < m->n_active; j++) named |= mr_same_name(m->active[j], c);
        if (!named && gaps[mc_normal_row(c)] < -MC_GAP_TOLERANCE) hits[n++] = c;
    }
    return n;
}

int mr_same_name(int a, int b) {
    static const int name[MC_N_CONSTRAINTS] = {0, 1, 2, 1, 2, 3, 4, 5, 6, 7, 8};
    return name[a] == name[b];
}

int mr_set_active(MR_Mechanics *m, const int *active, int n, const double *q) {
    if (n > MC_N_CONSTRAINTS) return MC_TOO_MANY;
    memcpy(m->active, active, (size_t)n * sizeof(int));
    m->n_active = n;
    return view_at(m, q, NULL);
}

static void log_event(MR_Mechanics *m, int kind, double t) {
    m->n_events++;
    m->last_event = kind;
    m->last_event_time = t;
    if (kind == MR_EVENT_IMPACT) m->last_impact_time = t;
}

static int find(const MR_Mechanics *m, int id) {
    int i;
    for (i = 0; i < m->n_active; i++)
        if (m->active[i] == id) return i;
    return -1;
}

static int has(const MR_Mechanics *m, int id) { return find(m, id) >= 0; }

static int foot_on_floor(const MR_Mechanics *m, int side) {
    return has(m, side == 1 ? MC_HEEL_1 : MC_HEEL_2) || has(m, side == 1 ? MC_TOE_1 : MC_TOE_2);
}

/* the landing rule (RealisticWalker's before_contact): the leg's heel or toe among the new
 * contacts, its knee latched, its ankle ahead of the other leg's */
static int landing(const MR_Mechanics *m, const MR_Until *u, const double *q, const int *new_, int n_new) {
    int side = u->landing, i, touches = 0, upper = side == 1 ? 3 : 6, lower = upper + 1;
    int other_upper = side == 1 ? 6 : 3, other_lower = other_upper + 1;
    double ahead, other;
    for (i = 0; i < n_new; i++)
        touches |= new_[i] == (side == 1 ? MC_HEEL_1 : MC_HEEL_2) || new_[i] == (side == 1 ? MC_TOE_1 : MC_TOE_2);
    if (!touches || !has(m, side == 1 ? MC_KNEE_LATCH_1 : MC_KNEE_LATCH_2)) return 0;
    ahead = u->upper_leg_length * sin(q[upper]) + u->lower_leg_length * sin(q[lower]);
    other = u->upper_leg_length * sin(q[other_upper]) + u->lower_leg_length * sin(q[other_lower]);
    return ahead > other;
}

static MR_Event *add_event(MR_Until *u, int kind, double t, double loss) {
    MR_Event *e;
    if (u->events == NULL) return NULL;
    if (u->n_events == u->max_events) return NULL;
    e = &u->events[u->n_events++];
    e->time = t;
    e->loss = loss;
    e->kind = kind;
    e->n_names = 0;
    return e;
}

/* the end of a run: the state it returns, how and when it ended */
static int finish(MR_Until *u, double *q, double *qd, const double *q_end, const double *qd_end, int outcome,
                  double t) {
    memmove(q, q_end, MC_N * sizeof(double));
    memmove(qd, qd_end, MC_N * sizeof(double));
    u->outcome = outcome;
    u->time = t;
    return MC_OK;
}

#define FAIL(rc_) return (m->failure_time = t, (rc_) != MC_TOO_MANY_EVENTS ? forget_views() : (void)0, (rc_))
#define EVENT(e_, kind_, t_, loss_)                                              \
    do {                                                                         \
        if (u->events && !((e_) = add_event(u, (kind_), (t_), (loss_)))) FAIL(MC_TOO_MANY_EVENTS); \
    } while (0)
#define NAME(e_, id_)                                      \
    do {                                                   \
        if (e_) (e_)->names[(e_)->n_names++] = (id_);      \
    } while (0)

/* SevenLinkMechanics.simulate_until's compiled branch (consistent start, no record): from
 * (q, qd) at time t to the end time, the witness, the stop rule after an event or the landing
 * rule before a contact; q and qd are overwritten with the run's end state */
int mr_simulate_until(MR_Mechanics *m, double *q, double *qd, double t, double duration, MR_Until *u) {
    double now[MR_MAX_END], clock[1], settings[7], end_time = t + duration;
    int skip = 0, rc, code, i;
    MR_Event *e = NULL;
    const Variant *v = &generic;
    u->n_events = 0;
    if (m->n_end > MR_MAX_END) FAIL(MC_ERROR);
    if (u->project && (rc = mc_project(m->anchors, m->active, m->n_active, q, qd, 5))) FAIL(rc);
    if ((rc = view_at(m, q, &v)) || (rc = fill_mode(m, u)) || (rc = fresh(m, v, q, qd, t, now))) FAIL(rc);
    settings[0] = end_time;
    settings[1] = u->dt;
    settings[2] = m->event_tolerance;
    settings[3] = MC_RELEASE_TOLERANCE;
    settings[5] = (double)m->n_end;
    settings[6] = (double)(HEAD + MC_N_ANCHORS + u->n_law + 1 + MC_ROWS); /* fill_mode's floor rows */
    for (;;) {
        clock[0] = t;
        settings[4] = skip ? 1.0 : 0.0;
        if (v != &generic) mr_specialized_runs++;
        code = seven_link_run_with(v->step, v->step_work, now, m->mode, clock, settings, u->witness);
        t = clock[0];
        if (code == RUN_DIVERGED) FAIL(MC_DIVERGED);
        if (code > RUN_DIVERGED) FAIL(MC_ERROR);
        skip = 0;
        if (code == RUN_END) return finish(u, q, qd, now + MC_END_Q, now + MC_END_QD, MR_END, t);
        if (code == RUN_WITNESS) {
            EVENT(e, MR_EVENT_WITNESS, t, 0.0);
            return finish(u, q, qd, now + MC_END_Q, now + MC_END_QD, MR_WITNESS, t);
        }
        if (code == RUN_RELEASE) {
            int kept[MC_N_CONSTRAINTS], n_kept, j;
            if ((rc = mc_release_at(now, m->active, m->n_active, m->anchors, &m->view, kept, &n_kept))) FAIL(rc);
            if (n_kept == m->n_active) { /* the quick test is stricter here: test again next step */
                skip = 1;
                continue;
            }
            log_event(m, MR_EVENT_RELEASE, t);
            EVENT(e, MR_EVENT_RELEASE, t, 0.0);
            for (i = 0; i < m->n_active; i++) {
                int kept_it = 0;
                for (j = 0; j < n_kept; j++) kept_it |= kept[j] == m->active[i];
                if (!kept_it) NAME(e, m->active[i]);
            }
            memcpy(m->active, kept, (size_t)n_kept * sizeof(int));
            m->n_active = n_kept;
            if ((rc = view_at(m, now + MC_END_Q, &v)) || (rc = fill_mode(m, u))) FAIL(rc);
            if (u->stop_off_floor && !foot_on_floor(m, u->stop_off_floor))
                return finish(u, q, qd, now + MC_END_Q, now + MC_END_QD, MR_STOPPED, t);
            {
                double q1[MC_N], qd1[MC_N];
                memcpy(q1, now + MC_END_Q, sizeof q1);
                memcpy(qd1, now + MC_END_QD, sizeof qd1);
                if ((rc = fresh(m, v, q1, qd1, t, now))) FAIL(rc);
            }
            continue;
        }
        /* a located event at t, its end in now */
        {
            int hits[8], n_hits = violations(m, now + MC_END_GAPS, hits), new_[8], rolled_done = 0, impacted;
            double q1[MC_N], qd1[MC_N], loss;
            MC_Terms rolled;
            MC_Impact result;
            if (n_hits == 0) continue; /* a release: handled at the start of the next step */
            memcpy(q1, now + MC_END_Q, sizeof q1);
            memcpy(qd1, now + MC_END_QD, sizeof qd1);
            for (i = 0; i < n_hits; i++) {
                int c = hits[i], k = -1;
                if (c == MC_HEEL_1) k = 0;
                if (c == MC_TOE_1) k = 1;
                if (c == MC_HEEL_2) k = 2;
                if (c == MC_TOE_2) k = 3;
                if (k >= 0) {
                    if (!rolled_done) {
                        static const double zero_u[3] = {0};
                        if ((rc = mc_terms(q1, qd1, zero_u, m->anchors, &rolled))) FAIL(rc);
                        rolled_done = 1;
                    }
                    new_[i] = c;
                    m->anchors[k] = rolled.rolled[k];
                } else if (c == MC_KNEE_STOP_1 || c == MC_KNEE_STOP_2) { /* full extension: the knee latches */
                    new_[i] = c == MC_KNEE_STOP_1 ? MC_KNEE_LATCH_1 : MC_KNEE_LATCH_2;
                } else {
                    new_[i] = c;
                }
            }
            if (u->landing && landing(m, u, q1, new_, n_hits)) {
                EVENT(e, MR_EVENT_PENDING, t, 0.0);
                for (i = 0; i < n_hits; i++) NAME(e, new_[i]);
                return finish(u, q, qd, q1, qd1, MR_PENDING, t);
            }
            rc = mc_make_contacts(q1, qd1, m->active, m->n_active, new_, n_hits, m->anchors, &result, &impacted, &loss);
            if (rc) FAIL(rc);
            log_event(m, impacted ? MR_EVENT_IMPACT : MR_EVENT_CONTACT, t);
            m->dissipated += loss;
            EVENT(e, impacted ? MR_EVENT_IMPACT : MR_EVENT_CONTACT, t, loss);
            for (i = 0; i < n_hits; i++) NAME(e, new_[i]);
            for (i = 0; i < result.n_released; i++) NAME(e, -1 - result.released[i]);
            memcpy(m->active, result.active, (size_t)result.n_active * sizeof(int));
            m->n_active = result.n_active;
            memcpy(qd1, result.qd, sizeof qd1);
            if ((rc = view_at(m, q1, &v)) || (rc = fill_mode(m, u))) FAIL(rc);
            /* the start of zero length projects onto the new contacts */
            if ((rc = fresh(m, v, q1, qd1, t, now))) FAIL(rc);
            if (u->stop_off_floor && !foot_on_floor(m, u->stop_off_floor))
                return finish(u, q, qd, now + MC_END_Q, now + MC_END_QD, MR_STOPPED, t);
        }
    }
}

/* a heel strike as RealisticWalker.walk_step makes it: SevenLinkMechanics.make_contacts of the
 * constraints new_ at (q, qd), then the projection onto the contacts it leaves; q, qd, the
 * active set and the event are overwritten */
int mr_strike(MR_Mechanics *m, double *q, double *qd, const int *new_, int n_new, MR_Event *event) {
    MC_Impact result;
    int impacted, rc, i;
    double loss;
    rc = mc_make_contacts(q, qd, m->active, m->n_active, new_, n_new, m->anchors, &result, &impacted, &loss);
    if (rc) return rc;
    memcpy(m->active, result.active, (size_t)result.n_active * sizeof(int));
    m->n_active = result.n_active;
    memcpy(qd, result.qd, MC_N * sizeof(double));
    event->time = 0.0;
    event->loss = loss;
    event->kind = impacted ? MR_EVENT_IMPACT : MR_EVENT_CONTACT;
    event->n_names = 0;
    for (i = 0; i < n_new; i++) event->names[event->n_names++] = new_[i];
    for (i = 0; i < result.n_released; i++) event->names[event->n_names++] = -1 - result.released[i];
    return mc_project(m->anchors, m->active, m->n_active, q, qd, 5);
}

/* the sizes of the structures a caller lays out again (symbolic.seven_link's ctypes mirrors) */
void mr_sizes(long *out) {
    out[0] = (long)sizeof(MR_Mechanics);
    out[1] = (long)sizeof(MR_Until);
    out[2] = (long)sizeof(MR_Event);
    out[3] = (long)sizeof(MC_View);
}

/* co_simulate's call: Meta's coupling law (m->law), torques evaluated at every stage */
int mr_simulate(MR_Mechanics *m, double *q, double *qd, double t, double duration, double dt) {
    MR_Until u;
    memset(&u, 0, sizeof u);
    u.law = m->law;
    u.n_law = N_LAW;
    u.dt = dt;
    return mr_simulate_until(m, q, qd, t, duration, &u);
}

/* ------------------------------------------------------------------ co_simulate's part */

int mr_foot_on_floor(const MR_Mechanics *m, int side) { return foot_on_floor(m, side); }

int mr_heel(const MR_Mechanics *m, int side) { return find(m, side == 1 ? MC_HEEL_1 : MC_HEEL_2) >= 0; }
int mr_latched(const MR_Mechanics *m, int side) { return find(m, side == 1 ? MC_KNEE_LATCH_1 : MC_KNEE_LATCH_2) >= 0; }

int mr_release_knee(MR_Mechanics *m, int side, const double *q) {
    int latch = find(m, side == 1 ? MC_KNEE_LATCH_1 : MC_KNEE_LATCH_2);
    m->swing_side = side;
    m->level_set = 0;
    m->swings++;
    if (latch < 0) return MC_OK;
    /* co_simulate swaps the latch for the stop in place: the set keeps its order */
    m->active[latch] = side == 1 ? MC_KNEE_STOP_1 : MC_KNEE_STOP_2;
    return view_at(m, q, NULL);
}

int mr_landing_floor(MR_Mechanics *m, const double *q, const double *qd) {
    static const double zero_u[3] = {0};
    int side = m->swing_side, own = side == 1 ? 4 : 5, other = side == 1 ? 5 : 4, rc;
    int heel = side == 1 ? MC_HEEL_1 : MC_HEEL_2, toe = side == 1 ? MC_TOE_1 : MC_TOE_2;
    double landing, lowest, height;
    MC_Terms t;
    if (side == 0 || m->level_set || find(m, heel) >= 0 || find(m, toe) >= 0) return MC_OK;
    height = m->swings - 1 < m->n_floor_heights ? m->floor_heights[m->swings - 1] : 0.0;
    landing = m->anchors[other] - height;
    if ((rc = mc_terms(q, qd, zero_u, m->anchors, &t))) return rc;
    lowest = t.phi[mc_normal_row(heel)];
    if (t.phi[mc_normal_row(toe)] < lowest) lowest = t.phi[mc_normal_row(toe)];
    lowest += m->anchors[own];
    if (lowest > (landing > m->anchors[own] ? landing : m->anchors[own])) {
        m->anchors[own] = landing;
        m->level_set = 1;
    }
    return MC_OK;
}
