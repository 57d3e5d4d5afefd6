"""The straight-line CasADi pieces around the kernels: Kronecker and Gram products, the 7 x 7
inverse, and the rewrite of an SX function that forms shared denominators' reciprocals once.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from ..control.vectors import N_XP
from .kernels import PREFIX, gaussians


def kron(phis: list[ca.MX]) -> ca.MX:
    """S = phi_0 (x) ... (x) phi_{m-1} by outer products (node index: first dimension slowest)."""
    S = phis[-1]
    for ph in reversed(phis[:-1]):
        S = ca.reshape(ca.mtimes(S, ph.T), -1, 1)
    return S


def regressor(z: ca.MX, lat: ca.MX, centres: tuple[int, ...], role: str) -> ca.MX:
    """S(z) = phi_0 (x) phi_1 (x) ... (x) phi_{m-1} (node index: first input slowest) built by
    outer products (loops): the full right-hand side's path, independent of the step's
    Kronecker-factor kernel."""
    phi = gaussians(z, lat, centres, role)
    offs = [sum(centres[:j]) for j in range(len(centres) + 1)]
    return kron([phi[offs[j]:offs[j + 1]] for j in range(len(centres))])


@lru_cache(maxsize=None)
def gram_fn(centres: tuple[int, ...], role: str) -> ca.Function:
    """``(phi_a, phi_b) -> S_a^T S_b = prod_j phi_a,j^T phi_b,j`` (straight-line SX: 27 flops for
    9 inputs of 3 centres, and no copies of the per-input slices)."""
    n = sum(centres)
    a, b = ca.SX.sym("a", n), ca.SX.sym("b", n)
    g, k = 1, 0
    for c in centres:
        g = g * ca.dot(a[k:k + c], b[k:k + c])
        k += c
    return ca.Function(f"{PREFIX}gram{role}", [a, b], [g], ["phi_a", "phi_b"], ["g"])


@lru_cache(maxsize=1)
def inverse_7() -> ca.Function:
    """K -> K^-1 for the 7 x 7 plant matrix of a step, as straight-line SX (CasADi's symbolic
    QR, 1,155 operations): the runtime sparse QR of an MX ``solve`` loops over sparsity indices,
    which dominates at this size."""
    K = ca.SX.sym("K", N_XP, N_XP)
    return ca.Function(f"{PREFIX}inv7", [K], [ca.solve(K, ca.SX.eye(N_XP))], ["K"], ["Kinv"])


def vmax(a: ca.MX, b: ca.MX) -> ca.MX:
    """Elementwise max as (a + b + |a - b|) / 2: exact, and vectorizes (C fmax() is a libm call)."""
    return 0.5 * (a + b + ca.fabs(a - b))


def shared_reciprocals(f: ca.Function) -> ca.Function:
    """The SX function f with each division by a denominator that several divisions share
    replaced by a multiplication with its reciprocal, formed once (x / y -> -(x (-1/y)): CasADi
    folds x (1/y) back into x / y; the negations are exact). A division takes the time of
    about 8 multiplications (throughput), and the symbolic model divides by the same masses, widths and norms
    again and again (the 7 x 7 inverse: 98 divisions by 7 norms). Results change in rounding
    only (x (1/y) is within an ulp or so of x / y)."""
    n = f.n_instructions()
    ids = [f.instruction_id(k) for k in range(n)]
    ins = [f.instruction_input(k) for k in range(n)]
    outs = [f.instruction_output(k) for k in range(n)]
    src, uses = {}, {}  # the instruction that set each work slot; divisions per denominator
    for k in range(n):
        if ids[k] == ca.OP_DIV:
            uses[src[ins[k][1]]] = uses.get(src[ins[k][1]], 0) + 1
        if ids[k] != ca.OP_OUTPUT:
            src[outs[k][0]] = k
    syms = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    res = [ca.SX.zeros(f.sparsity_out(i)) for i in range(f.n_out())]
    work, recip = {}, {}
    for k in range(n):
        op, i = ids[k], ins[k]
        if op == ca.OP_OUTPUT:
            res[outs[k][0]].nz[outs[k][1]] = work[i[0]]
            continue
        if op == ca.OP_INPUT:
            v = syms[i[0]].nz[i[1]]
        elif op == ca.OP_CONST:
            v = ca.SX(f.instruction_constant(k))
        elif op == ca.OP_DIV and uses[src[i[1]]] > 1:
            d = src[i[1]]
            if d not in recip:
                recip[d] = ca.SX(-1.0) / work[i[1]]
            v = -(work[i[0]] * recip[d])
        elif len(i) == 2:
            v = ca.SX.binary(op, work[i[0]], work[i[1]])
        else:
            v = ca.SX.unary(op, work[i[0]])
        work[outs[k][0]] = v
        src[outs[k][0]] = k
    return ca.Function(f.name(), syms, res, f.name_in(), f.name_out())
