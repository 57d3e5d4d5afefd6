/* heli-sym closed-loop driver: adaptive ROS34PW2 integration of the generated closed loop.
   Part of the generated sources; see heli_sym/codegen/ and docs/integration.md.

   Reentrant: everything an integration keeps between calls lives in a heli_work made by
   heli_work_new, passed to every call and freed by heli_work_free. Two threads may run at once
   with a heli_work each; two libraries of different network specifications may be loaded in
   one process. The sizes (HELI_N_STATE, HELI_N1, HELI_D1, ...) are in closed_loop.h. */
#ifndef HELI_DRIVER_H
#define HELI_DRIVER_H

#define HELI_OK 0          /* reached t_end */
#define HELI_DIVERGED 1    /* a state became NaN/inf or left its bound */
#define HELI_STEP_FAIL 2   /* step size underflow or step budget exhausted */
/* a negative status: out of memory (heli_work_new failed or was not called) */

/* The driver's state: work areas of the generated functions, the weights in their blocked
   layout, the Kronecker factors and contractions of a step (opaque). */
typedef struct heli_work heli_work;

/* The numeric inputs of the generated closed loop (all read-only, sizes in closed_loop.h). */
typedef struct {
  const double *pp;    /* true plant parameters, HELI_N_PP (order heli_sym.model.plant.PARAMETERS) */
  const double *pc;    /* controller scalars, HELI_N_PC (order heli_sym.control.vectors.CTRL) */
  const double *lat1;  /* network 1's lattice, HELI_D1 x 3 column-major: lo, spacing, Gaussian length */
  const double *lat2;  /* network 2's lattice, HELI_D2 x 3 */
  const double *pm;    /* the model-based controller's nominal plant, HELI_N_PP */
} heli_params;

/* How heli_advance integrates. */
typedef struct {
  const double *atol;  /* absolute tolerance per state, HELI_N_STATE */
  double rtol;         /* relative tolerance on the plant states */
  double h_max;        /* largest step (s) */
  double h_restart;    /* step after a breakpoint of the reference (s) */
  const double *breaks; /* times (s) to land on exactly, n_breaks of them */
  int n_breaks;
  const double *bounds; /* divergence bounds on |q1| (m), |q2| (rad), |q3'| (rad/s) */
  long long max_steps; /* accepted steps allowed, counted in stats->accepted */
} heli_control;

/* The thinned log heli_advance fills: the state at the start of an accepted step, at least
   dt apart; n counts the filled rows (set it to 0 before a call) up to cap. */
typedef struct {
  double dt;           /* thinning interval (s) */
  double last;         /* time of the last logged sample (in and out) */
  int cap, n;
  double *t;           /* cap times (s) */
  double *xp;          /* cap x HELI_N_XP plant states, row after row */
  double *y;           /* cap x 2 network outputs W1^T S1, W2^T S2 */
} heli_log;

/* Counters, accumulated over calls (the caller zeroes them once); six doubles, in this order. */
typedef struct {
  double accepted;     /* accepted steps */
  double rejected;     /* rejected steps */
  double h_min;        /* smallest accepted step (s), 0 before the first */
  double h_max;        /* largest accepted step (s) */
  double t;            /* time reached (s) */
  double detail;       /* why HELI_STEP_FAIL: 1 step size underflow, 2 step budget */
} heli_stats;

heli_work *heli_work_new(void);
void heli_work_free(heli_work *w);

/* Integrate x (HELI_N_STATE: xp, then W1 and W2 in node order, first input slowest) from t0 to
   t_end in place; *h_io is the first step size in and the next one out. */
int heli_advance(heli_work *w, const heli_params *p, const heli_control *c, double t0, double t_end, double *x,
                 double *h_io, heli_log *log, heli_stats *stats);

/* The full right-hand side xdot (HELI_N_STATE) and the network outputs y (2) at (t, x). */
int heli_rhs_eval(heli_work *w, const heli_params *p, double t, const double *x, double *xdot, double *y);

/* The logged signals (HELI_N_AUX each) of n logged samples t[n], xp[n][HELI_N_XP], y[n][2]. */
int heli_aux_series(heli_work *w, const heli_params *p, int n, const double *t, const double *xp, const double *y,
                    double *aux);

/* One step of size h from (t, x) whatever its error (for tests): x_new, the scaled error, y at t. */
int heli_step_full(heli_work *w, const heli_params *p, double t, double h, const double *x, const double *atol,
                   double rtol, double *x_new, double *err, double *y);

/* The sizes the library was generated with: HELI_N_STATE, HELI_N_XP, HELI_N1, HELI_N2, HELI_D1,
   HELI_D2, HELI_N_PP, HELI_N_PC, HELI_N_AUX, HELI_N_REF (10 values). */
void heli_sizes(long long *out);
long long heli_n_state(void);
/* the network specification's tag (heli_sym NetworkSpec.tag) */
const char *heli_spec_tag(void);

/* for tests: W^T (A (x) B) for network n (0, 1) by the generated contraction kernel */
double heli_contract_net(heli_work *w, int n, const double *W, const double *A, const double *B);

/* for tests: the Gaussians of network n (0, 1) at z by the generated kernel (HELI_NPHI<n>) */
int heli_gauss_net(heli_work *w, int n, const double *z, const double *lat, double *phi);

/* for tests: the switching value v of network n at z by the generated kernel, rr = (r1, r2) */
double heli_switch_net(heli_work *w, int n, const double *z, const double *lat, const double *rr);

/* for tests: the Kronecker factors A, B (S = A (x) B) of network n from its Gaussians phi */
int heli_factors_net(heli_work *w, int n, const double *phi, double *A, double *B);

/* for tests: [0] how often the driver formed stage 0's reference itself (heli_ref: at the
   start of an integration and after a landing on a breakpoint), [1] how often it contracted
   the weights in a pass of their own (at the start and for each retry), [2] how often the
   weights' error needed a scan of W (where the decay term's bound matters), since w was made */
void heli_driver_counts(const heli_work *w, long long *out);

/* for tests: max over the nodes of |sum_k c[6+k] A[o,k] B[i,k]| as the driver finds it */
double heli_eps_max(heli_work *w, const double *c, const double *A, const double *B, int no, int ni);

/* for tests: the reference values at the stage times 1..3 of a step of size h from t, as the
   generated step takes them (rs: HELI_N_REF x 3, column-major) */
int heli_stage_refs_net(heli_work *w, const heli_params *p, double t, double h, double *rs);

/* for tests: one attempt as heli_step_full, then the largest relative difference between the
   weights' error Gram it used (from the Gaussians) and that of the factors it formed */
double heli_attempt_gram_check(heli_work *w, const heli_params *p, double t, double h, const double *x,
                               const double *atol, double rtol);

/* for tests: B^T B of network n's four stage factors from their Gaussians (phi: 4 stages of
   HELI_NPHI<n> each), G[10] = g00 g01 g02 g03 g11 g12 g13 g22 g23 g33 */
void heli_bgram_net(int n, const double *phi, double *G);

/* for tests: max over nodes of |c5 W + sum_k c_{6+k} A[:,k] (x) B[:,k]| for network n by the
   driver's full scan of W in its layout (W in node order, A no x 4, B ni x 4 column-major) */
double heli_error_scan_net(heli_work *w, int n, const double *c, const double *A, const double *B, const double *W);
#endif
