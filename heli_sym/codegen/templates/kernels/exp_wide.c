// A block setting out = exp(x), x clamped by the caller to [-708, 709.78]: 2 2^(k-1), since k
// reaches 1024 below the overflow.
// $reduce: exp_reduce.c filled with the argument; $out: the variable that receives the result.
{
$reduce
  sc.i = ((long long)kd + 1022) << 52;
  $out = 2.0 * (p * r + 1.0) * sc.d;
}
