"""An SX function of a scalar evaluated at several values at once, as a C kernel of loops over
the lanes (``lanes_kernel``): gcc turns each loop into vector instructions.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .ctext import fill
from .kernels import _kernel, exp_c, expm1_c

# the largest x with exp(x) finite (ln of the largest double, rounded down)
_EXP_MAX = 709.782712893384

# One SX instruction on every lane l (CasADi's scalar semantics: comparisons give 1 or 0).
_LANE_OPS = {
    ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}", ca.OP_DIV: "{0} / {1}",
    ca.OP_NEG: "-{0}", ca.OP_SQ: "{0} * {0}", ca.OP_TWICE: "{0} + {0}", ca.OP_FABS: "fabs({0})",
    ca.OP_LT: "{0} < {1}", ca.OP_LE: "{0} <= {1}", ca.OP_EQ: "{0} == {1}", ca.OP_NE: "{0} != {1}",
    ca.OP_NOT: "!{0}", ca.OP_AND: "{0} && {1}", ca.OP_OR: "{0} || {1}", ca.OP_IF_ELSE_ZERO: "{0} ? {1} : 0",
    ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})", ca.OP_SQRT: "sqrt({0})",
}


def lanes_kernel(f: ca.Function, lanes: int, n_out: int, name: str) -> ca.Function:
    """The SX function f evaluated at ``lanes`` values of its first input (a scalar) at once,
    its other inputs shared: ``(x[lanes], *others) -> (out[n x n_out])``, lane l of every
    output in column l < n_out (the lanes beyond are padding). Generated C (kernel body, like
    ``gauss_kernel``): each instruction of f as a loop over the lanes, which gcc turns into
    vector instructions (the reference at the three stage times of a step: its arithmetic once
    in place of three times, tanh and exp vectorized where libm is a call per value). tanh is
    -m / (2 + m) with m = expm1(-2 |x|) (relative error a few ulp, also near 0; the sign of
    zero kept); exp as in ``gauss_kernel``, finite up to 709.78; sin, cos and sqrt call libm per
    lane (tests/test_codegen.py)."""
    if f.n_out() != 1 or not f.sparsity_in(0).is_scalar() or not 0 < n_out <= lanes:
        raise ValueError(f"{f.name()}: lanes_kernel needs a scalar first input, one output, 0 < n_out <= lanes")
    n = f.n_instructions()
    work = sorted({f.instruction_output(k)[0] for k in range(n) if f.instruction_id(k) != ca.OP_OUTPUT})
    lines = [f"casadi_real {', '.join(f'w{j}[{lanes}]' for j in work)};", "casadi_int l;"]
    lines += [_lane_line(f, k, lanes, n_out) for k in range(n)]
    ins = [ca.Sparsity.dense(lanes, 1)] + [f.sparsity_in(j) for j in range(1, f.n_in())]
    names = ["x"] + [f"arg{j}" for j in range(1, f.n_in())]
    return _kernel(name, "\n".join(lines) + "\n", names, ["out"], ins, [ca.Sparsity.dense(f.nnz_out(0), n_out)])


def _w(j: int) -> str:
    """Lane l of work slot j."""
    return f"w{j}[l]"


def _literal(v: float) -> str:
    return repr(v) if np.isfinite(v) else ("NAN" if np.isnan(v) else ("HUGE_VAL" if v > 0 else "-HUGE_VAL"))


def _lane_line(f: ca.Function, k: int, lanes: int, n_out: int) -> str:
    """The C of instruction k of f: a loop over the lanes."""
    op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
    loop = f"for (l = 0; l < {lanes}; ++l) "
    if op == ca.OP_INPUT:
        return loop + f"{_w(o[0])} = {'x[l]' if i[0] == 0 else f'arg{i[0]}[{i[1]}]'};"
    if op == ca.OP_OUTPUT:
        return f"for (l = 0; l < {n_out}; ++l) out[{o[1]} + {f.nnz_out(0)} * l] = {_w(i[0])};"
    if op == ca.OP_CONST:
        return loop + f"{_w(o[0])} = {_literal(float(f.instruction_constant(k)))};"
    if op == ca.OP_EXP:
        clamped = f"(x0 >= -708.0 ? (x0 <= {_EXP_MAX!r} ? x0 : {_EXP_MAX!r}) : -708.0)"
        body = fill("lane_exp.c", x=_w(i[0]), y=_w(o[0]), max=repr(_EXP_MAX), exp=exp_c(clamped, "e", wide=True))
        return "#pragma omp simd\n" + loop + "{\n" + body + "}"
    if op == ca.OP_TANH:
        body = fill("lane_tanh.c", x=_w(i[0]), y=_w(o[0]), expm1=expm1_c("a", "m"))
        return "#pragma omp simd\n" + loop + "{\n" + body + "}"
    if op in _LANE_OPS:
        return loop + f"{_w(o[0])} = " + _LANE_OPS[op].format(*(_w(j) for j in i)) + ";"
    raise ValueError(f"{f.name()}: no lane code for CasADi operation {op}")
