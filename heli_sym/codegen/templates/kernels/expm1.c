// A block setting out = expm1(x), x <= 0 (clamped here to -708): as exp.c, and for |x| < ln2 / 2
// (k = 0) the polynomial without its constant term, r (1 + r/2 + ...), so that the lane kernel's
// tanh keeps its relative accuracy near 0.
// $x: the argument, a C expression; $reduce: exp_reduce.c filled with xc; $out: the result's variable.
{
  const casadi_real xc = $x >= -708.0 ? $x : -708.0;
$reduce
  sc.i = ((long long)kd + 1023) << 52;
  $out = kd == 0 ? p * r : (p * r + 1.0) * sc.d - 1.0;
}
