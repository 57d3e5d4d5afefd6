// A block setting out = exp(x), x clamped by the caller to [-708, 708].
// $reduce: exp_reduce.c filled with the argument; $out: the variable that receives the result.
{
$reduce
  sc.i = ((long long)kd + 1023) << 52;
  $out = (p * r + 1.0) * sc.d;
}
