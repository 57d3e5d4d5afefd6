// Body of heli_switch<role>: (z[m], lat[m x 3], rr[2] = (r1, r2)) -> sw.
// $m: the network's inputs (lat's column stride); $table: the per-input table hc_t where the
// centre counts differ (else empty); $hc: input j's (centres - 1) / 2, its half-range in
// spacings; $exp: exp.c for e = exp(g).
/* v = prod_j u(x_j), x_j = (z_j - centre_j) / half-width_j, u of eq. 13 (ClosedLoop.switching_u,
   with 1/d formed once): 1 for |x| <= r1, (r2^2 - x^2) / d exp(a^2) with d = r2^2 - r1^2,
   a = (x^2 - r1^2) / d between, 0 from r2 on; the exponentials in one vectorized loop (a^2 is
   clamped to 1, its range where it is used). */
$table
casadi_real x[$m], u[$m], v = 1;
const casadi_real r1 = rr[0], r2 = rr[1], id = 1 / (r2 * r2 - r1 * r1);
casadi_int j;
for (j = 0; j < $m; ++j) {
  const casadi_real half = lat[j + $m] * $hc;
  x[j] = (z[j] - (lat[j] + half)) / half;
}
#pragma omp simd
for (j = 0; j < $m; ++j) {
  const casadi_real xj = x[j], ax = xj < 0 ? -xj : xj, a = (xj * xj - r1 * r1) * id;
  const casadi_real g = a * a < 1.0 ? a * a : 1.0;
  casadi_real e;
  $exp

  u[j] = ax <= r1 ? 1.0 : (ax < r2 ? (r2 * r2 - xj * xj) * id * e : 0.0);
}
for (j = 0; j < $m; ++j) v *= u[j];
sw[0] = v;
