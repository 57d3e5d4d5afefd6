// The loop body of a tanh instruction in a lane kernel (lanes.py): tanh x = -m / (2 + m) with
// m = expm1(-2 |x|), relative error a few ulp (near 0 too), the sign of x (and of zero) kept.
// $x: the argument (lane l of a work array); $y: the result; $expm1: expm1.c for m = expm1(a).
const casadi_real x0 = $x, a = -2 * fabs(x0); casadi_real m;
$expm1
$y = x0 == x0 ? copysign(-m / (2 + m), x0) : x0;
