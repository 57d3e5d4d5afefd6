/* heli-sym closed-loop driver: the adaptive loop around the generated ROS34PW2 step.
   Step-size control with the embedded order-2 solution (max-norm, err <= 1 accepted),
   landing exactly on the reference's breakpoints, thinned logging, divergence checks. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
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

static int call_step(double t, double h, const double *x, const double *pp, const double *pc,
                     const double *lat1, const double *lat2, const double *pm, const double *atol,
                     double rtol, double *x_new, double *err, double *y) {
  const double **arg = g_arg;
  double **res = g_res;
  arg[0] = &t; arg[1] = &h; arg[2] = x; arg[3] = pp; arg[4] = pc; arg[5] = lat1; arg[6] = lat2;
  arg[7] = pm; arg[8] = atol; arg[9] = &rtol;
  res[0] = x_new; res[1] = err; res[2] = y;
  return heli_step(arg, res, g_iw, g_w, 0);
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
  double t = t0, h = *h_io, err, y[2], h_keep;
  double *x_new;
  int status = HELI_OK, rejected_last = 0, k, hit_break;
  if (ensure_work()) return -1;
  x_new = (double *)malloc(HELI_N_STATE * sizeof(double));
  if (!x_new) return -1;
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
    call_step(t, h, x, pp, pc, lat1, lat2, pm, atol, rtol, x_new, &err, y);
    if (!isfinite(err)) err = 1e10;
    if (err <= 1.0) {
      /* log the state at the start of the accepted step (y was evaluated there) */
      if (*log_n < log_cap && (t >= *log_last + log_dt * (1 - 1e-9) || *log_n == 0)) {
        log_t[*log_n] = t;
        memcpy(log_xp + (size_t)(*log_n) * HELI_N_XP, x, HELI_N_XP * sizeof(double));
        log_y[2 * (*log_n)] = y[0]; log_y[2 * (*log_n) + 1] = y[1];
        (*log_n)++;
        *log_last = t;
      }
      t = hit_break ? target : t + h;
      memcpy(x, x_new, HELI_N_STATE * sizeof(double));
      stats[0] += 1;
      if (stats[2] == 0 || h < stats[2]) stats[2] = h;
      if (h > stats[3]) stats[3] = h;
      if (out_of_bounds(x, bounds)) { status = HELI_DIVERGED; break; }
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
  free(x_new);
  return status;
}
