/* The seven-link mechanics' decisions in C (mechanics_core.c): the mode view, the exact
 * release test, impacts and contacts, on the CasADi-generated seven_link_terms. */
#ifndef MECHANICS_CORE_H
#define MECHANICS_CORE_H

#define MC_N 9             /* generalized coordinates */
#define MC_ROWS 13         /* candidate constraint rows (symbolic.seven_link.N_ROWS) */
#define MC_MAX_FLOOR 4     /* symbolic.seven_link.MAX_FLOOR_CONTACTS */
#define MC_N_ANCHORS 6
#define MC_N_CONSTRAINTS 11
#define MC_TERMS_WORK 4096
/* the packed view: mask, release masks and rows (column by column), closing, floor, used */
#define MC_PACKED (MC_ROWS + 2 * MC_ROWS * MC_MAX_FLOOR + 2 * MC_ROWS + MC_MAX_FLOOR)

/* the tolerances of symbolic.contacts and symbolic.seven_link */
#define MC_RELEASE_TOLERANCE 1e-8
#define MC_IMPACT_TOLERANCE 1e-9
#define MC_GAP_TOLERANCE 1e-9
#define MC_CONTACT_SPEED 1e-3
/* rates beyond any walker's [rad/s, m/s]: a run past them has diverged (symbolic.seven_link.MAX_RATE) */
#define MC_MAX_RATE 1e4

/* where a compiled step's flat end holds q, qd, the release rates, forces, torques and each
 * release set's forces */
#define MC_END_Q 0
#define MC_END_QD 9
#define MC_END_GAPS 27
#define MC_END_RATES (MC_END_GAPS + MC_ROWS)
#define MC_END_FORCES (MC_END_RATES + MC_MAX_FLOOR)
#define MC_END_U (MC_END_FORCES + MC_ROWS)
#define MC_END_RELEASE_FORCES (MC_END_U + 3)

enum {
    MC_HIP,
    MC_KNEE_STOP_1,
    MC_KNEE_STOP_2,
    MC_KNEE_LATCH_1,
    MC_KNEE_LATCH_2,
    MC_HEEL_1,
    MC_TOE_1,
    MC_HEEL_2,
    MC_TOE_2,
    MC_FLEXION_1,
    MC_FLEXION_2
};

/* return codes: failures are typed, never a NaN state */
enum { MC_OK = 0, MC_ERROR = 1, MC_SINGULAR = 2, MC_TOO_MANY = 3, MC_NO_ADMISSIBLE_SET = 4, MC_DIVERGED = 5,
       MC_TOO_MANY_EVENTS = 6, MC_NO_SECTION = 7 };

typedef struct {
    double M[MC_N * MC_N];
    double f[MC_N];
    double J[MC_ROWS * MC_N];
    double Jdqd[MC_ROWS];
    double phi[MC_ROWS];
    double energy;
    double rolled[4];
} MC_Terms;

typedef struct {
    double packed[MC_PACKED]; /* symbolic.seven_link.ModeView.packed */
    int exact[1 + MC_MAX_FLOOR];
    int floor[MC_MAX_FLOOR]; /* the active unilateral constraints, in order */
    int n_floor;
} MC_View;

typedef struct {
    double qd[MC_N];
    int active[MC_N_CONSTRAINTS];
    int n_active;
    int released[MC_N_CONSTRAINTS];
    int n_released;
    double impulse[MC_ROWS]; /* stacked by the rows of `active` */
} MC_Impact;

/* contacts.friction_impact's result: `slide` the kept contacts' slide signs (0 sticking) */
typedef struct {
    double qd[MC_N];
    int active[MC_N_CONSTRAINTS];
    int slide[MC_N_CONSTRAINTS];
    int n_active;
    int released[MC_N_CONSTRAINTS];
    int n_released;
    double impulse[MC_ROWS]; /* stacked by the rows of the kept states (a sliding contact's normal row only) */
} MC_FrictionImpact;

void mc_use_numpy_lapack(void *gemm, void *gemv, void *gesv, void *syevd, void *dot, void *gelsd);
int mc_has_numpy_lapack(void);
int mc_section_state(const double *v, double leg_length, double *q, double *qd, double *anchors);
int mc_project(const double *anchors, const int *active, int n, double *q, double *qd, int iterations);
int mc_unilateral(int id);
int mc_normal_row(int id);
int mc_terms(const double *q, const double *qd, const double *u, const double *anchors, MC_Terms *out);
int mc_masks(const MC_Terms *t, const int *active, int n, MC_View *v);
int mc_release_at(const double *end, const int *active, int n, const double *anchors, const MC_View *view, int *kept,
                  int *n_kept);
int mc_impact(const MC_Terms *t, const double *qd_minus, const int *existing, int n_existing, const int *new_, int n_new,
              MC_Impact *out);
void mc_use_numpy_svd(void *gesdd);
int mc_friction_release(const double *q, const double *qd, const double *u, const double *anchors, const int *active,
                        const int *slide, int n, double mu, int *kept, int *kept_slide, int *n_kept);
int mc_friction_impact(const double *q, const double *qd_minus, const double *anchors, const int *existing,
                       int n_existing, const int *new_, int n_new, double mu, MC_FrictionImpact *out);
int mc_make_contacts(const double *q, const double *qd, const int *active, int n, const int *new_, int n_new,
                     const double *anchors, MC_Impact *out, int *impacted, double *loss);

#endif
