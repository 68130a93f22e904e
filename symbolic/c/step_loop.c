/* The seven-link walker's time-stepping loop, in C beside the CasADi-generated step.
 *
 * seven_link_run advances a compiled step's flat end vector `now` by steps of dt until
 * the next thing the Python side must decide: the end time, a negative quick release
 * margin (the exact release test is Python's), a located event value (a gap closing or
 * the quick release test failing within the step), or a located witness.  Every branch
 * and every floating-point operation follows SevenLinkMechanics._run_python and
 * symbolic.roots.event_root, so that both give the same numbers: the C loop removes
 * Python's per-step cost, not a digit of the result.
 */
#include <math.h>
#include <string.h>

#include "mechanics_core.h" /* the end's layout (MC_END_*), MC_MAX_RATE */

typedef long long int casadi_int;

int seven_link_step(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int seven_link_step_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

/* a compiled step and its work sizes: the generic one, or one specialized to an active set */
typedef int (*step_function)(const double **arg, double **res, casadi_int *iw, double *w, int mem);
typedef int (*work_function)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

enum { RUN_END = 0, RUN_RELEASE = 1, RUN_EVENT = 2, RUN_WITNESS = 3, RUN_DIVERGED = 4, RUN_ERROR = 5 };

#define N_START 29
#define N_PARTS (1 + MC_MAX_FLOOR + MC_ROWS) /* an event's parts: the gap, the release tests, the floor rows */
#define N_STATE 27 /* q, qd, qdd: the part of an end that starts the next step */
#define MAX_OUT 256
#define MAX_WORK 2048 /* the step needs 451 doubles of work; checked at every call */

typedef struct {
    step_function step;
    const double *mode;
    const double *witness; /* packed Witness, or NULL */
    const double *floor;   /* the mode's floor-contact rows and release tests in use, or NULL */
    double release_tolerance;
    int n_out;
    casadi_int iw[64];
    double w[MAX_WORK];
    double start[N_START];
} Context;

/* one compiled step of length h from the end `from` at time t into `end` */
static int advance(Context *c, const double *from, double h, double t, double *end) {
    const double *arg[8];
    double *res[8];
    double total = 0.0;
    int i;
    memcpy(c->start, from, N_STATE * sizeof(double));
    c->start[27] = h;
    c->start[28] = t;
    arg[0] = c->start;
    arg[1] = c->mode;
    res[0] = end;
    if (c->step(arg, res, c->iw, c->w, 0) != 0) return RUN_ERROR;
    for (i = 0; i < N_STATE; i++) total += end[i];
    if (!isfinite(total)) return RUN_DIVERGED;
    for (i = MC_END_QD; i < MC_END_QD + MC_N; i++) /* rates no walker reaches: a blow-up (a stiff servo) */
        if (fabs(end[i]) > MC_MAX_RATE) return RUN_DIVERGED;
    return 0;
}

static double event_value(const Context *c, const double *out, int with_release) {
    double gap = out[c->n_out - 2], margin = out[c->n_out - 1] + c->release_tolerance;
    if (!with_release) return gap;
    return margin < gap ? margin : gap; /* Python's min(gap, margin) */
}

/* An event's parts (SevenLinkMechanics._run_python's the same): the closing gap, then per
 * release test in use its rate's margin, per floor contact its force's, each as the event value
 * counts it; the event value is the smallest. Where one part, or two or three, turn negative
 * within a step the event is located on each in turn: the smallest has a kink where another
 * part comes within the tolerance of it, which leaves an interpolating search a bisection (35 trials
 * where a part alone takes about 6, twice a step at the nominal gait). */
static int part_in_use(const Context *c, int k) {
    if (k == 0) return 1;
    if (k <= MC_MAX_FLOOR) return c->floor[MC_ROWS + k - 1] != 0.0;
    return c->floor[k - 1 - MC_MAX_FLOOR] != 0.0;
}

static double part_value(const Context *c, const double *out, int k) {
    if (k == 0) return out[c->n_out - 2];
    if (k <= MC_MAX_FLOOR) return (c->release_tolerance - out[MC_END_RATES + k - 1]) + c->release_tolerance;
    return (out[MC_END_FORCES + k - 1 - MC_MAX_FLOOR] + c->release_tolerance) + c->release_tolerance;
}

#define MAX_NEGATIVE 3 /* parts located one by one; past them the event value is located */

/* the parts in use negative at `end` (their number, or 0 where there are more than
 * MAX_NEGATIVE or no release test) */
static int negative_parts(const Context *c, const double *end, int with_release, int *parts) {
    int k, n = 0;
    if (!with_release || c->floor == NULL) return 0;
    for (k = 0; k < N_PARTS; k++)
        if (part_in_use(c, k) && part_value(c, end, k) < 0) {
            if (n == MAX_NEGATIVE) return 0;
            parts[n++] = k;
        }
    return n;
}

/* whether every part in use but `part` is positive at `end` */
static int others_positive(const Context *c, const double *end, int part) {
    int k;
    for (k = 0; k < N_PARTS; k++)
        if (k != part && part_in_use(c, k) && !(part_value(c, end, k) > 0)) return 0;
    return 1;
}

/* min over groups of max over rows of (sum of weight * out[index], then the constants) */
static double witness_value(const double *packed, const double *out) {
    int k = 0, n_groups = (int)packed[k++], g, r, j;
    double best = INFINITY;
    for (g = 0; g < n_groups; g++) {
        int n_rows = (int)packed[k++];
        double group = -INFINITY;
        for (r = 0; r < n_rows; r++) {
            int n_terms = (int)packed[k++], n_constants;
            double acc = 0.0;
            for (j = 0; j < n_terms; j++, k += 2) acc += packed[k + 1] * out[(int)packed[k]];
            n_constants = (int)packed[k++];
            for (j = 0; j < n_constants; j++) acc += packed[k++];
            if (acc > group) group = acc;
        }
        if (group < best) best = group;
    }
    return best;
}

/* what a located value is: the event value, the witness, or part kind - 2 of the event */
enum { ON_EVENT = 0, ON_WITNESS = 1, ON_PART = 2 };

static double value_of(const Context *c, int kind, int with_release, const double *out) {
    if (kind == ON_WITNESS) return witness_value(c->witness, out);
    if (kind >= ON_PART) return part_value(c, out, kind - ON_PART);
    return event_value(c, out, with_release);
}

static int evaluate(Context *c, int kind, int with_release, const double *from, double s, double t, double *end,
                    double *value) {
    int rc = advance(c, from, s, t, end);
    if (rc) return rc;
    *value = value_of(c, kind, with_release, end);
    return 0;
}

/* symbolic.roots._parabola_root: the root in (lo, hi) of the parabola through the three
 * points, in *s; 0 where rounding lost it (the caller then takes the secant) */
static int parabola_root(double lo, double f_lo, double hi, double f_hi, double x3, double f3, double *s) {
    double width = hi - lo, d1, d2, a, b, c, disc, q, u1, u2, best = -1.0;
    d1 = (f_hi - f_lo) / width;
    d2 = ((f3 - f_lo) / (x3 - lo) - d1) / (x3 - hi);
    a = d2;
    b = d1 - d2 * width;
    c = f_lo;
    if (!(isfinite(a) && isfinite(b))) return 0;
    if (a == 0.0) {
        double u = b != 0.0 ? -c / b : -1.0;
        if (!(0.0 < u && u < width)) return 0;
        *s = lo + u;
        return 1;
    }
    disc = b * b - 4.0 * a * c;
    if (!(disc >= 0.0)) return 0;
    q = -0.5 * (b + copysign(sqrt(disc), b));
    u1 = q / a;
    u2 = q != 0.0 ? c / q : -1.0;
    if (0.0 < u1 && u1 < width && (best < 0.0 || u1 < best)) best = u1;
    if (0.0 < u2 && u2 < width && (best < 0.0 || u2 < best)) best = u2;
    if (!(best > 0.0)) return 0;
    *s = lo + best;
    return 1;
}

#define EVENT_PUSH 0.05 /* symbolic.roots.EVENT_PUSH */

/* symbolic.roots.event_root on [0, h], as _locate calls it: the secant pushed towards the
 * midpoint first, then the parabola through the bracket and the point it last gave up (a
 * quarter of the tolerance past its root, away from the nearer end), each trial projected as
 * ITP projects it.
 * *end holds the step's end at h on entry and at the located time on return (the buffers
 * are swapped, not copied: a step at the same length gives the same end bit for bit). */
static int locate(Context *c, int kind, int with_release, const double *from, double t, double h, double tolerance,
                  double f_lo, double f_hi, double **end, double **trial, double *located) {
    double lo = 0.0, hi = h, epsilon, k1, x3 = 0.0, f3 = 0.0, *swap;
    int n_max, j = 0, third = 0;
    if (!(f_lo > 0)) {
        *located = 0.0;
        return advance(c, from, 0.0, t, *end);
    }
    if (!(hi - lo > tolerance)) {
        *located = hi;
        return 0;
    }
    epsilon = 0.5 * tolerance;
    n_max = (int)ceil(log2((hi - lo) / tolerance)) + 3;
    k1 = EVENT_PUSH / (hi - lo);
    while (hi - lo > tolerance) {
        double middle = 0.5 * (lo + hi), width = hi - lo;
        double radius = epsilon * ldexp(1.0, n_max - j) - 0.5 * width;
        double s, f_s;
        int rc;
        if (third && parabola_root(lo, f_lo, hi, f_hi, x3, f3, &s)) {
            s += s - lo < hi - s ? 0.5 * epsilon : -0.5 * epsilon; /* a side the search decides */
        } else {
            double towards, delta;
            if (isfinite(f_hi) && f_hi != f_lo)
                s = (hi * f_lo - lo * f_hi) / (f_lo - f_hi);
            else
                s = middle;
            towards = copysign(1.0, middle - s);
            delta = k1 * width * width;
            s = delta <= fabs(middle - s) ? s + towards * delta : middle;
        }
        if (fabs(s - middle) > radius) s = middle - copysign(1.0, middle - s) * radius;
        /* min(max(s, lo + epsilon), hi - epsilon) as Python evaluates it */
        if (lo + epsilon > s) s = lo + epsilon;
        if (hi - epsilon < s) s = hi - epsilon;
        rc = evaluate(c, kind, with_release, from, s, t, *trial, &f_s);
        if (rc) return rc;
        j += 1;
        third = 1;
        if (f_s <= 0) {
            x3 = hi;
            f3 = f_hi;
            hi = s;
            f_hi = f_s;
            swap = *end;
            *end = *trial;
            *trial = swap;
        } else {
            x3 = lo;
            f3 = f_lo;
            lo = s;
            f_lo = f_s;
        }
    }
    *located = hi;
    return 0;
}

/* seven_link_run on the step `step` (the generic step's inputs and end, its work sizes from
 * `work`): mechanics_run.c calls the step specialized to the active set where it is loaded */
int seven_link_run_with(step_function step, work_function work, double *now, const double *mode, double *clock,
                        const double *settings, const double *witness) {
    Context context; /* on the stack (about 17 kB): re-entrant, no thread-local storage */
    Context *c = &context;
    double buffers[3][MAX_OUT];
    double *cur = buffers[0], *out = buffers[1], *trial = buffers[2], *swap;
    double t = clock[0], end_time = settings[0], dt = settings[1], tolerance = settings[2];
    int skip = settings[4] != 0.0, rc;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    c->n_out = (int)settings[5];
    work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (c->n_out > MAX_OUT || sz_w > MAX_WORK || sz_iw > 64 || sz_arg > 8 || sz_res > 8) return RUN_ERROR;
    c->step = step;
    c->mode = mode;
    c->witness = witness;
    c->release_tolerance = settings[3];
    c->floor = settings[6] > 0 ? mode + (int)settings[6] : NULL;
    memcpy(cur, now, c->n_out * sizeof(double));
    for (;;) {
        int with_release;
        double h, value;
        if (!(t < end_time - 1e-12)) {
            rc = RUN_END;
            break;
        }
        with_release = cur[c->n_out - 1] >= 0;
        if (!with_release && !skip) {
            rc = RUN_RELEASE;
            break;
        }
        skip = 0;
        h = end_time - t < dt ? end_time - t : dt; /* Python's min(dt, end_time - t) */
        rc = evaluate(c, ON_EVENT, with_release, cur, h, t, out, &value);
        if (rc) break;
        if (value < 0) {
            int parts[MAX_NEGATIVE], n = 0, i, last = -1;
            double located = h;
            if (event_value(c, cur, with_release) > 0) n = negative_parts(c, out, with_release, parts);
            /* each negative part located in turn, on the span before the ones located so far */
            for (i = 0; i < n && !rc; i++)
                if (!(part_value(c, out, parts[i]) > 0)) {
                    last = parts[i];
                    rc = locate(c, ON_PART + last, with_release, cur, t, located, tolerance, part_value(c, cur, last),
                                part_value(c, out, last), &out, &trial, &located);
                }
            if (rc) break;
            if (n == 0 || last < 0 || !others_positive(c, out, last)) { /* the smallest, the event value */
                if (n && (rc = evaluate(c, ON_EVENT, with_release, cur, h, t, out, &value))) break;
                rc = locate(c, ON_EVENT, with_release, cur, t, h, tolerance, event_value(c, cur, with_release), value,
                            &out, &trial, &located);
                if (rc) break;
            }
            cur = out;
            t = t + located;
            rc = RUN_EVENT;
            break;
        }
        if (witness != NULL && witness_value(witness, out) <= 0) {
            rc = locate(c, ON_WITNESS, with_release, cur, t, h, tolerance, witness_value(witness, cur),
                        witness_value(witness, out),
                        &out, &trial, &h);
            if (rc) break;
            cur = out;
            t = t + h;
            rc = RUN_WITNESS;
            break;
        }
        swap = cur;
        cur = out;
        out = swap;
        t = t + h;
    }
    memcpy(now, cur, c->n_out * sizeof(double));
    clock[0] = t;
    return rc;
}

/* now: the end vector to start from, overwritten with the end reached; clock[0]: its time,
 * overwritten likewise; settings: end time, dt, event tolerance, release tolerance, whether
 * the first step skips the quick release test (the exact one has just kept every contact),
 * the length of an end vector, where the mode holds its floor-contact rows (followed by its
 * release tests in use; 0 locates every event on the event value: friction's margins are not
 * parts); witness: a packed Witness or NULL. */
int seven_link_run(double *now, const double *mode, double *clock, const double *settings, const double *witness) {
    return seven_link_run_with(seven_link_step, seven_link_step_work, now, mode, clock, settings, witness);
}
