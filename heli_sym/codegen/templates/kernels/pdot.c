// Body of heli_pdot<m>_<j>: (p, phi[3m]) -> r = W^T S at stage j + 1 from W contracted in advance.
// $j: the stage (0..2); $nx, $ni, $st: layout.py's nx, ni, st; $kron: the C that forms E[nx]
// and b[ni] from phi (kernels.kron_c).
/* r = sum_x E[x] (P[($j $nx + x) st : ... + $ni] . b): the stage's W^T S from W contracted over
   the time inputs in advance (driver: precontract, weight_apply), b = the Kronecker factor B
   of the stage's regressor and E = the Gaussians of A's other inputs (one 1 if there are
   none), both formed here from phi; vectorized reductions */
casadi_real s = 0, b[$ni];
casadi_int i, x;
$kron

for (x = 0; x < $nx; ++x) {
  const casadi_real *pj = p + ($j * $nx + x) * $st;
  casadi_real u = 0;
#pragma omp simd reduction(+ : u)
  for (i = 0; i < $ni; ++i) u += pj[i] * b[i];
  s += E[x] * u;
}
r[0] = s;
