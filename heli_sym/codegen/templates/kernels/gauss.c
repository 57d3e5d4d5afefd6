// Body of heli_gauss<role>: (z[m], lat[m x 3], column-major) -> phi[nphi].
// $m: the network's inputs (lat's column stride); $m2: 2m; $nphi: the sum of the centre counts;
// $table: the per-input tables nc_t, off_t where the centre counts differ (else empty);
// $nc, $off: input j's centre count and its first Gaussian's index in phi; $exp: exp.c for e = exp(x).
/* phi[off_j + k] = exp(-((z_j - c_jk) / w_j)^2), c_jk = lat(j, 0) + k lat(j, 1), w_j = lat(j, 2):
   the arguments first, then exp in one loop that vectorizes (libm's exp is a call per value);
   0 where the argument is below -708 (e^x subnormal, flushed to zero during the integration
   anyway); NaN stays NaN. */
$table
casadi_real a[$nphi];
casadi_int i, j, k;
for (j = 0; j < $m; ++j) {
  const casadi_real iw = 1 / lat[j + $m2];
  for (k = 0; k < $nc; ++k) {
    const casadi_real u = (z[j] - (lat[j] + k * lat[j + $m])) * iw;
    a[$off + k] = -u * u;
  }
}
#pragma omp simd
for (i = 0; i < $nphi; ++i) {
  const casadi_real x0 = a[i], x = x0 >= -708.0 ? x0 : -708.0;
  casadi_real e;
  $exp

  phi[i] = x0 >= -708.0 ? e : (x0 == x0 ? 0.0 : x0);
}
