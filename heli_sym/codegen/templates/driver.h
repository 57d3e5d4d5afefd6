/* heli-sym closed-loop driver: adaptive ROS34PW2 integration of the generated closed loop.
   Part of the generated sources; see heli_sym/codegen/ and docs/integration.md. */
#ifndef HELI_DRIVER_H
#define HELI_DRIVER_H

#define HELI_OK 0          /* reached t_end */
#define HELI_DIVERGED 1    /* a state became NaN/inf or left its bound */
#define HELI_STEP_FAIL 2   /* step size underflow or step budget exhausted */

/* stats: [0] accepted steps, [1] rejected steps, [2] smallest accepted step,
          [3] largest accepted step, [4] time reached, [5] failure code detail */
int heli_advance(double t0, double t_end, double *x, double *h_io,
                 const double *pp, const double *pc, const double *lat1, const double *lat2,
                 const double *pm, const double *atol, double rtol, double h_max, double h_restart,
                 const double *breaks, int n_breaks, const double *bounds, long long max_steps,
                 double log_dt, double *log_last, int log_cap, int *log_n,
                 double *log_t, double *log_xp, double *log_y, double *stats);

int heli_rhs_eval(double t, const double *x, const double *pp, const double *pc, const double *lat1,
                  const double *lat2, const double *pm, double *xdot, double *y);

/* the logged signals (HELI_N_AUX each) of n logged samples t[n], xp[n][HELI_N_XP], y[n][2] */
int heli_aux_series(int n, const double *t, const double *xp, const double *y, const double *pp, const double *pc,
                    const double *lat1, const double *lat2, const double *pm, double *aux);

int heli_step_full(double t, double h, const double *x, const double *pp, const double *pc,
                   const double *lat1, const double *lat2, const double *pm, const double *atol,
                   double rtol, double *x_new, double *err, double *y);

long long heli_n_state(void);

/* for tests: W^T (A (x) B) for network n (0, 1) by the generated contraction kernel */
double heli_contract_net(int n, const double *W, const double *A, const double *B);

/* for tests: the Gaussians of network n (0, 1) at z by the generated kernel, phi[3 j + k] */
int heli_gauss_net(int n, const double *z, const double *lat, double *phi);

/* for tests: the switching value v of network n at z by the generated kernel, rr = (r1, r2) */
double heli_switch_net(int n, const double *z, const double *lat, const double *rr);

/* for tests: the Kronecker factors A, B (S = A (x) B) of network n from its Gaussians phi */
int heli_factors_net(int n, const double *phi, double *A, double *B);

/* for tests: [0] how often the driver formed stage 0's reference itself (heli_ref: at the
   start of an integration and after a landing on a breakpoint), [1] how often it contracted
   the weights in a pass of their own (at the start and for each retry), [2] how often the
   weights' error needed a scan of W (where the decay term's bound matters), since loaded */
void heli_driver_counts(long long *out);

/* for tests: max over the nodes of |sum_k c[6+k] A[o,k] B[i,k]| as the driver finds it */
double heli_eps_max(const double *c, const double *A, const double *B, int no, int ni);

/* for tests: the reference values at the stage times 1..3 of a step of size h from t, as the
   generated step takes them (rs: 6 x 3, column-major) */
int heli_stage_refs_net(double t, double h, const double *pc, const double *lat1, const double *lat2, double *rs);

/* for tests: one attempt as heli_step_full, then the largest relative difference between the
   weights' error Gram it used (from the Gaussians) and that of the factors it formed */
double heli_attempt_gram_check(double t, double h, const double *x, const double *pp, const double *pc,
                               const double *lat1, const double *lat2, const double *pm, const double *atol,
                               double rtol);

/* for tests: B^T B of network n's four stage factors from their Gaussians (phi: 4 stages of 3
   per input, stage after stage), G[10] = g00 g01 g02 g03 g11 g12 g13 g22 g23 g33 */
void heli_bgram_net(int n, const double *phi, double *G);

/* for tests: max over nodes of |c5 W + sum_k c_{6+k} A[:,k] (x) B[:,k]| for network n by the
   driver's full scan of W in its layout (W in node order, A no x 4, B ni x 4 column-major) */
double heli_error_scan_net(int n, const double *c, const double *A, const double *B, const double *W);
#endif
