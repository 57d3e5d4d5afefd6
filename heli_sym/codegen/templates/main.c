/* heli-sym scenario runner: integrates the closed loop for the configuration in scenario.h
   and writes CSV (t, q1, q2, q3, dq1, dq2, dq3, xf, y1, y2) to stdout or the file given.
   Usage: ./heli_sim [t_final] [out.csv]. Exit status: that of heli_advance (0 ok, 1 diverged,
   2 step size underflow or step budget), 1 if out of memory or the file cannot be written,
   64 for bad arguments. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "closed_loop.h"
#include "driver.h"
#include "scenario.h"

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
  double h = SCN_H0, log_last = -1e300, stats[6] = {0, 0, 0, 0, 0, 0};
  int cap = (int)(t_final / SCN_LOG_DT) + 16, n = 0, i, j, status;
  double *lt = malloc(cap * sizeof(double)), *lx = malloc((size_t)cap * HELI_N_XP * sizeof(double));
  double *ly = malloc((size_t)cap * 2 * sizeof(double));
  if (!x || !atol || !lt || !lx || !ly) { fprintf(stderr, "heli_sim: out of memory\n"); return 1; }
  if (argc > 2 && !(out = fopen(argv[2], "w"))) { fprintf(stderr, "heli_sim: cannot write %s\n", argv[2]); return 1; }
  for (i = 0; i < HELI_N_XP; i++) x[i] = scn_x0[i];
  for (i = 0; i < HELI_N_STATE; i++) atol[i] = i < HELI_N_XP ? SCN_ATOL : SCN_ATOL_W;
  atol[3] = atol[4] = SCN_ATOL_DQ;
  status = heli_advance(0.0, t_final, x, &h, scn_pp, scn_pc, scn_lat1, scn_lat2, scn_pm, atol, SCN_RTOL,
                        SCN_H_MAX, SCN_H0, scn_breaks, SCN_N_BREAKS, scn_bounds, SCN_MAX_STEPS,
                        SCN_LOG_DT, &log_last, cap, &n, lt, lx, ly, stats);
  fprintf(out, "t,q1,q2,q3,dq1,dq2,dq3,xf,y1,y2\n");
  for (i = 0; i < n; i++) {
    fprintf(out, "%.17g", lt[i]);
    for (j = 0; j < HELI_N_XP; j++) fprintf(out, ",%.17g", lx[(size_t)i * HELI_N_XP + j]);
    fprintf(out, ",%.17g,%.17g\n", ly[2 * i], ly[2 * i + 1]);
  }
  fprintf(stderr, "heli_sim: status %d, t %.6g, %g steps, %g rejected\n", status, stats[4], stats[0], stats[1]);
  if (out != stdout) fclose(out);
  return status;
}
