/* heli-sym sampled-data closed loop (heli_sampled.h): the embedded controller sampled every
   heli_ctrl_period(s) seconds, its inputs held on the plant between samples.
   heli_sym/embedded/templates/sampled.c. C99, no heap, no static mutable state, libm only. */
#include <math.h>
#include <string.h>

#include "heli_ctrl.h"
#include "heli_plant.h"
#include "heli_sampled.h"

void heli_sampled_sizes(long long out[4]) {
  out[0] = (long long)sizeof(heli_ctrl_state);
  out[1] = HELI_CTRL_N1;
  out[2] = HELI_CTRL_N2;
  out[3] = HELI_N_AUX;
}

/* 1 if the plant state is not finite or outside its bounds */
static int outside(const double x[6], const double bounds[3]) {
  int i;
  for (i = 0; i < 6; i++)
    if (!isfinite(x[i])) return 1;
  return fabs(x[0]) > bounds[0] || fabs(x[1]) > bounds[1] || fabs(x[5]) > bounds[2];
}

int heli_sampled_run(heli_ctrl_state *s, double x[6], long long k0, long long n_samples, int n_sub,
                     const double *p, double d_printed, const double bounds[3], long long log_every,
                     long long log_cap, double *log_t, double *log_xp, double *log_aux, long long counts[2]) {
  const double T = heli_ctrl_period(s);
  long long k, rows = 0;
  double tau[2];
  int i, status = 0;
  counts[0] = counts[1] = 0;
  for (k = 0; k < n_samples; k++) {
    const long long kk = k0 + k;
    const double xf = heli_ctrl_filter_state(s);
    if (outside(x, bounds) || heli_ctrl_step(s, x, NULL, tau) != 0) {
      status = 1;
      break;
    }
    if (log_every > 0 && kk % log_every == 0 && rows < log_cap) {
      log_t[rows] = (double)kk * T;
      for (i = 0; i < 6; i++) log_xp[HELI_SAMPLED_NXP * rows + i] = x[i];
      log_xp[HELI_SAMPLED_NXP * rows + 6] = xf;
      heli_ctrl_aux(s, log_aux + (long long)HELI_N_AUX * rows);
      rows++;
    }
    heli_plant_hold(p, d_printed, x, tau, T, n_sub);
    counts[0] = k + 1;
  }
  if (status == 0 && outside(x, bounds)) status = 1;
  counts[1] = rows;
  return status;
}

int heli_sampled_peek(const heli_ctrl_state *s, heli_ctrl_state *scratch, const double x[6], double *xf,
                      double *aux, double *w1, double *w2) {
  double tau[2];
  int status;
  memcpy(scratch, s, sizeof *scratch);
  *xf = heli_ctrl_filter_state(scratch);
  status = heli_ctrl_step(scratch, x, NULL, tau);
  if (status == 0) heli_ctrl_aux(scratch, aux);
  if (w1) memcpy(w1, heli_ctrl_weights(scratch, 0), HELI_CTRL_N1 * sizeof(double));
  if (w2) memcpy(w2, heli_ctrl_weights(scratch, 1), HELI_CTRL_N2 * sizeof(double));
  return status;
}
