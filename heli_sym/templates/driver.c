/* heli-sym closed-loop driver: the adaptive loop around the generated ROS34PW2 step.
   Step-size control with the embedded order-2 solution (max-norm, err <= 1 accepted),
   landing exactly on the reference's breakpoints, thinned logging, divergence checks. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__)
#include <xmmintrin.h>
/* Flush subnormals to zero inside the integration: products of tiny Gaussians (exp(-x^2)
   far from a centre) otherwise become subnormal numbers that cost ~100x per operation.
   The caller's floating-point mode is restored on return. */
#define HELI_FTZ_ON(saved) do { saved = _mm_getcsr(); _mm_setcsr(saved | 0x8040); } while (0)
#define HELI_FTZ_OFF(saved) _mm_setcsr(saved)
#else
#define HELI_FTZ_ON(saved) do { saved = 0; } while (0)
#define HELI_FTZ_OFF(saved) do { (void)saved; } while (0)
#endif
#include "closed_loop.h"
#include "driver.h"

static double *g_w = NULL;
static casadi_int *g_iw = NULL;
static const double **g_arg = NULL;
static double **g_res = NULL;
static size_t g_nw = 0, g_niw = 0;

static int ensure_work(void) {
  /* one work area large enough for every generated function (arg/res are scratch too) */
  casadi_int a, r, i, w;
  size_t need_w = 0, need_iw = 0, need_arg = 0, need_res = 0;
  int (*work[3])(casadi_int *, casadi_int *, casadi_int *, casadi_int *) = {heli_step_work, heli_rhs_work, heli_aux_work};
  int k;
  if (g_w) return 0;
  for (k = 0; k < 3; k++) {
    work[k](&a, &r, &i, &w);
    if ((size_t)a > need_arg) need_arg = (size_t)a;
    if ((size_t)r > need_res) need_res = (size_t)r;
    if ((size_t)i > need_iw) need_iw = (size_t)i;
    if ((size_t)w > need_w) need_w = (size_t)w;
  }
  g_w = (double *)malloc((need_w + 1) * sizeof(double));
  g_iw = (casadi_int *)malloc((need_iw + 1) * sizeof(casadi_int));
  g_arg = (const double **)malloc((need_arg + 1) * sizeof(double *));
  g_res = (double **)malloc((need_res + 1) * sizeof(double *));
  g_nw = need_w; g_niw = need_iw;
  return (g_w && g_iw && g_arg && g_res) ? 0 : -1;
}

long long heli_n_state(void) { return HELI_N_STATE; }

/* x_new = c0 W + sum_k c_k A[o,k] B[i,k] and its error estimate over the nodes of one
   network (node = i + o * ni, W as a column-major ni x no matrix), in one pass; returns
   max(m, max over nodes of |error| / (atol + rtol * max(|W|, |W_new|))), NaN if an error is NaN.
   Only the step's overall max matters, so m starts at the plant's ratio and a row's ratios are
   divided out only if |error| > m * atmin somewhere in it (atmin, the smallest atol of the
   network, bounds every denominator from below, so no row that matters is skipped): the hot
   loop is multiply-compare on W, B and W_new only, with no division and no floating-point
   reduction, and vectorizes. */
static double weight_update(const double *W, double *Wn, const double *atol, double atmin, double rtol,
                            const double *c, const double *A, const double *B, int no, int ni, double m) {
  int o, i, k;
  for (o = 0; o < no; o++) {
    double a[4], b[4];
    const double *w = W + (size_t)o * ni, *at = atol + (size_t)o * ni;
    double *wn = Wn + (size_t)o * ni;
    int over = 0;
    for (k = 0; k < 4; k++) { a[k] = c[1 + k] * A[o + k * no]; b[k] = c[6 + k] * A[o + k * no]; }
    for (i = 0; i < ni; i++) {
      double v = c[0] * w[i] + a[0] * B[i] + a[1] * B[i + ni] + a[2] * B[i + 2 * ni] + a[3] * B[i + 3 * ni];
      double e = c[5] * w[i] + b[0] * B[i] + b[1] * B[i + ni] + b[2] * B[i + 2 * ni] + b[3] * B[i + 3 * ni];
      wn[i] = v;
      /* a conservative filter: atol <= the true denominator; NaN counts as over */
      over |= !(fabs(e) <= m * atmin);
    }
    if (!over) continue;
    for (i = 0; i < ni; i++) {
      double e = c[5] * w[i] + b[0] * B[i] + b[1] * B[i + ni] + b[2] * B[i + 2 * ni] + b[3] * B[i + 3 * ni];
      double aw = fabs(w[i]), av = fabs(wn[i]);
      double r = fabs(e) / (at[i] + rtol * 0.5 * (aw + av + fabs(aw - av)));
      if (r != r) return r;   /* the step is rejected; the rest of Wn does not matter */
      if (r > m) m = r;
    }
  }
  return m;
}

static double min_of(const double *a, int n) {
  double m = a[0];
  int i;
  for (i = 1; i < n; i++) m = a[i] < m ? a[i] : m;
  return m;
}

/* One ROS34PW2 step: the generated plant/coefficient part, then the fused weight update;
   atmin[2] are the smallest absolute tolerances of the two networks' weights. */
static int step_core(double t, double h, const double *x, const double *pp, const double *pc,
                     const double *lat1, const double *lat2, const double *pm, const double *atol,
                     const double *atmin, double rtol, double *x_new, double *err, double *y) {
  static double c1[10], A1[HELI_NO1 * 4], B1[HELI_NI1 * 4], c2[10], A2[HELI_NO2 * 4], B2[HELI_NI2 * 4];
  double e1, e2;
  int rc;
  if (ensure_work()) return -1;
  g_arg[0] = &t; g_arg[1] = &h; g_arg[2] = x; g_arg[3] = pp; g_arg[4] = pc; g_arg[5] = lat1;
  g_arg[6] = lat2; g_arg[7] = pm; g_arg[8] = atol; g_arg[9] = &rtol;
  g_res[0] = x_new; g_res[1] = err; g_res[2] = y; g_res[3] = c1; g_res[4] = A1; g_res[5] = B1;
  g_res[6] = c2; g_res[7] = A2; g_res[8] = B2;
  rc = heli_step(g_arg, g_res, g_iw, g_w, 0);
  if (rc) return rc;
  e1 = weight_update(x + HELI_N_XP, x_new + HELI_N_XP, atol + HELI_N_XP, atmin[0], rtol, c1, A1, B1,
                     HELI_NO1, HELI_NI1, *err);
  if (e1 != e1) { *err = e1; return 0; }  /* NaN: rejected */
  e2 = weight_update(x + HELI_N_XP + HELI_N1, x_new + HELI_N_XP + HELI_N1, atol + HELI_N_XP + HELI_N1, atmin[1],
                     rtol, c2, A2, B2, HELI_NO2, HELI_NI2, e1);
  *err = e2;
  return 0;
}

static void weight_atmin(const double *atol, double *atmin) {
  atmin[0] = min_of(atol + HELI_N_XP, HELI_N1);
  atmin[1] = min_of(atol + HELI_N_XP + HELI_N1, HELI_N2);
}

int heli_step_full(double t, double h, const double *x, const double *pp, const double *pc,
                   const double *lat1, const double *lat2, const double *pm, const double *atol,
                   double rtol, double *x_new, double *err, double *y) {
  double atmin[2];
  weight_atmin(atol, atmin);
  return step_core(t, h, x, pp, pc, lat1, lat2, pm, atol, atmin, rtol, x_new, err, y);
}

int heli_rhs_eval(double t, const double *x, const double *pp, const double *pc, const double *lat1,
                  const double *lat2, const double *pm, double *xdot, double *y) {
  if (ensure_work()) return -1;
  g_arg[0] = &t; g_arg[1] = x; g_arg[2] = pp; g_arg[3] = pc; g_arg[4] = lat1; g_arg[5] = lat2; g_arg[6] = pm;
  g_res[0] = xdot; g_res[1] = y;
  return heli_rhs(g_arg, g_res, g_iw, g_w, 0);
}

int heli_aux_eval(double t, const double *x, const double *pp, const double *pc, const double *lat1,
                  const double *lat2, const double *pm, double *aux) {
  if (ensure_work()) return -1;
  g_arg[0] = &t; g_arg[1] = x; g_arg[2] = pp; g_arg[3] = pc; g_arg[4] = lat1; g_arg[5] = lat2; g_arg[6] = pm;
  g_res[0] = aux;
  return heli_aux(g_arg, g_res, g_iw, g_w, 0);
}

static int out_of_bounds(const double *x, const double *bounds) {
  int i;
  for (i = 0; i < HELI_N_XP; i++) if (!isfinite(x[i])) return 1;
  if (fabs(x[0]) > bounds[0] || fabs(x[1]) > bounds[1] || fabs(x[5]) > bounds[2]) return 1;
  return 0;
}

int heli_advance(double t0, double t_end, double *x, double *h_io,
                 const double *pp, const double *pc, const double *lat1, const double *lat2,
                 const double *pm, const double *atol, double rtol, double h_max, double h_restart,
                 const double *breaks, int n_breaks, const double *bounds, long long max_steps,
                 double log_dt, double *log_last, int log_cap, int *log_n,
                 double *log_t, double *log_xp, double *log_y, double *stats) {
  double t = t0, h = *h_io, err, y[2], h_keep, atmin[2];
  double *x_new, *x_cur = x, *tmp;
  int status = HELI_OK, rejected_last = 0, k, hit_break;
  unsigned int fpmode;
  if (ensure_work()) return -1;
  x_new = (double *)malloc(HELI_N_STATE * sizeof(double));
  if (!x_new) return -1;
  HELI_FTZ_ON(fpmode);
  weight_atmin(atol, atmin);
  for (k = 0; k < n_breaks; k++)
    if (fabs(t0 - breaks[k]) <= 1e-12 * (1 + fabs(t0)) && h > h_restart) h = h_restart;
  while (t < t_end) {
    double target = t_end;
    if ((long long)stats[0] >= max_steps) { status = HELI_STEP_FAIL; stats[5] = 2; break; }
    for (k = 0; k < n_breaks; k++)
      if (breaks[k] > t * (1 + 1e-15) + 1e-15 && breaks[k] < target) target = breaks[k];
    if (h > h_max) h = h_max;
    h_keep = h;
    hit_break = 0;
    if (t + h >= target - 1e-13 * fabs(target)) { h = target - t; hit_break = 1; }
    else if (t + 2 * h > target) h = 0.5 * (target - t);
    step_core(t, h, x_cur, pp, pc, lat1, lat2, pm, atol, atmin, rtol, x_new, &err, y);
    if (!isfinite(err)) err = 1e10;
    if (err <= 1.0) {
      /* log the state at the start of the accepted step (y was evaluated there) */
      if (*log_n < log_cap && (t >= *log_last + log_dt * (1 - 1e-9) || *log_n == 0)) {
        log_t[*log_n] = t;
        memcpy(log_xp + (size_t)(*log_n) * HELI_N_XP, x_cur, HELI_N_XP * sizeof(double));
        log_y[2 * (*log_n)] = y[0]; log_y[2 * (*log_n) + 1] = y[1];
        (*log_n)++;
        *log_last = t;
      }
      t = hit_break ? target : t + h;
      tmp = x_cur; x_cur = x_new; x_new = tmp;  /* swap buffers instead of copying 21,877 states */
      stats[0] += 1;
      if (stats[2] == 0 || h < stats[2]) stats[2] = h;
      if (h > stats[3]) stats[3] = h;
      if (out_of_bounds(x_cur, bounds)) { status = HELI_DIVERGED; break; }
      {
        /* elementary controller, exponent 1/(embedded order + 1); a predictive (Gustafsson)
           controller and smaller safety factors were measured: more work here, because the
           error estimate is noisy along the 1030 rad/s azimuth ripple */
        double e = err > 1e-10 ? err : 1e-10;
        double quot = pow(e, 1.0 / 3.0) / 0.9, hn = hit_break ? (h_keep > h ? h_keep : h) : h;
        if (quot < 0.2) quot = 0.2;       /* grow at most 5x */
        if (quot > 10.0) quot = 10.0;
        if (rejected_last && quot < 1.0) quot = 1.0;
        h = hn / quot;
      }
      rejected_last = 0;
      /* the reference is not smooth at a breakpoint: restart with a small step */
      if (hit_break && target < t_end && h > h_restart) h = h_restart;
    } else {
      double fac = 0.9 * pow(err, -1.0 / 3.0);
      if (fac < 0.1) fac = 0.1;
      h = h * fac;
      stats[1] += 1;
      rejected_last = 1;
      if (h < 1e-14 * (1 + fabs(t))) {
        status = (err >= 1e10) ? HELI_DIVERGED : HELI_STEP_FAIL;
        stats[5] = 1;
        break;
      }
    }
  }
  stats[4] = t;
  *h_io = h;
  if (x_cur != x) { memcpy(x, x_cur, HELI_N_STATE * sizeof(double)); x_new = x_cur; }
  free(x_new);
  HELI_FTZ_OFF(fpmode);
  return status;
}
