/* The seven-link mechanics' decisions in C: the twins of the Python that runs between the
 * compiled steps (symbolic/seven_link.py, symbolic/contacts.py), so that an FMU can walk
 * without Python.
 *
 * Every function mirrors its Python twin branch for branch and in the same order (an active
 * set is an ordered list, and the order decides which rows a mask keeps, which contact the
 * impact iteration releases first, the order of a released set): the decisions are the
 * same, and the numbers agree to rounding, not bit for bit, since numpy's LAPACK (LU
 * solves, a symmetric eigensolver for the pseudo-inverse, an SVD for the rank) is not here:
 * Cholesky solves, Jacobi rotations and a one-sided Jacobi SVD stand in.  On the calls
 * recorded from real walks the decisions are Python's (tests/fmu/test_mechanics_fmu.py).
 *
 * An active set is a list of constraint ids (MC_HIP ... MC_FLEXION_2); a knee's
 * hyperextension stop and its latch are distinct constraints on the same row and name.
 */
#include <math.h>
#include <string.h>

#include "mechanics_core.h"

typedef long long int casadi_int;

int seven_link_terms(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int seven_link_terms_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

typedef struct {
    int n_rows;
    int rows[2];
    int normal; /* the normal row of a unilateral constraint, -1 for a bilateral one */
    int name;   /* the stop and the latch of a knee share their name */
} Constraint;

static const Constraint C[MC_N_CONSTRAINTS] = {
    {1, {0, 0}, -1, 0},   /* hip */
    {1, {1, 0}, 1, 1},    /* knee_1 (the hyperextension stop) */
    {1, {2, 0}, 2, 2},    /* knee_2 */
    {1, {1, 0}, -1, 1},   /* knee_1 (latched) */
    {1, {2, 0}, -1, 2},   /* knee_2 */
    {2, {3, 4}, 4, 3},    /* heel_1 */
    {2, {5, 6}, 6, 4},    /* toe_1 */
    {2, {7, 8}, 8, 5},    /* heel_2 */
    {2, {9, 10}, 10, 6},  /* toe_2 */
    {1, {11, 0}, 11, 7},  /* flexion_1 */
    {1, {12, 0}, 12, 8},  /* flexion_2 */
};

/* IMPACT_ORDER's rank of a constraint (toe_1, toe_2, heel_1, heel_2; any other last) */
static int impact_rank(int id) {
    switch (id) {
        case MC_TOE_1: return 0;
        case MC_TOE_2: return 1;
        case MC_HEEL_1: return 2;
        case MC_HEEL_2: return 3;
        default: return 4;
    }
}

int mc_unilateral(int id) { return C[id].normal >= 0; }
int mc_normal_row(int id) { return C[id].normal; }

static int contains(const int *set, int n, int id) {
    int i;
    for (i = 0; i < n; i++)
        if (set[i] == id) return 1;
    return 0;
}

/* Python's `c in list` for these frozen dataclasses is equality of (name, rows, normal row):
 * distinct ids are distinct constraints */
static int rows_of(const int *set, int n, int *rows) {
    int i, j, k = 0;
    for (i = 0; i < n; i++)
        for (j = 0; j < C[set[i]].n_rows; j++) rows[k++] = C[set[i]].rows[j];
    return k;
}

/* ------------------------------------------------------------------ the model's terms */

int mc_terms(const double *q, const double *qd, const double *u, const double *anchors, MC_Terms *out) {
    static __thread casadi_int iw[64];
    static __thread double w[MC_TERMS_WORK];
    /* the generated function may use the slots past its inputs and outputs as scratch */
    const double *arg[32] = {0};
    double *res[32] = {0};
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    seven_link_terms_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 32 || sz_res > 32 || sz_iw > 64 || sz_w > MC_TERMS_WORK) return MC_ERROR;
    arg[0] = q;
    arg[1] = qd;
    arg[2] = u;
    arg[3] = anchors;
    res[0] = out->M;     /* column-major; M is symmetric */
    res[1] = out->f;
    res[2] = out->J;     /* column-major, 13 x 9 */
    res[3] = out->Jdqd;
    res[4] = out->phi;
    res[5] = &out->energy;
    res[6] = out->rolled;
    return seven_link_terms(arg, res, iw, w, 0) ? MC_ERROR : MC_OK;
}

#define J_AT(t, r, j) ((t)->J[(r) + MC_ROWS * (j)])

/* ------------------------------------------------------------------ linear algebra */

/* the Cholesky factor of the symmetric positive definite M (lower, row-major in L) */
static int cholesky(const double *M, double *L) {
    int i, j, k;
    for (i = 0; i < MC_N; i++)
        for (j = 0; j <= i; j++) {
            double s = M[i + MC_N * j];
            for (k = 0; k < j; k++) s -= L[i * MC_N + k] * L[j * MC_N + k];
            if (i == j) {
                if (!(s > 0)) return MC_SINGULAR;
                L[i * MC_N + i] = sqrt(s);
            } else {
                L[i * MC_N + j] = s / L[j * MC_N + j];
            }
        }
    return MC_OK;
}

static void cholesky_solve(const double *L, const double *b, double *x) {
    int i, k;
    double y[MC_N];
    for (i = 0; i < MC_N; i++) {
        double s = b[i];
        for (k = 0; k < i; k++) s -= L[i * MC_N + k] * y[k];
        y[i] = s / L[i * MC_N + i];
    }
    for (i = MC_N - 1; i >= 0; i--) {
        double s = y[i];
        for (k = i + 1; k < MC_N; k++) s -= L[k * MC_N + i] * x[k];
        x[i] = s / L[i * MC_N + i];
    }
}

/* eigenvalues and vectors of the symmetric n x n matrix A (row-major, destroyed) by cyclic
 * Jacobi rotations: V's columns (row-major V[i * n + k]) are the vectors */
static void jacobi_eigen(int n, double *A, double *values, double *V) {
    int i, j, k, sweep;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) V[i * n + j] = i == j ? 1.0 : 0.0;
    for (sweep = 0; sweep < 100; sweep++) {
        double off = 0.0, total = 0.0;
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                total += A[i * n + j] * A[i * n + j];
                if (i != j) off += A[i * n + j] * A[i * n + j];
            }
        if (off <= 1e-32 * total || off == 0.0) break;
        for (i = 0; i < n - 1; i++)
            for (j = i + 1; j < n; j++) {
                double a_ij = A[i * n + j], theta, t, c, s;
                if (a_ij == 0.0) continue;
                theta = (A[j * n + j] - A[i * n + i]) / (2.0 * a_ij);
                t = copysign(1.0, theta) / (fabs(theta) + sqrt(theta * theta + 1.0));
                c = 1.0 / sqrt(t * t + 1.0);
                s = t * c;
                for (k = 0; k < n; k++) { /* A <- A G */
                    double x = A[k * n + i], y = A[k * n + j];
                    A[k * n + i] = c * x - s * y;
                    A[k * n + j] = s * x + c * y;
                }
                for (k = 0; k < n; k++) { /* A <- G^T A */
                    double x = A[i * n + k], y = A[j * n + k];
                    A[i * n + k] = c * x - s * y;
                    A[j * n + k] = s * x + c * y;
                }
                for (k = 0; k < n; k++) {
                    double x = V[k * n + i], y = V[k * n + j];
                    V[k * n + i] = c * x - s * y;
                    V[k * n + j] = s * x + c * y;
                }
            }
    }
    for (i = 0; i < n; i++) values[i] = A[i * n + i];
}

/* np.linalg.pinv(S, rcond, hermitian=True) @ b: eigenvalues of magnitude up to rcond times
 * the largest are cut */
static void pinv_solve(int n, const double *S, const double *b, double rcond, double *x) {
    double A[MC_ROWS * MC_ROWS], V[MC_ROWS * MC_ROWS], values[MC_ROWS], largest = 0.0;
    int i, k;
    memcpy(A, S, (size_t)(n * n) * sizeof(double));
    jacobi_eigen(n, A, values, V);
    for (i = 0; i < n; i++)
        if (fabs(values[i]) > largest) largest = fabs(values[i]);
    for (i = 0; i < n; i++) x[i] = 0.0;
    for (k = 0; k < n; k++) {
        double proj = 0.0;
        if (!(fabs(values[k]) > rcond * largest)) continue;
        for (i = 0; i < n; i++) proj += V[i * n + k] * b[i];
        proj /= values[k];
        for (i = 0; i < n; i++) x[i] += V[i * n + k] * proj;
    }
}

/* contacts._solve_kkt: M x = top + Ja^T force with Ja x = bottom, minimum-norm forces */
static int solve_kkt(const MC_Terms *t, const int *rows, int m, const double *top, const double *bottom, double *x,
                     double *force) {
    double L[MC_N * MC_N], Minv_top[MC_N], Minv_JT[MC_ROWS][MC_N], col[MC_N];
    double schur[MC_ROWS * MC_ROWS], rhs[MC_ROWS];
    int i, j, k;
    if (cholesky(t->M, L)) return MC_SINGULAR;
    cholesky_solve(L, top, Minv_top);
    for (i = 0; i < m; i++) {
        for (j = 0; j < MC_N; j++) col[j] = J_AT(t, rows[i], j);
        cholesky_solve(L, col, Minv_JT[i]);
    }
    for (i = 0; i < m; i++) {
        double s = bottom[i];
        for (j = 0; j < m; j++) {
            double d = 0.0;
            for (k = 0; k < MC_N; k++) d += J_AT(t, rows[i], k) * Minv_JT[j][k];
            schur[i * m + j] = d;
        }
        for (k = 0; k < MC_N; k++) s -= J_AT(t, rows[i], k) * Minv_top[k];
        rhs[i] = s;
    }
    /* symmetrize: the rounding of the two triangles differs, the eigensolver reads one matrix */
    for (i = 0; i < m; i++)
        for (j = 0; j < i; j++) schur[i * m + j] = schur[j * m + i] = 0.5 * (schur[i * m + j] + schur[j * m + i]);
    pinv_solve(m, schur, rhs, 1e-10, force);
    for (k = 0; k < MC_N; k++) {
        double s = Minv_top[k];
        for (i = 0; i < m; i++) s += Minv_JT[i][k] * force[i];
        x[k] = s;
    }
    for (k = 0; k < MC_N; k++)
        if (!isfinite(x[k])) return MC_SINGULAR;
    return MC_OK;
}

/* contacts.accelerations */
static int accelerations(const MC_Terms *t, const int *set, int n, double *qdd, double *force) {
    int rows[MC_ROWS], m = rows_of(set, n, rows), i;
    double bottom[MC_ROWS];
    if (m == 0) {
        double L[MC_N * MC_N];
        if (cholesky(t->M, L)) return MC_SINGULAR;
        cholesky_solve(L, t->f, qdd);
        return MC_OK;
    }
    for (i = 0; i < m; i++) bottom[i] = -t->Jdqd[rows[i]];
    return solve_kkt(t, rows, m, t->f, bottom, qdd, force);
}

/* the singular values of the k x 9 rows A (row-major, destroyed) by one-sided Jacobi, for
 * np.linalg.matrix_rank: the rows end orthogonal, their norms the singular values */
static int rank_of(int k, double *A, double tolerance) {
    int i, j, c, sweep, rank = 0;
    for (sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (i = 0; i < k - 1; i++)
            for (j = i + 1; j < k; j++) {
                double a = 0.0, b = 0.0, g = 0.0, zeta, t, cs, sn;
                for (c = 0; c < MC_N; c++) {
                    a += A[i * MC_N + c] * A[i * MC_N + c];
                    b += A[j * MC_N + c] * A[j * MC_N + c];
                    g += A[i * MC_N + c] * A[j * MC_N + c];
                }
                if (g == 0.0 || fabs(g) <= 1e-15 * sqrt(a * b)) continue;
                rotated = 1;
                zeta = (b - a) / (2.0 * g);
                t = copysign(1.0, zeta) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                cs = 1.0 / sqrt(1.0 + t * t);
                sn = cs * t;
                for (c = 0; c < MC_N; c++) {
                    double x = A[i * MC_N + c], y = A[j * MC_N + c];
                    A[i * MC_N + c] = cs * x - sn * y;
                    A[j * MC_N + c] = sn * x + cs * y;
                }
            }
        if (!rotated) break;
    }
    for (i = 0; i < k; i++) {
        double s = 0.0;
        for (c = 0; c < MC_N; c++) s += A[i * MC_N + c] * A[i * MC_N + c];
        if (sqrt(s) > tolerance) rank++;
    }
    return rank;
}

/* ------------------------------------------------------------------ the mode view */

/* masks' independent(): the rows of `set` in order, each kept if it raises the rank at q */
static void independent(const MC_Terms *t, const int *set, int n, double *mask) {
    int rows[MC_ROWS], m = rows_of(set, n, rows), kept[MC_ROWS], n_kept = 0, i, j, c;
    double A[MC_ROWS * MC_N];
    for (i = 0; i < MC_ROWS; i++) mask[i] = 0.0;
    for (i = 0; i < m; i++) {
        for (j = 0; j < n_kept; j++)
            for (c = 0; c < MC_N; c++) A[j * MC_N + c] = J_AT(t, kept[j], c);
        for (c = 0; c < MC_N; c++) A[n_kept * MC_N + c] = J_AT(t, rows[i], c);
        if (rank_of(n_kept + 1, A, 1e-8) > n_kept) kept[n_kept++] = rows[i];
    }
    for (j = 0; j < n_kept; j++) mask[kept[j]] = 1.0;
}

int mc_masks(const MC_Terms *t, const int *active, int n, MC_View *v) {
    static const int closing_candidates[8] = {MC_HEEL_1, MC_TOE_1, MC_KNEE_STOP_1, MC_FLEXION_1,
                                              MC_HEEL_2, MC_TOE_2, MC_KNEE_STOP_2, MC_FLEXION_2};
    int floor[MC_MAX_FLOOR], n_floor = 0, i, j, r, others[MC_N_CONSTRAINTS];
    double *mask = v->packed, *release_masks = v->packed + MC_ROWS;
    double *release_rows = release_masks + MC_ROWS * MC_MAX_FLOOR;
    double *closing = release_rows + MC_ROWS * MC_MAX_FLOOR, *floor_mask = closing + MC_ROWS;
    double *used = floor_mask + MC_ROWS;
    for (i = 0; i < n; i++)
        if (mc_unilateral(active[i])) {
            if (n_floor == MC_MAX_FLOOR) return MC_TOO_MANY;
            floor[n_floor++] = active[i];
        }
    memset(v->packed, 0, sizeof v->packed);
    independent(t, active, n, mask);
    for (i = 0; i < MC_MAX_FLOOR; i++) memcpy(release_masks + MC_ROWS * i, mask, MC_ROWS * sizeof(double));
    for (i = 0; i < n_floor; i++) {
        int k = 0;
        for (j = 0; j < n; j++)
            if (active[j] != floor[i]) others[k++] = active[j];
        independent(t, others, k, release_masks + MC_ROWS * i);
        release_rows[MC_ROWS * i + C[floor[i]].normal] = 1.0;
    }
    for (i = 0; i < 8; i++) {
        int named = 0;
        for (j = 0; j < n; j++)
            if (C[active[j]].name == C[closing_candidates[i]].name) named = 1;
        if (!named) closing[C[closing_candidates[i]].normal] = 1.0;
    }
    for (i = 0; i < n_floor; i++) {
        floor_mask[C[floor[i]].normal] = 1.0;
        used[i] = 1.0;
    }
    v->n_floor = n_floor;
    for (i = 0; i < n_floor; i++) v->floor[i] = floor[i];
    v->exact[0] = 1;
    for (i = 0; i < n_floor; i++)
        if (mask[C[floor[i]].normal] != 1.0) v->exact[0] = 0;
    for (i = 0; i < n_floor; i++) {
        v->exact[1 + i] = 1;
        for (r = 0; r < n_floor; r++)
            if (r != i && release_masks[MC_ROWS * i + C[floor[r]].normal] != 1.0) v->exact[1 + i] = 0;
    }
    return MC_OK;
}

/* ------------------------------------------------------------------ release */

/* contacts._subsets: the k-th subset of n items, largest first, each size's combinations in
 * lexicographic order; returns its size, its members' indices in `pick`, or -1 past the end */
static int subset(int n, int index, int *pick) {
    int size, i;
    for (size = n; size >= 0; size--) {
        /* combinations of `size` out of n in itertools' order */
        int c[MC_N_CONSTRAINTS], count = 0;
        for (i = 0; i < size; i++) c[i] = i;
        for (;;) {
            if (count == index) {
                for (i = 0; i < size; i++) pick[i] = c[i];
                return size;
            }
            count++;
            /* the next combination */
            for (i = size - 1; i >= 0 && c[i] == i + n - size; i--)
                ;
            if (i < 0) break;
            c[i]++;
            for (i = i + 1; i < size; i++) c[i] = c[i - 1] + 1;
        }
        index -= count;
    }
    return -1;
}

/* what choose_release asks of a kept set: the normal force on each kept unilateral
 * constraint and the normal acceleration of any constraint's point */
typedef struct {
    const MC_Terms *terms; /* the model at the end's state, or NULL until first needed */
    const double *end;     /* a compiled step's flat end */
    const MC_View *view;
    const int *active;
    int n_active;
    MC_Terms solved;
    int have_terms;
    const double *anchors;
} ReleaseContext;

typedef struct {
    double qdd[MC_N];
    double force[MC_ROWS]; /* by the kept set's rows */
    const int *kept;
    int n_kept;
    int have_qdd;
    /* served from the end: the forces by candidate row, and the one release rate */
    const double *end_forces;
    int rate_of; /* the constraint whose rate is end_rate, or -1 */
    double end_rate;
} Answer;

static int need_terms(ReleaseContext *r) {
    if (!r->have_terms) {
        int rc = mc_terms(r->end + MC_END_Q, r->end + MC_END_QD, r->end + MC_END_U, r->anchors, &r->solved);
        if (rc) return rc;
        r->have_terms = 1;
    }
    return MC_OK;
}

static int kkt(ReleaseContext *r, Answer *a) {
    int rc = need_terms(r);
    if (rc) return rc;
    a->have_qdd = 1;
    return accelerations(&r->solved, a->kept, a->n_kept, a->qdd, a->force);
}

/* kkt_solver's normal force of a kept unilateral constraint */
static double normal_force(const Answer *a, int id) {
    int i, offset = 0;
    if (a->end_forces) return a->end_forces[C[id].normal];
    for (i = 0; i < a->n_kept; i++) {
        if (a->kept[i] == id) return a->force[offset + (C[id].n_rows == 2 ? 1 : 0)];
        offset += C[a->kept[i]].n_rows;
    }
    return NAN;
}

static int normal_rate(ReleaseContext *r, Answer *a, int id, double *rate) {
    int k, row = C[id].normal, rc;
    double s = 0.0;
    if (a->rate_of == id) {
        *rate = a->end_rate;
        return MC_OK;
    }
    if (!a->have_qdd && (rc = kkt(r, a))) return rc;
    for (k = 0; k < MC_N; k++) s += J_AT(&r->solved, row, k) * a->qdd[k];
    *rate = s + r->solved.Jdqd[row];
    return MC_OK;
}

/* _release_at's exact_or_kkt: the whole set and the sets without one floor contact from the
 * step's own forces and rates where the view allows, any other set solved */
static int answer(ReleaseContext *r, const int *kept, int n_kept, Answer *a) {
    int missing = -1, n_missing = 0, i, j;
    memset(a, 0, sizeof *a);
    a->kept = kept;
    a->n_kept = n_kept;
    a->rate_of = -1;
    for (i = 0; i < r->n_active; i++) {
        int present = 0;
        for (j = 0; j < n_kept; j++)
            if (C[kept[j]].name == C[r->active[i]].name) present = 1;
        if (!present) {
            /* names - {kept names}: a name counted once */
            int seen = 0;
            for (j = 0; j < i; j++)
                if (C[r->active[j]].name == C[r->active[i]].name) seen = 1;
            if (!seen) {
                missing = r->active[i];
                n_missing++;
            }
        }
    }
    if (n_missing == 0 && r->view->exact[0]) {
        a->end_forces = r->end + MC_END_FORCES;
        return MC_OK;
    }
    if (n_missing == 1 && n_kept == r->n_active - 1) {
        for (i = 0; i < r->view->n_floor; i++)
            if (C[r->view->floor[i]].name == C[missing].name) break;
        if (i < r->view->n_floor && r->view->exact[1 + i]) {
            a->end_forces = r->end + MC_END_RELEASE_FORCES + MC_ROWS * i;
            a->rate_of = r->view->floor[i];
            a->end_rate = r->end[MC_END_RATES + i];
            return MC_OK;
        }
    }
    return kkt(r, a);
}

static int admissible(ReleaseContext *r, Answer *a, const int *kept, int n_kept, const int *released, int n_released,
                      double tolerance, int *ok) {
    int i, rc;
    for (i = 0; i < n_kept; i++)
        if (mc_unilateral(kept[i]) && normal_force(a, kept[i]) < -tolerance) {
            *ok = 0;
            return MC_OK;
        }
    for (i = 0; i < n_released; i++) {
        double rate;
        if ((rc = normal_rate(r, a, released[i], &rate))) return rc;
        if (!(rate >= -tolerance)) {
            *ok = 0;
            return MC_OK;
        }
    }
    *ok = 1;
    return MC_OK;
}

int mc_release_at(const double *end, const int *active, int n, const double *anchors, const MC_View *view, int *kept,
                  int *n_kept) {
    ReleaseContext r;
    Answer a;
    int unilateral[MC_N_CONSTRAINTS], bilateral[MC_N_CONSTRAINTS], leaving[MC_N_CONSTRAINTS];
    int n_uni = 0, n_bi = 0, first[MC_N_CONSTRAINTS], n_first = 0, set[MC_N_CONSTRAINTS], i, j, k, rc, index;
    memset(&r, 0, sizeof r);
    r.end = end;
    r.view = view;
    r.active = active;
    r.n_active = n;
    r.anchors = anchors;
    for (i = 0; i < n; i++) {
        if (mc_unilateral(active[i]))
            unilateral[n_uni++] = active[i];
        else
            bilateral[n_bi++] = active[i];
    }
    for (i = 0; i < n_uni; i++) {
        double rate;
        k = 0;
        for (j = 0; j < n; j++)
            if (active[j] != unilateral[i]) set[k++] = active[j];
        if ((rc = answer(&r, set, k, &a))) return rc;
        if ((rc = normal_rate(&r, &a, unilateral[i], &rate))) return rc;
        leaving[i] = rate > MC_RELEASE_TOLERANCE;
    }
    for (i = 0; i < n_uni; i++)
        if (!leaving[i]) first[n_first++] = unilateral[i];
    for (index = -1;; index++) {
        int pick[MC_N_CONSTRAINTS], size, released[MC_N_CONSTRAINTS], n_released = 0, ok;
        k = 0;
        for (j = 0; j < n_bi; j++) set[k++] = bilateral[j];
        if (index < 0) {
            for (j = 0; j < n_first; j++) set[k++] = first[j];
        } else {
            size = subset(n_uni, index, pick);
            if (size < 0) break;
            for (j = 0; j < size; j++) set[k++] = unilateral[pick[j]];
        }
        for (j = 0; j < n_uni; j++)
            if (!contains(set, k, unilateral[j])) released[n_released++] = unilateral[j];
        if ((rc = answer(&r, set, k, &a))) return rc;
        if ((rc = admissible(&r, &a, set, k, released, n_released, MC_RELEASE_TOLERANCE, &ok))) return rc;
        if (ok) {
            memcpy(kept, set, (size_t)k * sizeof(int));
            *n_kept = k;
            return MC_OK;
        }
    }
    k = 0;
    for (j = 0; j < n_bi; j++) kept[k++] = bilateral[j];
    for (j = 0; j < n_first; j++) kept[k++] = first[j];
    *n_kept = k;
    return MC_OK;
}

/* ------------------------------------------------------------------ impacts */

typedef struct {
    double qd[MC_N];
    double impulse[MC_ROWS];
} ImpactSolve;

/* ------------------------------------------------------------------ numpy's own arithmetic */

/* numpy's BLAS and LAPACK (the same library numpy calls, handed over by mc_use_numpy_lapack):
 * with them an impact's velocities are contacts._solve_kkt's bit for bit, operation for
 * operation, as numpy dispatches each of its products and solves; without them (the FMU)
 * the Cholesky and Jacobi solves above, which agree to rounding */
typedef long long lp_int;
typedef void (*Gemm)(int, int, int, lp_int, lp_int, lp_int, double, const double *, lp_int, const double *, lp_int,
                     double, double *, lp_int);
typedef void (*Gemv)(int, int, lp_int, lp_int, double, const double *, lp_int, const double *, lp_int, double, double *,
                     lp_int);
typedef void (*Gesv)(lp_int *, lp_int *, double *, lp_int *, lp_int *, double *, lp_int *, lp_int *);
typedef void (*Syevd)(char *, char *, lp_int *, double *, lp_int *, double *, double *, lp_int *, lp_int *, lp_int *,
                      lp_int *, size_t, size_t);
typedef double (*Dot)(lp_int, const double *, lp_int, const double *, lp_int);
typedef void (*Gelsd)(lp_int *, lp_int *, lp_int *, double *, lp_int *, double *, lp_int *, double *, double *,
                      lp_int *, double *, lp_int *, lp_int *, lp_int *);
typedef void (*Gesdd)(char *, lp_int *, lp_int *, double *, lp_int *, double *, double *, lp_int *, double *, lp_int *,
                      double *, lp_int *, lp_int *, lp_int *, size_t);
static Gemm np_gemm;
static Gemv np_gemv;
static Gesv np_gesv;
static Syevd np_syevd;
static Dot np_dot;
static Gelsd np_gelsd;
static Gesdd np_gesdd; /* the friction decisions' pseudo-inverse (numpy's svd) */
enum { ROW_MAJOR = 101, COL_MAJOR = 102, NO_TRANS = 111, TRANS = 112 };

void mc_use_numpy_lapack(void *gemm, void *gemv, void *gesv, void *syevd, void *dot, void *gelsd) {
    np_gemm = (Gemm)gemm;
    np_gemv = (Gemv)gemv;
    np_gesv = (Gesv)gesv;
    np_syevd = (Syevd)syevd;
    np_dot = (Dot)dot;
    np_gelsd = (Gelsd)gelsd;
}

int mc_has_numpy_lapack(void) { return np_gemm && np_gemv && np_gesv && np_syevd && np_dot && np_gelsd; }

void mc_use_numpy_svd(void *gesdd) { np_gesdd = (Gesdd)gesdd; }

/* numpy's matmul of a C-ordered rows x cols matrix and a vector: cblas gemv, column-major, transposed */
static void np_matvec(const double *a, int rows, int cols, const double *x, double *y) {
    np_gemv(COL_MAJOR, TRANS, cols, rows, 1.0, a, cols, x, 1, 0.0, y, 1);
}

/* _umath_linalg.solve(A, B) for the C-ordered n x n A and n x nrhs B: gesv on the column-major
 * copies, X C-ordered */
static int np_solve(int n, const double *a, const double *b, int nrhs, double *x) {
    double fa[MC_N * MC_N], fb[MC_N * (MC_ROWS + 1)];
    lp_int order = n, k = nrhs, lda = n, ipiv[MC_N], info = 0;
    int i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) fa[j * n + i] = a[i * n + j];
    for (i = 0; i < n; i++)
        for (j = 0; j < nrhs; j++) fb[j * n + i] = b[i * nrhs + j];
    np_gesv(&order, &k, fa, &lda, ipiv, fb, &lda, &info);
    if (info != 0) return MC_SINGULAR;
    for (i = 0; i < n; i++)
        for (j = 0; j < nrhs; j++) x[i * nrhs + j] = fb[j * n + i];
    return MC_OK;
}

/* contacts._hermitian_pinv(a, rcond) for the C-ordered m x m a: the eigendecomposition of its
 * lower triangle, the magnitudes sorted descending (numpy's argsort, stable on these sizes),
 * and the product in the layouts numpy gives its operands */
static int np_pinv(int m, const double *a, double rcond, double *out) {
    double fa[MC_ROWS * MC_ROWS], w[MC_ROWS], u[MC_ROWS * MC_ROWS], s[MC_ROWS], sign[MC_ROWS];
    double left[MC_ROWS * MC_ROWS], right[MC_ROWS * MC_ROWS], largest = 0.0, query, work[2048];
    lp_int n = m, lwork = -1, liwork = -1, iquery, iwork[512], info = 0;
    /* the workspace query's answer depends on m alone: asked once per size (the same lwork numpy
     * asks for and passes, so the same numbers; each query is a LAPACK call of its own) */
    static __thread lp_int asked_lwork[MC_ROWS + 1], asked_liwork[MC_ROWS + 1];
    char jobz = 'V', uplo = 'L';
    int order[MC_ROWS], i, j, k;
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++) fa[j * m + i] = a[i * m + j];
    if (!asked_lwork[m]) {
        np_syevd(&jobz, &uplo, &n, fa, &n, w, &query, &lwork, &iquery, &liwork, &info, 1, 1);
        if (info != 0) return MC_SINGULAR;
        asked_lwork[m] = (lp_int)query;
        asked_liwork[m] = iquery;
    }
    lwork = asked_lwork[m];
    liwork = asked_liwork[m];
    if (lwork > 2048 || liwork > 512) return MC_ERROR;
    np_syevd(&jobz, &uplo, &n, fa, &n, w, work, &lwork, iwork, &liwork, &info, 1, 1);
    if (info != 0) return MC_SINGULAR;
    for (i = 0; i < m; i++)
        for (k = 0; k < m; k++) u[i * m + k] = fa[k * m + i];
    /* argsort ascending by magnitude (insertion: stable), then reversed */
    for (i = 0; i < m; i++) {
        int v = i;
        for (j = i - 1; j >= 0 && fabs(w[order[j]]) > fabs(w[v]); j--) order[j + 1] = order[j];
        order[j + 1] = v;
    }
    for (k = 0; k < m; k++) {
        int o = order[m - 1 - k];
        sign[k] = copysign(1.0, w[o]);
        s[k] = fabs(w[o]);
        if (s[k] > largest) largest = s[k];
    }
    for (k = 0; k < m; k++) s[k] = s[k] > rcond * largest ? 1.0 / s[k] : 0.0;
    /* transpose(vt) = u[:, order] * sign, Fortran-ordered; s[:, None] * transpose(u[:, order]), C-ordered */
    for (k = 0; k < m; k++) {
        int o = order[m - 1 - k];
        for (i = 0; i < m; i++) {
            left[k * m + i] = u[i * m + o] * sign[k];
            right[k * m + i] = s[k] * u[i * m + o];
        }
    }
    np_gemm(ROW_MAJOR, TRANS, NO_TRANS, m, m, m, 1.0, left, m, right, m, 0.0, out, m);
    return MC_OK;
}

/* numpy's matmul of C-ordered rows x 9 rows and a vector (a single row: numpy's dot) */
static void np_rows_times(const double *a, int rows, const double *x, double *y) {
    if (rows == 1)
        y[0] = np_dot(MC_N, a, 1, x, 1);
    else
        np_matvec(a, rows, MC_N, x, y);
}

/* np.linalg.lstsq(a, b, rcond=None)[0] for the C-ordered m x 9 a and a vector b: gelsd on the
 * column-major copies, rcond eps max(m, 9) */
static int np_lstsq(const double *a, int m, const double *b, double *x) {
    double fa[MC_ROWS * MC_N], fb[MC_ROWS], sv[MC_N], query, work[4096], rcond;
    lp_int rows = m, cols = MC_N, nrhs = 1, lda = m, ldb = m > MC_N ? m : MC_N, rank, lwork = -1, iquery;
    lp_int iwork[1024], info = 0;
    static __thread lp_int asked_lwork[MC_ROWS + 1], asked_liwork[MC_ROWS + 1]; /* as np_pinv's */
    int i, j;
    rcond = 2.220446049250313e-16 * (double)(m > MC_N ? m : MC_N);
    for (j = 0; j < MC_N; j++)
        for (i = 0; i < m; i++) fa[j * m + i] = a[i * MC_N + j];
    for (i = 0; i < (int)ldb; i++) fb[i] = i < m ? b[i] : 0.0;
    if (!asked_lwork[m]) {
        np_gelsd(&rows, &cols, &nrhs, fa, &lda, fb, &ldb, sv, &rcond, &rank, &query, &lwork, &iquery, &info);
        if (info != 0) return MC_SINGULAR;
        asked_lwork[m] = (lp_int)query;
        asked_liwork[m] = iquery;
    }
    lwork = asked_lwork[m];
    iquery = asked_liwork[m];
    if (lwork > 4096 || iquery > 1024) return MC_ERROR;
    np_gelsd(&rows, &cols, &nrhs, fa, &lda, fb, &ldb, sv, &rcond, &rank, work, &lwork, iwork, &info);
    if (info != 0) return MC_SINGULAR;
    for (i = 0; i < MC_N; i++) x[i] = fb[i];
    return MC_OK;
}

/* RealisticWalker.section_state with numpy's arithmetic: the full state on the Poincare section
 * at v = (theta, phi, thetadot, phidot, foot_rate, floor_offset), the trailing foot flat on its
 * floor (heel_2, toe_2), the leading heel touching its floor; MC_ERROR without numpy's LAPACK,
 * MC_NO_SECTION when the Newton iteration finds no configuration, MC_SINGULAR for a singular
 * solve (numpy's LinAlgError) */
int mc_section_state(const double *v, double leg_length, double *q, double *qd, double *anchors) {
    static const double zero[MC_N] = {0}, zero_u[3] = {0};
    static const int free_[2] = {1, 5}, gap_rows[2] = {4, 8}, rows[6] = {0, 1, 2, 7, 8, 10};
    static const int known[3] = {3, 5, 6}, unknown[6] = {0, 1, 2, 4, 7, 8};
    double theta = v[0], phi = v[1], a[36], b[6], x[6], known_qd[3];
    MC_Terms t;
    int i, j, it, rc, found = 0;
    if (!mc_has_numpy_lapack()) return MC_ERROR;
    memset(q, 0, MC_N * sizeof(double));
    memset(qd, 0, MC_N * sizeof(double));
    memset(anchors, 0, MC_N_ANCHORS * sizeof(double));
    q[3] = q[4] = theta;
    q[6] = q[7] = theta + phi;
    q[2] = theta + 0.5 * phi;
    q[1] = leg_length + v[5];
    anchors[5] = v[5];
    for (it = 0; it < 30; it++) {
        double largest = 0.0;
        if ((rc = mc_terms(q, zero, zero_u, anchors, &t))) return rc;
        for (i = 0; i < 2; i++) {
            double g = fabs(t.phi[gap_rows[i]]);
            if (g > largest || isnan(g)) largest = g;
        }
        if (largest < 1e-14) {
            found = 1;
            break;
        }
        for (i = 0; i < 2; i++)
            for (j = 0; j < 2; j++) a[i * 2 + j] = J_AT(&t, gap_rows[i], free_[j]);
        for (i = 0; i < 2; i++) b[i] = t.phi[gap_rows[i]];
        if ((rc = np_solve(2, a, b, 1, x))) return rc;
        for (j = 0; j < 2; j++) q[free_[j]] = q[free_[j]] - x[j];
    }
    if (!found) return MC_NO_SECTION;
    if ((rc = mc_terms(q, zero, zero_u, anchors, &t))) return rc;
    memcpy(anchors, t.rolled, 4 * sizeof(double));
    if ((rc = mc_terms(q, zero, zero_u, anchors, &t))) return rc;
    qd[3] = v[2];
    qd[5] = v[4];
    qd[6] = v[2] + v[3];
    for (j = 0; j < 3; j++) known_qd[j] = qd[known[j]];
    for (i = 0; i < 6; i++)
        for (j = 0; j < 3; j++) a[i * 3 + j] = -J_AT(&t, rows[i], known[j]);
    np_gemv(COL_MAJOR, TRANS, 3, 6, 1.0, a, 3, known_qd, 1, 0.0, b, 1); /* numpy's (-J[:, known]) @ qd[known] */
    for (i = 0; i < 6; i++)
        for (j = 0; j < 6; j++) a[i * 6 + j] = J_AT(&t, rows[i], unknown[j]);
    if ((rc = np_solve(6, a, b, 1, x))) return rc;
    for (j = 0; j < 6; j++) qd[unknown[j]] = x[j];
    return MC_OK;
}

/* SevenLinkMechanics.project with numpy's arithmetic: Gauss-Newton steps onto the active
 * constraints until every gap is below 1e-12, then the velocity's projection on their null
 * space; q and qd are overwritten */
int mc_project(const double *anchors, const int *active, int n, double *q, double *qd, int iterations) {
    static const double zero_u[3] = {0.0, 0.0, 0.0};
    int rows[MC_ROWS], m = rows_of(active, n, rows), i, k, it, rc;
    double Ja[MC_ROWS * MC_N], b[MC_ROWS], x[MC_N];
    MC_Terms t;
    if (!mc_has_numpy_lapack()) return MC_ERROR;
    if (m == 0) return MC_OK;
    for (it = 0; it < iterations; it++) {
        double largest = 0.0;
        if ((rc = mc_terms(q, qd, zero_u, anchors, &t))) return rc;
        for (i = 0; i < m; i++)
            if (fabs(t.phi[rows[i]]) > largest || isnan(t.phi[rows[i]])) largest = fabs(t.phi[rows[i]]);
        if (largest < 1e-12) break;
        for (i = 0; i < m; i++) {
            for (k = 0; k < MC_N; k++) Ja[i * MC_N + k] = J_AT(&t, rows[i], k);
            b[i] = t.phi[rows[i]];
        }
        if ((rc = np_lstsq(Ja, m, b, x))) return rc;
        for (k = 0; k < MC_N; k++) q[k] = q[k] - x[k];
    }
    if ((rc = mc_terms(q, qd, zero_u, anchors, &t))) return rc;
    for (i = 0; i < m; i++)
        for (k = 0; k < MC_N; k++) Ja[i * MC_N + k] = J_AT(&t, rows[i], k);
    np_rows_times(Ja, m, qd, b);
    if ((rc = np_lstsq(Ja, m, b, x))) return rc;
    for (k = 0; k < MC_N; k++) qd[k] = qd[k] - x[k];
    return MC_OK;
}

/* contacts._solve_kkt with numpy's arithmetic (its LAPACK branch) */
static int np_solve_kkt(const MC_Terms *t, const int *rows, int m, const double *top, const double *bottom, double *x,
                        double *force) {
    double Mc[MC_N * MC_N], Ja[MC_ROWS * MC_N], JaT[MC_N * MC_ROWS], Minv_top[MC_N], Minv_JT[MC_N * MC_ROWS];
    double schur[MC_ROWS * MC_ROWS], pinv[MC_ROWS * MC_ROWS], y[MC_ROWS], r[MC_ROWS], z[MC_N];
    int i, k, rc;
    for (i = 0; i < MC_N; i++)
        for (k = 0; k < MC_N; k++) Mc[i * MC_N + k] = t->M[i + MC_N * k];
    for (i = 0; i < m; i++)
        for (k = 0; k < MC_N; k++) Ja[i * MC_N + k] = JaT[k * m + i] = J_AT(t, rows[i], k);
    if ((rc = np_solve(MC_N, Mc, top, 1, Minv_top)) || (rc = np_solve(MC_N, Mc, JaT, m, Minv_JT))) return rc;
    np_gemm(ROW_MAJOR, NO_TRANS, NO_TRANS, m, m, MC_N, 1.0, Ja, MC_N, Minv_JT, m, 0.0, schur, m);
    if ((rc = np_pinv(m, schur, 1e-10, pinv))) return rc;
    np_matvec(Ja, m, MC_N, Minv_top, y);
    for (i = 0; i < m; i++) r[i] = bottom[i] - y[i];
    np_matvec(pinv, m, m, r, force);
    np_matvec(Minv_JT, MC_N, m, force, z);
    for (k = 0; k < MC_N; k++) x[k] = Minv_top[k] + z[k];
    for (k = 0; k < MC_N; k++)
        if (!isfinite(x[k])) return MC_SINGULAR;
    return MC_OK;
}

static int impact_solve(const MC_Terms *t, const double *qd_minus, const int *set, int n, ImpactSolve *s) {
    int rows[MC_ROWS], m = rows_of(set, n, rows), i, k;
    double top[MC_N], zero[MC_ROWS] = {0};
    if (np_gemm && m >= 2) { /* numpy's M @ qd_minus, then its solve (a row vector is numpy's special case) */
        double Mc[MC_N * MC_N];
        for (i = 0; i < MC_N; i++)
            for (k = 0; k < MC_N; k++) Mc[i * MC_N + k] = t->M[i + MC_N * k];
        np_matvec(Mc, MC_N, MC_N, qd_minus, top);
        return np_solve_kkt(t, rows, m, top, zero, s->qd, s->impulse);
    }
    for (i = 0; i < MC_N; i++) {
        double acc = 0.0;
        for (k = 0; k < MC_N; k++) acc += t->M[i + MC_N * k] * qd_minus[k];
        top[i] = acc;
    }
    return solve_kkt(t, rows, m, top, zero, s->qd, s->impulse);
}

static double impulse_of(const ImpactSolve *s, const int *set, int n, int id) {
    int i, offset = 0;
    for (i = 0; i < n; i++) {
        if (set[i] == id) return s->impulse[offset + (C[id].n_rows == 2 ? 1 : 0)];
        offset += C[set[i]].n_rows;
    }
    return NAN;
}

static double row_dot(const MC_Terms *t, int row, const double *v) {
    int k;
    double s = 0.0;
    for (k = 0; k < MC_N; k++) s += J_AT(t, row, k) * v[k];
    return s;
}

static double separation(const MC_Terms *t, const double *qd, int id) { return row_dot(t, C[id].normal, qd); }

/* the touching constraints an impact's kept `set` leaves that existed before it, in order */
static int released_by(const int *set, int k, const int *touching, int n_touching, const int *existing, int n_existing,
                       int *released) {
    int j, n = 0;
    for (j = 0; j < n_touching; j++)
        if (!contains(set, k, touching[j]) && contains(existing, n_existing, touching[j])) released[n++] = touching[j];
    return n;
}

int mc_impact(const MC_Terms *t, const double *qd_minus, const int *existing, int n_existing, const int *new_, int n_new,
              MC_Impact *out) {
    int active[MC_N_CONSTRAINTS], n = 0, check[MC_N_CONSTRAINTS], n_check = 0, released[MC_N_CONSTRAINTS];
    int n_released = 0, touching[MC_N_CONSTRAINTS], n_touching = 0, bilateral[MC_N_CONSTRAINTS], n_bi = 0;
    int i, j, rc, index;
    ImpactSolve s;
    for (i = 0; i < n_existing; i++) active[n++] = existing[i];
    for (i = 0; i < n_new; i++)
        if (!contains(existing, n_existing, new_[i])) active[n++] = new_[i];
    for (i = 0; i < n_existing; i++)
        if (mc_unilateral(existing[i])) check[n_check++] = existing[i];
    for (i = 1; i < n_check; i++) { /* a stable sort by IMPACT_ORDER */
        int c = check[i];
        for (j = i - 1; j >= 0 && impact_rank(check[j]) > impact_rank(c); j--) check[j + 1] = check[j];
        check[j + 1] = c;
    }
    for (;;) {
        int wrong = -1;
        if ((rc = impact_solve(t, qd_minus, active, n, &s))) return rc;
        for (i = 0; i < n_check; i++)
            if (contains(active, n, check[i]) && impulse_of(&s, active, n, check[i]) < -MC_IMPACT_TOLERANCE) {
                wrong = check[i];
                break;
            }
        if (wrong < 0) break;
        for (i = 0, j = 0; i < n; i++)
            if (active[i] != wrong) active[j++] = active[i];
        n = j;
        released[n_released++] = wrong;
    }
    for (i = 0; i < n; i++)
        if (mc_unilateral(active[i])) touching[n_touching++] = active[i];
    for (i = 0; i < n_released; i++)
        if (mc_unilateral(released[i])) touching[n_touching++] = released[i];
    {
        int separating = 1;
        for (i = 0; i < n_released; i++)
            if (!(separation(t, s.qd, released[i]) >= -MC_IMPACT_TOLERANCE)) separating = 0;
        if (separating) {
            memcpy(out->qd, s.qd, sizeof s.qd);
            memcpy(out->impulse, s.impulse, sizeof s.impulse);
            memcpy(out->active, active, (size_t)n * sizeof(int));
            out->n_active = n;
            memcpy(out->released, released, (size_t)n_released * sizeof(int));
            out->n_released = n_released;
            return MC_OK;
        }
    }
    for (i = 0; i < n; i++)
        if (!mc_unilateral(active[i])) bilateral[n_bi++] = active[i];
    for (index = 0;; index++) {
        int pick[MC_N_CONSTRAINTS], size = subset(n_touching, index, pick), set[MC_N_CONSTRAINTS], k = 0, ok = 1;
        if (size < 0) break;
        for (j = 0; j < n_bi; j++) set[k++] = bilateral[j];
        for (j = 0; j < size; j++) set[k++] = touching[pick[j]];
        if ((rc = impact_solve(t, qd_minus, set, k, &s))) return rc;
        for (j = 0; j < k; j++)
            if (mc_unilateral(set[j]) && impulse_of(&s, set, k, set[j]) < -MC_IMPACT_TOLERANCE) ok = 0;
        for (j = 0; ok && j < n_touching; j++)
            if (!contains(set, k, touching[j]) && !(separation(t, s.qd, touching[j]) >= -MC_IMPACT_TOLERANCE)) ok = 0;
        if (ok) {
            memcpy(out->qd, s.qd, sizeof s.qd);
            memcpy(out->impulse, s.impulse, sizeof s.impulse);
            memcpy(out->active, set, (size_t)k * sizeof(int));
            out->n_active = k;
            out->n_released = released_by(set, k, touching, n_touching, existing, n_existing, out->released);
            return MC_OK;
        }
    }
    return MC_NO_ADMISSIBLE_SET;
}

int mc_make_contacts(const double *q, const double *qd, const int *active, int n, const int *new_, int n_new,
                     const double *anchors, MC_Impact *out, int *impacted, double *loss) {
    static const double zero_u[3] = {0.0, 0.0, 0.0};
    MC_Terms t, after;
    double fastest = 0.0;
    int i, rc;
    if ((rc = mc_terms(q, qd, zero_u, anchors, &t))) return rc;
    for (i = 0; i < n_new; i++) { /* the speed of each new constraint's last row */
        int row = C[new_[i]].rows[C[new_[i]].n_rows - 1], k;
        double s = 0.0;
        for (k = 0; k < MC_N; k++) s += J_AT(&t, row, k) * qd[k];
        if (fabs(s) > fastest) fastest = fabs(s);
    }
    if (fastest < MC_CONTACT_SPEED) {
        memcpy(out->qd, qd, MC_N * sizeof(double));
        memcpy(out->active, active, (size_t)n * sizeof(int));
        memcpy(out->active + n, new_, (size_t)n_new * sizeof(int));
        out->n_active = n + n_new;
        out->n_released = 0;
        *impacted = 0;
        *loss = 0.0;
        return MC_OK;
    }
    if ((rc = mc_impact(&t, qd, active, n, new_, n_new, out))) return rc;
    if ((rc = mc_terms(q, out->qd, zero_u, anchors, &after))) return rc;
    *impacted = 1;
    *loss = t.energy - after.energy;
    return MC_OK;
}

/* ------------------------------------------------------------------ friction
 *
 * contacts.friction_release and contacts.friction_impact with numpy's arithmetic, so that a
 * frictional walk decides in C what it decided in Python, to the bit.  A contact state is a
 * constraint id with its slide sign: 0 sticking (or not a floor contact), +1 or -1 sliding with
 * that slip direction (its normal row alone is a constraint; the floor's force on it is
 * lambda_n (n - mu s t)).  Every product is dispatched as numpy dispatches it for the layouts its
 * arrays have there (contacts.SharedInverse: its M^-1 J^T columns picked for a set are Fortran
 * ordered, a sliding set's copy C ordered), and every loop runs in the Python's order. */

static int is_floor(int id) { return id >= MC_HEEL_1 && id <= MC_TOE_2; }
static int foot_of(int id) { return id == MC_HEEL_1 || id == MC_TOE_1 ? 0 : 1; } /* seven_link._foot */
static int tangential_of(int id) { return C[id].rows[0]; }                         /* a floor contact's (t, n) rows */

static int state_rows(const int *set, const int *slide, int n, int *rows) {
    int i, j, k = 0;
    for (i = 0; i < n; i++) {
        if (slide[i])
            rows[k++] = C[set[i]].normal;
        else
            for (j = 0; j < C[set[i]].n_rows; j++) rows[k++] = C[set[i]].rows[j];
    }
    return k;
}

/* numpy's matmul of an F-ordered rows x cols matrix (column j at a + j * rows) and a vector */
static void np_matvec_f(const double *a, int rows, int cols, const double *x, double *y) {
    np_gemv(ROW_MAJOR, TRANS, cols, rows, 1.0, a, rows, x, 1, 0.0, y, 1);
}

/* contacts._pinv(a, rcond) for the C-ordered m x m a: numpy's reduced SVD (gesdd on the
 * column-major copy), the cut, and transpose(vt) @ (s[:, None] * transpose(u)), both operands
 * Fortran ordered as numpy lays them out */
static int np_general_pinv(int m, const double *a, double rcond, double *out) {
    double fa[MC_ROWS * MC_ROWS], s[MC_ROWS], u[MC_ROWS * MC_ROWS], vt[MC_ROWS * MC_ROWS], right[MC_ROWS * MC_ROWS];
    double query, work[4096], largest = 0.0;
    lp_int rows = m, cols = m, ld = m, lwork = -1, iwork[8 * MC_ROWS], info = 0;
    static __thread lp_int asked_lwork[MC_ROWS + 1]; /* as np_pinv's: one query per size */
    char jobz = 'S';
    int i, k;
    if (!np_gesdd) return MC_ERROR;
    for (i = 0; i < m; i++)
        for (k = 0; k < m; k++) fa[k * m + i] = a[i * m + k];
    if (!asked_lwork[m]) {
        np_gesdd(&jobz, &rows, &cols, fa, &ld, s, u, &ld, vt, &ld, &query, &lwork, iwork, &info, 1);
        if (info != 0) return MC_SINGULAR;
        asked_lwork[m] = (lp_int)query;
    }
    lwork = asked_lwork[m];
    if (lwork > 4096) return MC_ERROR;
    np_gesdd(&jobz, &rows, &cols, fa, &ld, s, u, &ld, vt, &ld, work, &lwork, iwork, &info, 1);
    if (info != 0) return MC_SINGULAR;
    /* u and vt column-major here; numpy's u[i, k] = u[k * m + i], vt[k, j] = vt[j * m + k] */
    for (k = 0; k < m; k++)
        if (s[k] > largest) largest = s[k];
    for (k = 0; k < m; k++) s[k] = s[k] > rcond * largest ? 1.0 / s[k] : 0.0;
    /* right = s[:, None] * transpose(u), F-ordered k x m: (k, i) at i * m + k */
    for (i = 0; i < m; i++)
        for (k = 0; k < m; k++) right[i * m + k] = s[k] * u[k * m + i];
    /* transpose(vt) is the F-ordered view of numpy's C-ordered vt, whose buffer is vt[k, j] at
     * k * m + j: our column-major vt transposed */
    {
        double vt_c[MC_ROWS * MC_ROWS];
        int j;
        for (k = 0; k < m; k++)
            for (j = 0; j < m; j++) vt_c[k * m + j] = vt[j * m + k];
        np_gemm(ROW_MAJOR, TRANS, TRANS, m, m, m, 1.0, vt_c, m, right, m, 0.0, out, m);
    }
    return MC_OK;
}

/* contacts.SharedInverse: M^-1 [top, J^T] (the release's, `stride` 14: free and J^T's columns
 * are views of one solve) or M^-1 J^T with free given (an impact's, stride 13) */
typedef struct {
    double J[MC_ROWS * MC_N]; /* C-ordered */
    double solved[MC_N * (MC_ROWS + 1)];
    const double *free; /* element i at free[i * free_stride] */
    int free_stride;
    const double *JT; /* (M^-1 J^T)[i, r] at JT[i * stride + r] */
    int stride;
    double given_free[MC_N];
} Shared;

static int shared_inverse(const MC_Terms *t, const double *top, const double *free, Shared *sh) {
    double Mc[MC_N * MC_N], b[MC_N * (MC_ROWS + 1)];
    int i, k, r, rc, width = free ? MC_ROWS : MC_ROWS + 1, offset = free ? 0 : 1;
    for (i = 0; i < MC_N; i++)
        for (k = 0; k < MC_N; k++) Mc[i * MC_N + k] = t->M[i + MC_N * k];
    for (r = 0; r < MC_ROWS; r++)
        for (k = 0; k < MC_N; k++) sh->J[r * MC_N + k] = J_AT(t, r, k);
    for (i = 0; i < MC_N; i++) {
        if (!free) b[i * width] = top[i];
        for (r = 0; r < MC_ROWS; r++) b[i * width + offset + r] = sh->J[r * MC_N + i];
    }
    if ((rc = np_solve(MC_N, Mc, b, width, sh->solved))) return rc;
    sh->stride = width;
    sh->JT = sh->solved + offset;
    if (free) {
        memcpy(sh->given_free, free, sizeof sh->given_free);
        sh->free = sh->given_free;
        sh->free_stride = 1;
    } else {
        sh->free = sh->solved;
        sh->free_stride = width;
    }
    return MC_OK;
}

/* SharedInverse.solve: (x, force) for the set's rows, `bottom` by them */
static int shared_solve(const Shared *sh, const int *set, const int *slide, int n, double mu, const double *bottom,
                        double *x, double *force) {
    double Ja[MC_ROWS * MC_N], B[MC_N * MC_ROWS], W[MC_ROWS * MC_ROWS], inverse[MC_ROWS * MC_ROWS];
    double free[MC_N], y[MC_ROWS], r[MC_ROWS], z[MC_N];
    int rows[MC_ROWS], m = state_rows(set, slide, n, rows), i, j, k, rc, sliders = 0;
    for (k = 0; k < MC_N; k++) free[k] = sh->free[k * sh->free_stride];
    if (m == 0) {
        memcpy(x, free, sizeof free);
        return MC_OK;
    }
    if (m < 2) return MC_ERROR; /* numpy's products of a single row take other paths; a walker's sets hold the hip */
    for (i = 0; i < m; i++)
        for (k = 0; k < MC_N; k++) Ja[i * MC_N + k] = sh->J[rows[i] * MC_N + k];
    for (i = 0; i < n; i++)
        if (slide[i]) sliders = 1;
    if (sliders) {
        /* the copy of JT[:, rows] is C-ordered 9 x m; each sliding column less mu s JT[:, t] */
        for (k = 0; k < MC_N; k++)
            for (j = 0; j < m; j++) B[k * m + j] = sh->JT[k * sh->stride + rows[j]];
        for (i = 0; i < n; i++)
            if (slide[i]) {
                int column = -1, t_row = tangential_of(set[i]);
                double scale = mu * (double)slide[i];
                for (j = 0; j < m; j++)
                    if (rows[j] == C[set[i]].normal) column = j;
                for (k = 0; k < MC_N; k++) B[k * m + column] = B[k * m + column] - scale * sh->JT[k * sh->stride + t_row];
            }
        np_gemm(ROW_MAJOR, NO_TRANS, NO_TRANS, m, m, MC_N, 1.0, Ja, MC_N, B, m, 0.0, W, m);
        if ((rc = np_general_pinv(m, W, 1e-10, inverse))) return rc;
    } else {
        /* JT[:, rows] itself: F-ordered 9 x m, column j at B + j * 9 */
        for (j = 0; j < m; j++)
            for (k = 0; k < MC_N; k++) B[j * MC_N + k] = sh->JT[k * sh->stride + rows[j]];
        np_gemm(ROW_MAJOR, NO_TRANS, TRANS, m, m, MC_N, 1.0, Ja, MC_N, B, MC_N, 0.0, W, m);
        if ((rc = np_pinv(m, W, 1e-10, inverse))) return rc;
    }
    np_matvec(Ja, m, MC_N, free, y);
    for (i = 0; i < m; i++) r[i] = bottom[i] - y[i];
    np_matvec(inverse, m, m, r, force);
    if (sliders)
        np_matvec(B, MC_N, m, force, z);
    else
        np_matvec_f(B, MC_N, m, force, z);
    for (k = 0; k < MC_N; k++) x[k] = free[k] + z[k];
    for (k = 0; k < MC_N; k++)
        if (!isfinite(x[k])) return MC_SINGULAR;
    return MC_OK;
}

/* the normal force (or impulse) of member i of a solved set, from its stacked rows */
static double state_normal(const int *set, const int *slide, int n, const double *force, int i) {
    int j, offset = 0;
    for (j = 0; j < i; j++) offset += slide[j] ? 1 : C[set[j]].n_rows;
    return force[offset + (slide[i] || C[set[i]].n_rows == 1 ? 0 : 1)];
}

/* contacts.group_forces for one foot: its summed (tangential, normal) force; whether it has
 * floor contacts in the set */
static int foot_forces(const int *set, const int *slide, int n, const double *force, double mu, int foot, double *t,
                       double *nf) {
    int i, offset = 0, any = 0;
    double ts = 0.0, ns = 0.0;
    for (i = 0; i < n; i++) {
        int width = slide[i] ? 1 : C[set[i]].n_rows;
        if (is_floor(set[i]) && foot_of(set[i]) == foot) {
            double normal = force[offset + (slide[i] ? 0 : 1)];
            double tangential = slide[i] ? -mu * (double)slide[i] * normal : force[offset];
            ts = any ? ts + tangential : 0.0 + tangential; /* Python's sum starts from 0 */
            ns = any ? ns + normal : 0.0 + normal;
            any = 1;
        }
        offset += width;
    }
    *t = ts;
    *nf = ns;
    return any;
}

/* the feet of a set's floor contacts in order of appearance (contacts._groups) */
static int feet_of(const int *set, int n, int *feet) {
    int i, k = 0;
    for (i = 0; i < n; i++)
        if (is_floor(set[i]) && !(k > 0 && feet[0] == foot_of(set[i])) && !(k > 1 && feet[1] == foot_of(set[i])))
            feet[k++] = foot_of(set[i]);
    return k;
}

/* how many states itertools.product((0, 1, -1), repeat=n_feet) has */
static int n_foot_states(int n_feet) { return n_feet == 0 ? 1 : n_feet == 1 ? 3 : 9; }

/* its state number `combo` (the first foot varying slowest) as each foot's slide sign */
static void foot_states(int combo, int n_feet, const int *feet, int *sign) {
    static const int value[3] = {0, 1, -1};
    sign[0] = sign[1] = 0;
    if (n_feet == 1) sign[feet[0]] = value[combo];
    if (n_feet == 2) {
        sign[feet[0]] = value[combo / 3];
        sign[feet[1]] = value[combo % 3];
    }
}

/* the normal acceleration of constraint id's point with accelerations qdd (kkt_solver's rate) */
static double normal_acceleration(const MC_Terms *t, int id, const double *qdd) {
    return row_dot(t, C[id].normal, qdd) + t->Jdqd[C[id].normal];
}

/* the trial set: the bilateral constraints, then the kept ones, each floor contact in its foot's state */
static int states_set(const int *bi, int n_bi, const int *kept, int n_kept, const int *sign, int *set, int *slide) {
    int j, k = 0;
    for (j = 0; j < n_bi; j++) {
        set[k] = bi[j];
        slide[k++] = 0;
    }
    for (j = 0; j < n_kept; j++) {
        set[k] = kept[j];
        slide[k++] = is_floor(kept[j]) ? sign[foot_of(kept[j])] : 0;
    }
    return k;
}

typedef struct {
    const MC_Terms *t;
    Shared shared;
    double mu;
} FrictionContext;

/* kkt_solver(mu)'s solve for a kept set: its accelerations and forces */
static int friction_solve(FrictionContext *fc, const int *set, const int *slide, int n, double *qdd, double *force) {
    int rows[MC_ROWS], m = state_rows(set, slide, n, rows), i;
    double bottom[MC_ROWS];
    for (i = 0; i < m; i++) bottom[i] = -fc->t->Jdqd[rows[i]];
    return shared_solve(&fc->shared, set, slide, n, fc->mu, bottom, qdd, force);
}

/* choose_release on the friction states of `set` (kept written to out, out_slide) */
static int friction_choose(FrictionContext *fc, const int *set, const int *slide, int n, int *out, int *out_slide,
                           int *n_out, int *admissible_set) {
    int uni[MC_N_CONSTRAINTS], uni_slide[MC_N_CONSTRAINTS], bi[MC_N_CONSTRAINTS], bi_slide[MC_N_CONSTRAINTS];
    int n_uni = 0, n_bi = 0, leaving[MC_N_CONSTRAINTS], i, j, k, rc, index;
    int trial[MC_N_CONSTRAINTS], trial_slide[MC_N_CONSTRAINTS];
    double qdd[MC_N], force[MC_ROWS];
    for (i = 0; i < n; i++) {
        if (mc_unilateral(set[i])) {
            uni[n_uni] = set[i];
            uni_slide[n_uni++] = slide[i];
        } else {
            bi[n_bi] = set[i];
            bi_slide[n_bi++] = slide[i];
        }
    }
    for (i = 0; i < n_uni; i++) { /* each unilateral contact's rate with the others kept */
        k = 0;
        for (j = 0; j < n; j++)
            if (!(set[j] == uni[i])) {
                trial[k] = set[j];
                trial_slide[k++] = slide[j];
            }
        if ((rc = friction_solve(fc, trial, trial_slide, k, qdd, force))) return rc;
        leaving[i] = normal_acceleration(fc->t, uni[i], qdd) > MC_RELEASE_TOLERANCE;
    }
    for (index = -1;; index++) {
        int pick[MC_N_CONSTRAINTS], size, ok = 1, in[MC_N_CONSTRAINTS] = {0};
        k = 0;
        for (j = 0; j < n_bi; j++) {
            trial[k] = bi[j];
            trial_slide[k++] = bi_slide[j];
        }
        if (index < 0) {
            for (j = 0; j < n_uni; j++)
                if (!leaving[j]) {
                    trial[k] = uni[j];
                    trial_slide[k++] = uni_slide[j];
                    in[j] = 1;
                }
        } else {
            size = subset(n_uni, index, pick);
            if (size < 0) break;
            for (j = 0; j < size; j++) {
                trial[k] = uni[pick[j]];
                trial_slide[k++] = uni_slide[pick[j]];
                in[pick[j]] = 1;
            }
        }
        if ((rc = friction_solve(fc, trial, trial_slide, k, qdd, force))) return rc;
        for (j = 0; ok && j < k; j++)
            if (mc_unilateral(trial[j]) && state_normal(trial, trial_slide, k, force, j) < -MC_RELEASE_TOLERANCE) ok = 0;
        for (j = 0; ok && j < n_uni; j++)
            if (!in[j] && !(normal_acceleration(fc->t, uni[j], qdd) >= -MC_RELEASE_TOLERANCE)) ok = 0;
        if (ok) {
            memcpy(out, trial, (size_t)k * sizeof(int));
            memcpy(out_slide, trial_slide, (size_t)k * sizeof(int));
            *n_out = k;
            *admissible_set = 1;
            return MC_OK;
        }
    }
    k = 0;
    for (j = 0; j < n_bi; j++) {
        out[k] = bi[j];
        out_slide[k++] = bi_slide[j];
    }
    for (j = 0; j < n_uni; j++)
        if (!leaving[j]) {
            out[k] = uni[j];
            out_slide[k++] = uni_slide[j];
        }
    *n_out = k;
    *admissible_set = 0;
    return MC_OK;
}

#define SLIP_TOLERANCE 1e-9 /* contacts.SLIP_TOLERANCE */

/* contacts._consistent_states: the Painlevé case resolved by friction, the first consistent set
 * of contacts and friction states in `out` (*found 1), or none (*found 0) */
static int friction_consistent(FrictionContext *fc, const double *qd, const int *set, int n, int *out, int *out_slide,
                               int *n_out, int *found) {
    int uni[MC_N_CONSTRAINTS], bi[MC_N_CONSTRAINTS], n_uni = 0, n_bi = 0, have[2] = {0, 0}, i, j, rc, index;
    double slips[2] = {0.0, 0.0};
    for (i = 0; i < n; i++) {
        if (mc_unilateral(set[i]))
            uni[n_uni++] = set[i];
        else
            bi[n_bi++] = set[i];
        if (is_floor(set[i]) && !have[foot_of(set[i])]) {
            slips[foot_of(set[i])] = row_dot(fc->t, tangential_of(set[i]), qd);
            have[foot_of(set[i])] = 1;
        }
    }
    *found = 0;
    for (index = 0;; index++) {
        int pick[MC_N_CONSTRAINTS], size = subset(n_uni, index, pick), kept[MC_N_CONSTRAINTS], feet[2], n_feet, combo;
        int in[MC_N_CONSTRAINTS] = {0}, states;
        if (size < 0) break;
        for (j = 0; j < size; j++) {
            kept[j] = uni[pick[j]];
            in[pick[j]] = 1;
        }
        n_feet = feet_of(kept, size, feet);
        states = n_foot_states(n_feet);
        for (combo = 0; combo < states; combo++) {
            int sign[2], trial[MC_N_CONSTRAINTS], trial_slide[MC_N_CONSTRAINTS], k, ok = 1, seen[2] = {0, 0};
            double qdd[MC_N], force[MC_ROWS], accel[2] = {0.0, 0.0};
            foot_states(combo, n_feet, feet, sign);
            for (j = 0; ok && j < n_feet; j++) {
                int s = sign[feet[j]];
                double v = slips[feet[j]];
                if (s == 0 ? fabs(v) > SLIP_TOLERANCE : (double)s * v + SLIP_TOLERANCE < 0) ok = 0;
            }
            if (!ok) continue;
            k = states_set(bi, n_bi, kept, size, sign, trial, trial_slide);
            if ((rc = friction_solve(fc, trial, trial_slide, k, qdd, force))) return rc;
            for (j = 0; ok && j < k; j++)
                if (mc_unilateral(trial[j]) && state_normal(trial, trial_slide, k, force, j) < -MC_RELEASE_TOLERANCE) ok = 0;
            for (j = 0; ok && j < n_uni; j++)
                if (!in[j] && normal_acceleration(fc->t, uni[j], qdd) < -MC_RELEASE_TOLERANCE) ok = 0;
            for (j = 0; ok && j < n_feet; j++) {
                double tf, nf;
                foot_forces(trial, trial_slide, k, force, fc->mu, feet[j], &tf, &nf);
                if (sign[feet[j]] == 0 && fc->mu * fabs(nf) - fabs(tf) < 0) ok = 0;
            }
            for (j = 0; j < k; j++) /* each foot's slip acceleration: its first floor contact's */
                if (is_floor(trial[j]) && !seen[foot_of(trial[j])]) {
                    int row = tangential_of(trial[j]);
                    accel[foot_of(trial[j])] = row_dot(fc->t, row, qdd) + fc->t->Jdqd[row];
                    seen[foot_of(trial[j])] = 1;
                }
            for (j = 0; ok && j < n_feet; j++) {
                int s = sign[feet[j]];
                if (s != 0 && fabs(slips[feet[j]]) <= SLIP_TOLERANCE && (double)s * accel[feet[j]] < -MC_RELEASE_TOLERANCE)
                    ok = 0;
            }
            if (!ok) continue;
            memcpy(out, trial, (size_t)k * sizeof(int));
            memcpy(out_slide, trial_slide, (size_t)k * sizeof(int));
            *n_out = k;
            *found = 1;
            return MC_OK;
        }
    }
    return MC_OK;
}

int mc_friction_release(const double *q, const double *qd, const double *u, const double *anchors, const int *active,
                        const int *slide, int n, double mu, int *kept, int *kept_slide, int *n_kept) {
    static __thread FrictionContext fc; /* about 2 kB: off the stack of a deep run */
    MC_Terms t;
    int state[MC_N_CONSTRAINTS], state_slide[MC_N_CONSTRAINTS], n_state = n, round, i, rc;
    if (!mc_has_numpy_lapack() || !np_gesdd) return MC_ERROR;
    if ((rc = mc_terms(q, qd, u, anchors, &t))) return rc;
    fc.t = &t;
    fc.mu = mu;
    if ((rc = shared_inverse(&t, t.f, NULL, &fc.shared))) return rc;
    memcpy(state, active, (size_t)n * sizeof(int));
    memcpy(state_slide, slide, (size_t)n * sizeof(int));
    for (round = 0; round < 4; round++) {
        int k_ids[MC_N_CONSTRAINTS], k_slide[MC_N_CONSTRAINTS], nk, feet[2], n_feet, f, same, admissible_set;
        if ((rc = friction_choose(&fc, state, state_slide, n_state, k_ids, k_slide, &nk, &admissible_set))) return rc;
        if (!admissible_set) { /* the Painlevé case of these friction states: others may be consistent */
            int c_ids[MC_N_CONSTRAINTS], c_slide[MC_N_CONSTRAINTS], nc, found;
            if ((rc = friction_consistent(&fc, qd, state, n_state, c_ids, c_slide, &nc, &found))) return rc;
            if (found) {
                memcpy(k_ids, c_ids, sizeof c_ids);
                memcpy(k_slide, c_slide, sizeof c_slide);
                nk = nc;
            }
        }
        n_feet = feet_of(k_ids, nk, feet);
        for (f = 0; f < n_feet; f++) {
            int foot = feet[f], first = -1, trial_slide[MC_N_CONSTRAINTS];
            double qdd[MC_N], force[MC_ROWS], tf, nf;
            for (i = 0; i < nk && first < 0; i++)
                if (is_floor(k_ids[i]) && foot_of(k_ids[i]) == foot) first = i;
            if (k_slide[first] && (double)k_slide[first] * row_dot(&t, tangential_of(k_ids[first]), qd) + SLIP_TOLERANCE >= 0)
                continue; /* still sliding the same way */
            for (i = 0; i < nk; i++)
                trial_slide[i] = is_floor(k_ids[i]) && foot_of(k_ids[i]) == foot ? 0 : k_slide[i];
            if ((rc = friction_solve(&fc, k_ids, trial_slide, nk, qdd, force))) return rc;
            foot_forces(k_ids, trial_slide, nk, force, mu, foot, &tf, &nf);
            if (mu * fabs(nf) - fabs(tf) >= 0) {
                memcpy(k_slide, trial_slide, (size_t)nk * sizeof(int));
            } else {
                int sign = tf > 0 ? -1 : 1;
                for (i = 0; i < nk; i++)
                    if (is_floor(k_ids[i]) && foot_of(k_ids[i]) == foot) k_slide[i] = sign;
            }
        }
        same = nk == n_state;
        for (i = 0; same && i < nk; i++)
            if (k_ids[i] != state[i] || k_slide[i] != state_slide[i]) same = 0;
        memcpy(state, k_ids, (size_t)nk * sizeof(int));
        memcpy(state_slide, k_slide, (size_t)nk * sizeof(int));
        n_state = nk;
        if (same) break;
    }
    memcpy(kept, state, (size_t)n_state * sizeof(int));
    memcpy(kept_slide, state_slide, (size_t)n_state * sizeof(int));
    *n_kept = n_state;
    return MC_OK;
}

/* ImpactResult of contacts.friction_impact: the impulses stacked by the rows of the kept states */
int mc_friction_impact(const double *q, const double *qd_minus, const double *anchors, const int *existing,
                       int n_existing, const int *new_, int n_new, double mu, MC_FrictionImpact *out) {
    static const double zero_u[3] = {0.0, 0.0, 0.0};
    static __thread Shared shared;
    static const int zeros[MC_N_CONSTRAINTS] = {0};
    MC_Terms t;
    MC_Impact rigid;
    int active[MC_N_CONSTRAINTS], n = 0, touching[MC_N_CONSTRAINTS], n_touching = 0, bi[MC_N_CONSTRAINTS], n_bi = 0;
    int i, j, rc, index; /* the impact starts with every existing contact sticking: no slide signs */
    if (!mc_has_numpy_lapack() || !np_gesdd) return MC_ERROR;
    if ((rc = mc_terms(q, qd_minus, zero_u, anchors, &t))) return rc;
    rc = mc_impact(&t, qd_minus, existing, n_existing, new_, n_new, &rigid);
    if (rc == MC_OK) {
        int feet[2], n_feet = feet_of(rigid.active, rigid.n_active, feet), inside = 1;
        for (i = 0; i < n_feet; i++) {
            double tf, nf;
            foot_forces(rigid.active, zeros, rigid.n_active, rigid.impulse, mu, feet[i], &tf, &nf);
            if (!(mu * fabs(nf) - fabs(tf) >= -MC_IMPACT_TOLERANCE)) inside = 0;
        }
        if (inside) {
            memcpy(out->qd, rigid.qd, sizeof rigid.qd);
            memcpy(out->active, rigid.active, (size_t)rigid.n_active * sizeof(int));
            memset(out->slide, 0, sizeof out->slide);
            out->n_active = rigid.n_active;
            memcpy(out->released, rigid.released, (size_t)rigid.n_released * sizeof(int));
            out->n_released = rigid.n_released;
            memcpy(out->impulse, rigid.impulse, sizeof rigid.impulse);
            return MC_OK;
        }
    } else if (rc != MC_NO_ADMISSIBLE_SET) {
        return rc;
    }
    for (i = 0; i < n_existing; i++) active[n++] = existing[i];
    for (i = 0; i < n_new; i++)
        if (!contains(existing, n_existing, new_[i])) active[n++] = new_[i];
    for (i = 0; i < n; i++) {
        if (mc_unilateral(active[i]))
            touching[n_touching++] = active[i];
        else
            bi[n_bi++] = active[i];
    }
    if ((rc = shared_inverse(&t, NULL, qd_minus, &shared))) return rc;
    for (index = 0;; index++) {
        int pick[MC_N_CONSTRAINTS], size = subset(n_touching, index, pick), kept[MC_N_CONSTRAINTS], n_kept = 0;
        int feet[2], n_feet, states, combo;
        if (size < 0) break;
        for (j = 0; j < size; j++) kept[n_kept++] = touching[pick[j]];
        n_feet = feet_of(kept, n_kept, feet);
        states = n_foot_states(n_feet);
        for (combo = 0; combo < states; combo++) {
            int sign[2], set[MC_N_CONSTRAINTS], set_slide[MC_N_CONSTRAINTS], k, ok = 1;
            double qd[MC_N], impulse[MC_ROWS], zero[MC_ROWS] = {0}, slips[2] = {0, 0};
            foot_states(combo, n_feet, feet, sign);
            k = states_set(bi, n_bi, kept, n_kept, sign, set, set_slide);
            if ((rc = shared_solve(&shared, set, set_slide, k, mu, zero, qd, impulse))) return rc;
            for (j = 0; ok && j < n_touching; j++)
                if (!contains(set, k, touching[j]) && !(separation(&t, qd, touching[j]) >= -MC_IMPACT_TOLERANCE))
                    ok = 0;
            for (j = 0; ok && j < k; j++)
                if (mc_unilateral(set[j]) && state_normal(set, set_slide, k, impulse, j) < -MC_IMPACT_TOLERANCE) ok = 0;
            for (j = 0; ok && j < n_feet; j++) {
                double tf, nf;
                foot_forces(set, set_slide, k, impulse, mu, feet[j], &tf, &nf);
                if (sign[feet[j]] == 0 && mu * fabs(nf) - fabs(tf) < -MC_IMPACT_TOLERANCE) ok = 0;
            }
            for (j = 0; j < k; j++) /* each foot's slip: its last floor contact's, as the Python's dict keeps */
                if (is_floor(set[j])) slips[foot_of(set[j])] = row_dot(&t, tangential_of(set[j]), qd);
            for (j = 0; ok && j < n_feet; j++)
                if (sign[feet[j]] != 0 && (double)sign[feet[j]] * slips[feet[j]] < -MC_IMPACT_TOLERANCE) ok = 0;
            if (!ok) continue;
            memcpy(out->qd, qd, sizeof qd);
            memcpy(out->active, set, (size_t)k * sizeof(int));
            memcpy(out->slide, set_slide, (size_t)k * sizeof(int));
            out->n_active = k;
            memcpy(out->impulse, impulse, sizeof impulse);
            out->n_released = released_by(set, k, touching, n_touching, existing, n_existing, out->released);
            return MC_OK;
        }
    }
    return MC_NO_ADMISSIBLE_SET;
}
