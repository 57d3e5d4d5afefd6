// The argument reduction and polynomial shared by exp.c, exp_wide.c and expm1.c (statements,
// not a block: they declare kd, r, p and sc in the block of the includer). e^x for x in
// [-708, 708] (the caller clamps), in C that vectorizes: x = k ln2 + r with |r| <= ln2 / 2
// (Cody-Waite, two-part ln2), e^r by its Taylor polynomial of degree 13 (remainder < 5e-18),
// times 2^k built in the exponent bits (the includer); relative error <= 2 ulp
// (tests/test_controller.py). Leaves k in kd, r, and in p the polynomial but for its last step
// (e^r = p r + 1), which expm1 needs without the 1.
// $x: the argument, a C expression (evaluated twice).
  const casadi_real sh = 6755399441055744.0;                      /* 1.5 2^52 */
  const casadi_real kd = ($x * 1.4426950408889634 + sh) - sh;      /* round(x / ln2) */
  const casadi_real r = ($x - kd * 6.93147180369123816490e-01) - kd * 1.90821492927058770002e-10;
  casadi_real p = 1.0 / 6227020800.0;
  union { casadi_real d; long long i; } sc;
  p = p * r + 1.0 / 479001600.0; p = p * r + 1.0 / 39916800.0; p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0; p = p * r + 1.0 / 40320.0; p = p * r + 1.0 / 5040.0; p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0; p = p * r + 1.0 / 24.0; p = p * r + 1.0 / 6.0; p = p * r + 0.5;
  p = p * r + 1.0;
