// Body of heli_gauss<m>: (z[m], lat[m x 3], column-major) -> phi[3m].
// $m: the network's inputs (lat's column stride); $m2, $m3: 2m and 3m; $exp: exp.c for e = exp(x).
/* phi[3 j + k] = exp(-((z_j - c_jk) / w_j)^2), c_jk = lat(j, 0) + k lat(j, 1), w_j = lat(j, 2):
   the arguments first, then exp in one loop that vectorizes (libm's exp is a call per value);
   0 where the argument is below -708 (e^x subnormal, flushed to zero during the integration
   anyway); NaN stays NaN. */
casadi_real a[$m3];
casadi_int i, j, k;
for (j = 0; j < $m; ++j) {
  const casadi_real iw = 1 / lat[j + $m2];
  for (k = 0; k < 3; ++k) {
    const casadi_real u = (z[j] - (lat[j] + k * lat[j + $m])) * iw;
    a[3 * j + k] = -u * u;
  }
}
#pragma omp simd
for (i = 0; i < $m3; ++i) {
  const casadi_real x0 = a[i], x = x0 >= -708.0 ? x0 : -708.0;
  casadi_real e;
  $exp

  phi[i] = x0 >= -708.0 ? e : (x0 == x0 ? 0.0 : x0);
}
