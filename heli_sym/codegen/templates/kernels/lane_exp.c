// The loop body of an exp instruction in a lane kernel (lanes.py): y = exp(x), finite up to
// 709.78, 0 below -708, inf above, NaN stays NaN.
// $x: the argument (lane l of a work array); $y: the result; $max: the largest x with exp(x)
// finite; $exp: exp_wide.c for e = exp(x clamped).
const casadi_real x0 = $x; casadi_real e;
$exp
$y = x0 >= -708.0 ? (x0 <= $max ? e : (x0 == x0 ? HUGE_VAL : x0)) : (x0 == x0 ? 0.0 : x0);
