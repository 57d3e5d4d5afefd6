"""The C kernels the generated functions call: CasADi external functions with C bodies.

The fixed bodies (exp, Gaussians, switching, contraction, a stage's W^T S) are templates in
``templates/kernels/`` (:mod:`.ctext`), filled in here with the networks' sizes; the Kronecker
products are C generated here (``kron_c``: loops with constant trip counts per dimension).
The kernels are only generated, never compiled by CasADi (``jit: False``: no compiler at
creation, no files in the working directory), so they cannot be evaluated from Python; the
tests check the compiled ones through the driver's hooks.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from .ctext import fill
from .layout import layout, padded

PREFIX = "heli_"


def _kernel(name: str, body: str, names_in: list[str], names_out: list[str], sp_in: list, sp_out: list) -> ca.Function:
    """A C kernel that CasADi inlines into the generated code, unbuffered (arguments read and
    results written in place)."""
    return ca.Function.jit(name, body, names_in, names_out, sp_in, sp_out, {"buffered": False, "jit": False})


def _dense(*shape: int) -> ca.Sparsity:
    return ca.Sparsity.dense(*shape)


def exp_c(x: str, out: str, wide: bool = False) -> str:
    """C for out = exp(x), x clamped by the caller to [-708, 708], or with ``wide`` to
    [-708, 709.78] (exp.c, exp_wide.c)."""
    return fill("exp_wide.c" if wide else "exp.c", reduce=fill("exp_reduce.c", x=x), out=out)


def expm1_c(x: str, out: str) -> str:
    """C for out = expm1(x), x <= 0 (expm1.c: accurate near 0, for the lane kernels' tanh)."""
    return fill("expm1.c", x=x, reduce=fill("exp_reduce.c", x="xc"), out=out)


def kron_c(dims: list[int], out: str) -> str:
    """C for out = phi_d0 (x) phi_d1 (x) ... over the given dimensions of phi[3 j + k] (the first
    slowest, as kron()): grown one dimension at a time from the last, each level into its own
    array with constant trip counts, so that gcc unrolls and vectorizes it (products only: the
    result does not depend on how the compiler fuses operations)."""
    lines, src, n = [], f"(phi + {3 * dims[-1]})", 3
    for pos in range(len(dims) - 2, -1, -1):
        j = dims[pos]
        dst = out if pos == 0 else f"t{pos}"
        if pos != 0:
            lines.append(f"casadi_real {dst}[{3 * n}];")
        lines.append(f"for (k = 0; k < 3; ++k) for (i = 0; i < {n}; ++i) "
                     f"{dst}[i + {n} * k] = {src}[i] * phi[{3 * j} + k];")
        src, n = dst, 3 * n
    if len(dims) == 1:
        lines.append(f"for (k = 0; k < 3; ++k) {out}[k] = phi[{3 * dims[0]} + k];")
    return "{\n" + ("casadi_int k;" if len(dims) == 1 else "casadi_int i, k;") + "\n" + "\n".join(lines) + "\n}\n"


@lru_cache(maxsize=None)
def switch_kernel(m: int) -> ca.Function:
    """``(z[m], lat[m x 3], rr[2] = (r1, r2)) -> v``: the switching function of a network (eq. 13,
    the product over its inputs) as a C kernel that CasADi inlines, the exponentials vectorized.
    The Jacobian keeps the SX expression (controller.ClosedLoop._v); tests compare the two."""
    body = fill("switch.c", m=m, exp=exp_c("g", "e"))
    return _kernel(f"{PREFIX}switch{m}", body, ["z", "lat", "rr"], ["sw"], [_dense(m, 1), _dense(m, 3), _dense(2, 1)],
                   [_dense(1, 1)])


@lru_cache(maxsize=None)
def gauss_kernel(m: int) -> ca.Function:
    """``(z[m], lat[m x 3]) -> phi[3m]``: the 3 Gaussians of each dimension (phi[3j:3j+3] for
    dimension j) as a C kernel that CasADi inlines (like ``contraction``): the exponentials in
    one vectorized loop. Generated only: it cannot be evaluated from Python (the tests check
    the compiled kernel against NumPy through the driver hook ``heli_gauss_net``)."""
    body = fill("gauss.c", m=m, m2=2 * m, m3=3 * m, exp=exp_c("x", "e"))
    return _kernel(f"{PREFIX}gauss{m}", body, ["z", "lat"], ["phi"], [_dense(m, 1), _dense(m, 3)], [_dense(3 * m, 1)])


def gaussians(z: ca.MX, lat: ca.MX, m: int) -> ca.MX:
    """The 3 Gaussians of each of the m dimensions at input z: phi[3j:3j+3] for dimension j."""
    return gauss_kernel(m)(z, lat)


@lru_cache(maxsize=None)
def contraction(m: int) -> ca.Function:
    """``(W, A, B) -> W^T (A (x) B)`` for a network over m dimensions, as a C kernel that CasADi
    inlines into the generated code (unbuffered: W is read in place). CasADi's own dense
    ``mtimes`` loops through sparsity indices and stores per element; this one vectorizes."""
    no, ni, st = padded(m)
    body = fill("contract.c", ni=ni, no=no, st=st)
    return _kernel(f"{PREFIX}contract{m}", body, ["wm", "fa", "fb"], ["r"],
                   [_dense(no * st, 1), _dense(no, 1), _dense(ni, 1)], [_dense(1, 1)])


@lru_cache(maxsize=None)
def factors_kernel(m: int) -> ca.Function:
    """``phi[3m] -> (A, B)``: the Kronecker factors of S = A (x) B (``layout``; phi as from
    ``gaussians``; as a matrix S_mat = B A^T, row i and column c as the driver's weights) as a C
    kernel, which the driver calls on each stage's Gaussians into its own buffers (driver.c:
    stage_factors, call_fac; as an output of the step each factor cost a copy)."""
    lay = layout(m)
    body = kron_c(list(lay["adims"]), "A") + kron_c(list(lay["ndims"]), "B")
    return _kernel(f"{PREFIX}factors{m}", body, ["phi"], ["A", "B"], [_dense(3 * m, 1)],
                   [_dense(lay["no"], 1), _dense(lay["ni"], 1)])


@lru_cache(maxsize=None)
def stage_kron_kernel(k1: int, k2: int) -> ca.Function:
    """``phi -> (R1, R2)``: the Kronecker products of the two networks' time inputs at three
    stage times as a C kernel (``Generator.stage_factors``); phi holds per stage time the
    Gaussians of network 1's k1 inputs, then network 2's k2; R_n has a column per stage time."""
    k, body = k1 + k2, ""
    for s_ in range(3):
        body += kron_c(list(range(s_ * k, s_ * k + k1)), f"(R1 + {s_ * 3 ** k1})")
        body += kron_c(list(range(s_ * k + k1, s_ * k + k)), f"(R2 + {s_ * 3 ** k2})")
    return _kernel(f"{PREFIX}stagekron", body, ["phi"], ["R1", "R2"], [_dense(9 * k, 1)],
                   [_dense(3 ** k1, 3), _dense(3 ** k2, 3)])


@lru_cache(maxsize=None)
def pdot_kernel(m: int, j: int) -> ca.Function:
    """``(P, phi) -> W^T S`` at stage j + 1 of a step, for the network over m inputs: P holds
    W contracted over its time inputs at the stage times 1..3 (``3 nx`` columns of stride st),
    phi the stage's Gaussians (for B and for A's inputs other than the time inputs)."""
    lay = layout(m)
    ex = [d for d in lay["adims"] if d not in lay["rdims"]]
    kron = (f"casadi_real E[{lay['nx']}];\n" + kron_c(ex, "E")) if ex else "const casadi_real E[1] = {1};\n"
    kron += kron_c(list(lay["ndims"]), "b")
    body = fill("pdot.c", kron=kron, nx=lay["nx"], ni=lay["ni"], st=lay["st"], j=j)
    return _kernel(f"{PREFIX}pdot{m}_{j}", body, ["p", "phi"], ["r"],
                   [_dense(3 * lay["nx"] * lay["st"], 1), _dense(3 * m, 1)], [_dense(1, 1)])
