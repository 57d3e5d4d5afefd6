// Body of heli_contract<m>: (wm, fa[no], fb[ni]) -> r = W^T (A (x) B), W in the driver's layout.
// $no, $ni: the sizes of the factors A and B; $st: ni rounded up to 8 (layout.py).
/* r = B^T W_mat A with W_mat $ni x $no in the driver's blocked layout (see layout(): blocks of
   16 rows, the last of 8 where $st is not a multiple of 16, each block's $no columns of its rows
   consecutive): acc = W_mat A block by block, axpys over the rows of a block (the loop
   vectorizes), then r = B . acc (a vectorized reduction: a serial sum of 243 products is a
   chain of 243 dependent additions) */
casadi_real acc[$st], s = 0;
casadi_int i, o, b;
for (b = 0; b < $st; b += 16) {
  const casadi_real *w = wm + b * $no;
  const casadi_int hb = $st - b < 16 ? $st - b : 16;
  casadi_real a[16] = {0};
  for (o = 0; o < $no; ++o) {
    const casadi_real f = fa[o];
    for (i = 0; i < hb; ++i) a[i] += f * w[hb * o + i];
  }
  for (i = 0; i < hb; ++i) acc[b + i] = a[i];
}
#pragma omp simd reduction(+ : s)
for (i = 0; i < $ni; ++i) s += fb[i] * acc[i];
r[0] = s;
