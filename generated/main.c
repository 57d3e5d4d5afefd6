/* heli-sym scenario runner: integrates the closed loop for the configuration in scenario.h
   and streams CSV to stdout or the file given, in constant memory.
   Usage: ./heli_sim [t_final] [out.csv]

   It calls heli_advance over spans of SCN_SPAN s (simulation.weight_log_dt, 1 s by default:
   the times the Python run lands on too) with a log buffer of fixed size, writes each span's
   rows as it ends (fflush after each span), and ends on a row at exactly t_final.

   Columns (a header line names them), SI units:
     t             time (s)
     q1, q2, q3    altitude (m), yaw (rad), rotor angle (rad)
     dq1, dq2, dq3 their rates (m/s, rad/s, rad/s)
     xf            state of the derivative filter of q3'' (rad/s)
     y1, y2        network outputs W1^T S1, W2^T S2 (1)
   Rows: the state at the start of accepted steps, at most one per SCN_LOG_DT s (so a row can
   fall closer to the previous one at a span's start), then a final row with the end state at
   t_final (or where the run stopped), its y1, y2 evaluated at that state by heli_rhs_eval.
   These are the samples t, q, dq, filter_state, nn1, nn2 of heli-sym simulate's results.h5.

   Exit status: that of heli_advance (0 ok, 1 diverged, 2 step size underflow or step budget
   exhausted: SCN_MAX_STEPS_PER_S steps per simulated second plus 1000, if positive), 1 if out
   of memory or the file cannot be written, 64 for bad arguments. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "closed_loop.h"
#include "driver.h"
#include "scenario.h"

static int write_row(FILE *out, double t, const double *xp, const double *y) {
  int j;
  fprintf(out, "%.17g", t);
  for (j = 0; j < HELI_N_XP; j++) fprintf(out, ",%.17g", xp[j]);
  return fprintf(out, ",%.17g,%.17g\n", y[0], y[1]) < 0;
}

int main(int argc, char **argv) {
  double t_final = SCN_T_FINAL;
  FILE *out = stdout;
  if (argc > 1) {
    char *end;
    t_final = strtod(argv[1], &end);
    if (end == argv[1] || *end || !(t_final > 0) || !isfinite(t_final) || argc > 3) {
      fprintf(stderr, "heli_sim: usage: %s [t_final in s, > 0] [out.csv]\n", argv[0]);
      return 64;
    }
  }
  double *x = calloc(HELI_N_STATE, sizeof(double)), *atol = malloc(HELI_N_STATE * sizeof(double));
  double *xdot = malloc(HELI_N_STATE * sizeof(double));
  double h = SCN_H0, t_row = -1e300, yf[2];
  heli_stats stats = {0, 0, 0, 0, 0, 0};
  const heli_params par = {scn_pp, scn_pc, scn_lat1, scn_lat2, scn_pm};
  heli_control ctl;
  heli_log log;
  heli_work *w = heli_work_new();
  const int cap = (int)(SCN_SPAN / SCN_LOG_DT) + 16;  /* rows of one span */
  int n, i, status = 0, bad = 0;
  long long k;
  double *lt = malloc(cap * sizeof(double)), *lx = malloc((size_t)cap * HELI_N_XP * sizeof(double));
  double *ly = malloc((size_t)cap * 2 * sizeof(double));
  if (!x || !atol || !xdot || !lt || !lx || !ly || !w) { fprintf(stderr, "heli_sim: out of memory\n"); return 1; }
  if (argc > 2 && !(out = fopen(argv[2], "w"))) { fprintf(stderr, "heli_sim: cannot write %s\n", argv[2]); return 1; }
  for (i = 0; i < HELI_N_XP; i++) x[i] = scn_x0[i];
  for (i = 0; i < HELI_N_STATE; i++) atol[i] = i < HELI_N_XP ? SCN_ATOL : SCN_ATOL_W;
  atol[3] = atol[4] = SCN_ATOL_DQ;
  ctl.atol = atol; ctl.rtol = SCN_RTOL; ctl.h_max = SCN_H_MAX; ctl.h_restart = SCN_H0;
  ctl.breaks = scn_breaks; ctl.n_breaks = SCN_N_BREAKS; ctl.bounds = scn_bounds;
  log.dt = SCN_LOG_DT; log.last = -1e300; log.cap = cap; log.t = lt; log.xp = lx; log.y = ly;
  bad |= fprintf(out, "t,q1,q2,q3,dq1,dq2,dq3,xf,y1,y2\n") < 0;
  for (k = 0; status == 0 && !bad && k * SCN_SPAN < t_final; k++) {
    const double a = k * SCN_SPAN, b = (k + 1) * SCN_SPAN < t_final ? (k + 1) * SCN_SPAN : t_final;
    const long long budget = SCN_MAX_STEPS_PER_S > 0 ? (long long)ceil(SCN_MAX_STEPS_PER_S * b) + 1000 : LLONG_MAX;
    ctl.max_steps = budget;
    log.n = 0;
    status = heli_advance(w, &par, &ctl, a, b, x, &h, &log, &stats);
    n = log.n;
    if (status < 0) { fprintf(stderr, "heli_sim: out of memory\n"); return 1; }
    for (i = 0; i < n && !bad; i++) bad |= write_row(out, lt[i], lx + (size_t)i * HELI_N_XP, ly + 2 * i);
    if (n) t_row = lt[n - 1];
    bad |= fflush(out) != 0;
  }
  /* the end state: at t_final, or where the run stopped if its plant state is finite */
  for (i = 0; i < HELI_N_XP && isfinite(x[i]); i++) ;
  if (!bad && (status == 0 || (i == HELI_N_XP && stats.t > t_row))) {
    if (heli_rhs_eval(w, &par, status == 0 ? t_final : stats.t, x, xdot, yf)) yf[0] = yf[1] = NAN;
    bad |= write_row(out, status == 0 ? t_final : stats.t, x, yf);
  }
  heli_work_free(w);
  bad |= fflush(out) != 0 || ferror(out);
  if (out != stdout) bad |= fclose(out) != 0;
  if (bad) { fprintf(stderr, "heli_sim: cannot write %s\n", argc > 2 ? argv[2] : "stdout"); return 1; }
  fprintf(stderr, "heli_sim: status %d, t %.17g, %g steps, %g rejected\n", status,
          status == 0 ? t_final : stats.t, stats.accepted, stats.rejected);
  return status;
}
