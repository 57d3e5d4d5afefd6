"""The C kernels the generated functions call: CasADi external functions with C bodies.

The fixed bodies (exp, Gaussians, switching, contraction, a stage's W^T S) are templates in
``templates/kernels/`` (:mod:`.ctext`), filled in here with the sizes of a network
specification (inputs and centres per input); the Kronecker products are C generated here
(``kron_c``: loops with constant trip counts per input).
The kernels are only generated, never compiled by CasADi (``jit: False``: no compiler at
creation, no files in the working directory), so they cannot be evaluated from Python; the
tests check the compiled ones through the driver's hooks.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca

from ..control.networks import NetworkSpec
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


def _tag(centres) -> str:
    """A kernel name's size part: ``'3x7'`` for 7 inputs of 3 centres, ``'2_5_3'`` otherwise."""
    c = tuple(centres)
    return f"{c[0]}x{len(c)}" if c and len(set(c)) == 1 else "_".join(map(str, c)) or "0"


def kron_c(centres, offsets, dims, out: str) -> str:
    """C for out = phi_d0 (x) phi_d1 (x) ... over the given inputs of ``phi`` (input j's
    ``centres[j]`` Gaussians at ``phi[offsets[j]]``; the first input slowest, as kron()):
    grown one input at a time from the last, each level into its own array with constant
    trip counts, so that gcc unrolls and vectorizes it (products only: the result does not
    depend on how the compiler fuses operations). No inputs: out[0] = 1."""
    dims = list(dims)
    if not dims:
        return f"{out}[0] = 1;\n"
    last = dims[-1]
    if len(dims) == 1:
        return (f"{{\ncasadi_int k;\nfor (k = 0; k < {centres[last]}; ++k) {out}[k] = phi[{offsets[last]} + k];\n}}\n")
    lines, src, n = [], f"(phi + {offsets[last]})", centres[last]
    for pos in range(len(dims) - 2, -1, -1):
        j = dims[pos]
        dst = out if pos == 0 else f"t{pos}"
        if pos != 0:
            lines.append(f"casadi_real {dst}[{centres[j] * n}];")
        lines.append(f"for (k = 0; k < {centres[j]}; ++k) for (i = 0; i < {n}; ++i) "
                     f"{dst}[i + {n} * k] = {src}[i] * phi[{offsets[j]} + k];")
        src, n = dst, centres[j] * n
    return "{\ncasadi_int i, k;\n" + "\n".join(lines) + "\n}\n"


def _per_input(name: str, values, ctype: str = "casadi_int") -> str:
    """A constant per input for a kernel's loop over its inputs: a literal where all inputs
    share it (constant trip counts for gcc), else a static table ``name[j]``."""
    vals = list(values)
    if len(set(vals)) == 1:
        return ""
    return f"static const {ctype} {name}_t[{len(vals)}] = {{{', '.join(map(str, vals))}}};"


def _ref(name: str, values) -> str:
    vals = list(values)
    return str(vals[0]) if len(set(vals)) == 1 else f"{name}_t[j]"


@lru_cache(maxsize=None)
def switch_kernel(centres: tuple[int, ...], role: str) -> ca.Function:
    """``(z[m], lat[m x 3], rr[2] = (r1, r2)) -> v``: the switching function of a network over
    inputs with ``centres`` (eq. 13, the product over its inputs) as a C kernel that CasADi
    inlines, the exponentials vectorized. ``role`` names it (``heli_switch<role>``). The
    Jacobian keeps the SX expression (ClosedLoop._v); tests compare the two."""
    m = len(centres)
    halves = [repr((c - 1) / 2) for c in centres]
    body = fill("switch.c", m=m, table=_per_input("hc", halves, "casadi_real"), hc=_ref("hc", halves),
                exp=exp_c("g", "e"))
    return _kernel(f"{PREFIX}switch{role}", body, ["z", "lat", "rr"], ["sw"],
                   [_dense(m, 1), _dense(m, 3), _dense(2, 1)], [_dense(1, 1)])


@lru_cache(maxsize=None)
def gauss_kernel(centres: tuple[int, ...], role: str) -> ca.Function:
    """``(z[m], lat[m x 3]) -> phi[sum centres]``: the Gaussians of each input (input j's
    ``centres[j]`` at phi[offset_j], offsets the running sums) as a C kernel that CasADi
    inlines (like ``contraction``): the exponentials in one vectorized loop. ``role`` names it
    (``heli_gauss<role>``). Generated only: it cannot be evaluated from Python (the tests
    check the compiled kernel against NumPy through the driver hook ``heli_gauss_net``)."""
    m, nphi = len(centres), sum(centres)
    offsets = [sum(centres[:j]) for j in range(m)]
    uniform = len(set(centres)) == 1
    table = "" if uniform else _per_input("nc", centres) + "\n" + _per_input("off", offsets)
    off = f"{centres[0]} * j" if uniform else "off_t[j]"
    body = fill("gauss.c", m=m, m2=2 * m, nphi=nphi, table=table, nc=_ref("nc", centres), off=off,
                exp=exp_c("x", "e"))
    return _kernel(f"{PREFIX}gauss{role}", body, ["z", "lat"], ["phi"], [_dense(m, 1), _dense(m, 3)],
                   [_dense(nphi, 1)])


def gaussians(z: ca.MX, lat: ca.MX, centres: tuple[int, ...], role: str) -> ca.MX:
    """The Gaussians of each input at z: input j's ``centres[j]`` at phi[offset_j]."""
    return gauss_kernel(tuple(centres), role)(z, lat)


@lru_cache(maxsize=None)
def contraction(spec: NetworkSpec, n: int) -> ca.Function:
    """``(W, A, B) -> W^T (A (x) B)`` for network n of ``spec``, as a C kernel that CasADi
    inlines into the generated code (unbuffered: W is read in place). CasADi's own dense
    ``mtimes`` loops through sparsity indices and stores per element; this one vectorizes."""
    no, ni, st = padded(spec, n)
    body = fill("contract.c", ni=ni, no=no, st=st)
    return _kernel(f"{PREFIX}contract{n + 1}", body, ["wm", "fa", "fb"], ["r"],
                   [_dense(no * st, 1), _dense(no, 1), _dense(ni, 1)], [_dense(1, 1)])


@lru_cache(maxsize=None)
def factors_kernel(spec: NetworkSpec, n: int) -> ca.Function:
    """``phi -> (A, B)``: the Kronecker factors of S = A (x) B (``layout``; phi as from
    ``gaussians``; as a matrix S_mat = B A^T, row i and column c as the driver's weights) as a C
    kernel, which the driver calls on each stage's Gaussians into its own buffers (driver.c:
    stage_factors, call_fac; as an output of the step each factor cost a copy)."""
    lay, net = layout(spec, n), spec[n]
    body = kron_c(net.centres, net.offsets, lay["adims"], "A") + kron_c(net.centres, net.offsets, lay["ndims"], "B")
    return _kernel(f"{PREFIX}factors{n + 1}", body, ["phi"], ["A", "B"], [_dense(net.nphi, 1)],
                   [_dense(lay["no"], 1), _dense(lay["ni"], 1)])


def time_centres(spec: NetworkSpec) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The centre counts of each network's time inputs (``layout``'s rdims)."""
    return tuple(tuple(spec[n].centres[j] for j in layout(spec, n)["rdims"]) for n in range(2))


@lru_cache(maxsize=None)
def stage_kron_kernel(spec: NetworkSpec) -> ca.Function:
    """``phi -> (R1, R2)``: the Kronecker products of the two networks' time inputs at three
    stage times as a C kernel (``Generator.stage_factors``); phi holds per stage time the
    Gaussians of network 1's time inputs, then network 2's; R_n has a column per stage time
    (a single 1 for a network without time inputs)."""
    tc = time_centres(spec)
    cen = (*tc[0], *tc[1])
    per = sum(cen)
    offs = [sum(cen[:j]) for j in range(len(cen))]
    k1, body = len(tc[0]), ""
    nr = [math.prod(c) for c in tc]
    for s_ in range(3):
        shift = [o + s_ * per for o in offs]
        body += kron_c(cen, shift, range(k1), f"(R1 + {s_ * nr[0]})")
        body += kron_c(cen, shift, range(k1, len(cen)), f"(R2 + {s_ * nr[1]})")
    return _kernel(f"{PREFIX}stagekron", body, ["phi"], ["R1", "R2"], [_dense(max(3 * per, 1), 1)],
                   [_dense(nr[0], 3), _dense(nr[1], 3)])


@lru_cache(maxsize=None)
def pdot_kernel(spec: NetworkSpec, n: int, j: int) -> ca.Function:
    """``(P, phi) -> W^T S`` at stage j + 1 of a step, for network n: P holds W contracted over
    its time inputs at the stage times 1..3 (``3 nx`` columns of stride st), phi the stage's
    Gaussians (for B and for A's inputs other than the time inputs)."""
    lay, net = layout(spec, n), spec[n]
    kron = f"casadi_real E[{lay['nx']}];\n" + kron_c(net.centres, net.offsets, lay["xdims"], "E")
    kron += kron_c(net.centres, net.offsets, lay["ndims"], "b")
    body = fill("pdot.c", kron=kron, nx=lay["nx"], ni=lay["ni"], st=lay["st"], j=j)
    return _kernel(f"{PREFIX}pdot{n + 1}_{j}", body, ["p", "phi"], ["r"],
                   [_dense(3 * lay["nx"] * lay["st"], 1), _dense(net.nphi, 1)], [_dense(1, 1)])
