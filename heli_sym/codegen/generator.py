"""Generate the closed loop into self-contained C, compile it, cache it by content hash.

The generated functions (CasADi MX, so the networks become loops, not straight-line code):

- ``heli_step(t, h, xp, p1, p2, ws0, phi0, sw0, rs, r0, pp, pc, lat1, lat2, pm, atol, rtol)
  -> (xp_new, err_p, c1, phi1, c2, phi2)``:
  one step of the Rosenbrock-W method ROS34PW2 (Rang & Angermann 2005: 4 stages, order 3,
  L-stable, embedded order 2). Its approximate Jacobian keeps the structure of the problem: the
  7 x 7 plant-controller block with the network outputs frozen, the diagonal weight block
  ``-kappa sigma I``, and the rank-one couplings ``xp_dot <- y_i = W_i^T S_i`` and
  ``W_i' <- kappa_i v_i S_i s_i(xp)``. The stage systems are solved by a Schur complement
  onto the 7 plant states, and the step never reads the weights: stage 0's outputs ``ws0``
  come in, and so do ``p1, p2``, the weights contracted over each network's time inputs (the
  inputs that depend on the reference alone) at the stage times 1..3, from which a later
  stage's ``W^T S`` costs 3^5 x 3 flops (``layout``), ``rs``, the reference values there,
  ``r0``, stage 0's, and stage 0's Gaussians and switching values ``phi0, sw0``. The algebra
  between the C kernels is straight-line SX (``_Segments``).
  The weights' new values and error estimate come out as coefficients ``c`` of a rank-4 update
  whose Kronecker factors the driver forms from the stages' Gaussians ``phi1, phi2``.
- ``heli_stagefac(t, h, pc, lat1, lat2) -> (rs, R1, R2)``: the reference values (one lane
  kernel for the three times, ``lanes_kernel``) and each network's time factor at the stage
  times 1..3 of a step (the driver's contractions ``p``).
- ``heli_ref(t, pc) -> r``: the reference values at t (the step takes stage 0's as ``r0``: the
  driver keeps them from the step before, whose last stage time is the new time).
- ``heli_fac1/heli_fac2(r, xp, ...) -> (phi, sw)``: the Gaussians and switching values of
  networks 1 and 2 at a state (stage 0 of the steps from there; the driver forms its factors
  for the stage-0 contractions), and the kernels exported for the driver and its test hooks:
  ``heli_contract7/9`` (W^T S), ``heli_gauss7/9`` (the Gaussians, which the step inlines),
  ``heli_factors7/9`` (the Kronecker factors, which the driver calls), ``heli_switch7/9`` (the
  switching functions, inlined in the step).
- ``heli_rhs(t, x, ...) -> xdot``: the full right-hand side (for tests and the NumPy oracle).
- ``heli_aux(t, xp, y, ...) -> aux``: the logged signals (controller.AUX) of a logged sample.

The adaptive loop (step-size control, breakpoints, logging, divergence) is the C driver
``templates/driver.c``; ``main`` in ``templates/main.c`` runs a scenario and writes CSV.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from ..control.closed_loop import ClosedLoop
from ..control.vectors import AUX, CTRL, DIMS, N_XP, N_STATE, NODES, REF
from ..errors import BuildError
from ..integrator import ros_transformed
from ..model.plant import PARAMETERS

TEMPLATES = Path(__file__).parent / "templates"
PREFIX = "heli_"

# --- networks as loops ---------------------------------------------------------------------
# exp(x) for x in [-708, 708] (the caller clamps), in C that vectorizes: x = k ln2 + r with
# |r| <= ln2 / 2 (Cody-Waite, two-part ln2), e^r by its Taylor polynomial of degree 13 (remainder
# < 5e-18), times 2^k built in the exponent bits; relative error <= 2 ulp (tests/test_controller.py).
# _EXP_REDUCE leaves k in kd, r, and in p the polynomial but for its last step (e^r = p r + 1),
# which expm1 (lanes_kernel) needs without the 1.
_EXP_REDUCE = """  const casadi_real sh = 6755399441055744.0;                      /* 1.5 2^52 */
  const casadi_real kd = (XX * 1.4426950408889634 + sh) - sh;      /* round(x / ln2) */
  const casadi_real r = (XX - kd * 6.93147180369123816490e-01) - kd * 1.90821492927058770002e-10;
  casadi_real p = 1.0 / 6227020800.0;
  union { casadi_real d; long long i; } sc;
  p = p * r + 1.0 / 479001600.0; p = p * r + 1.0 / 39916800.0; p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0; p = p * r + 1.0 / 40320.0; p = p * r + 1.0 / 5040.0; p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0; p = p * r + 1.0 / 24.0; p = p * r + 1.0 / 6.0; p = p * r + 0.5;
  p = p * r + 1.0;
"""


def _exp_c(x: str, out: str, wide: bool = False) -> str:
    """C for out = exp(x), x clamped by the caller to [-708, 708], or with ``wide`` to
    [-708, 709.78] (2^(k-1) 2: k reaches 1024 below the overflow)."""
    scale = ("  sc.i = ((long long)kd + 1022) << 52;\n  EE = 2.0 * (p * r + 1.0) * sc.d;\n" if wide
             else "  sc.i = ((long long)kd + 1023) << 52;\n  EE = (p * r + 1.0) * sc.d;\n")
    return ("{\n" + _EXP_REDUCE + scale + "}\n").replace("XX", x).replace("EE", out)


def _expm1_c(x: str, out: str) -> str:
    """C for out = expm1(x), x <= 0 (clamped here to -708): as _exp_c, and for |x| < ln2 / 2
    (k = 0) the polynomial without its constant term, r (1 + r/2 + ...), so that tanh
    (lanes_kernel) keeps its relative accuracy near 0."""
    return ("{\n  const casadi_real xc = XX >= -708.0 ? XX : -708.0;\n" + _EXP_REDUCE.replace("XX", "xc")
            + "  sc.i = ((long long)kd + 1023) << 52;\n  EE = kd == 0 ? p * r : (p * r + 1.0) * sc.d - 1.0;\n}\n"
            ).replace("XX", x).replace("EE", out)


_GAUSS_BODY = """/* phi[3 j + k] = exp(-((z_j - c_jk) / w_j)^2), c_jk = lat(j, 0) + k lat(j, 1), w_j = lat(j, 2):
   the arguments first, then exp in one loop that vectorizes (libm's exp is a call per value);
   0 where the argument is below -708 (e^x subnormal, flushed to zero during the integration
   anyway); NaN stays NaN. */
casadi_real a[3 * M];
casadi_int i, j, k;
for (j = 0; j < M; ++j) {
  const casadi_real iw = 1 / lat[j + 2 * M];
  for (k = 0; k < 3; ++k) {
    const casadi_real u = (z[j] - (lat[j] + k * lat[j + M])) * iw;
    a[3 * j + k] = -u * u;
  }
}
#pragma omp simd
for (i = 0; i < 3 * M; ++i) {
  const casadi_real x0 = a[i], x = x0 >= -708.0 ? x0 : -708.0;
  casadi_real e;
  EXP
  phi[i] = x0 >= -708.0 ? e : (x0 == x0 ? 0.0 : x0);
}
""".replace("EXP", _exp_c("x", "e"))

_SWITCH_BODY = """/* v = prod_j u(x_j), x_j = (z_j - centre_j) / half-width_j, u of eq. 13 (controller.switching_u,
   with 1/d formed once): 1 for |x| <= r1, (r2^2 - x^2) / d exp(a^2) with d = r2^2 - r1^2,
   a = (x^2 - r1^2) / d between, 0 from r2 on; the exponentials in one vectorized loop (a^2 is
   clamped to 1, its range where it is used). */
casadi_real x[M], u[M], v = 1;
const casadi_real r1 = rr[0], r2 = rr[1], id = 1 / (r2 * r2 - r1 * r1);
casadi_int j;
for (j = 0; j < M; ++j) {
  const casadi_real half = lat[j + M];
  x[j] = (z[j] - (lat[j] + half)) / half;
}
#pragma omp simd
for (j = 0; j < M; ++j) {
  const casadi_real xj = x[j], ax = xj < 0 ? -xj : xj, a = (xj * xj - r1 * r1) * id;
  const casadi_real g = a * a < 1.0 ? a * a : 1.0;
  casadi_real e;
  EXP
  u[j] = ax <= r1 ? 1.0 : (ax < r2 ? (r2 * r2 - xj * xj) * id * e : 0.0);
}
for (j = 0; j < M; ++j) v *= u[j];
sw[0] = v;
""".replace("EXP", _exp_c("g", "e"))


@lru_cache(maxsize=None)
def switch_kernel(m: int) -> ca.Function:
    """``(z[m], lat[m x 3], rr[2] = (r1, r2)) -> v``: the switching function of a network (eq. 13,
    the product over its inputs) as a C kernel that CasADi inlines, the exponentials vectorized.
    The Jacobian keeps the SX expression (controller.ClosedLoop._v); tests compare the two."""
    body = _SWITCH_BODY.replace("[M]", f"[{m}]").replace("j < M", f"j < {m}").replace("+ M]", f"+ {m}]")
    return ca.Function.jit(f"{PREFIX}switch{m}", body, ["z", "lat", "rr"], ["sw"],
                           [ca.Sparsity.dense(m, 1), ca.Sparsity.dense(m, 3), ca.Sparsity.dense(2, 1)],
                           [ca.Sparsity.dense(1, 1)], {"buffered": False, "jit": False})


@lru_cache(maxsize=None)
def gauss_kernel(m: int) -> ca.Function:
    """``(z[m], lat[m x 3]) -> phi[3m]``: the 3 Gaussians of each dimension (phi[3j:3j+3] for
    dimension j) as a C kernel that CasADi inlines (like ``contraction``): the exponentials in
    one vectorized loop. Generated only: it cannot be evaluated from Python (the tests check
    the compiled kernel against NumPy through the driver hook ``heli_gauss_net``)."""
    body = _GAUSS_BODY.replace("3 * M", str(3 * m)).replace("2 * M", str(2 * m)).replace("+ M]", f"+ {m}]")
    body = body.replace("j < M", f"j < {m}")
    return ca.Function.jit(f"{PREFIX}gauss{m}", body, ["z", "lat"], ["phi"],
                           [ca.Sparsity.dense(m, 1), ca.Sparsity.dense(m, 3)], [ca.Sparsity.dense(3 * m, 1)],
                           {"buffered": False, "jit": False})


def gaussians(z: ca.MX, lat: ca.MX, m: int) -> ca.MX:
    """The 3 Gaussians of each of the m dimensions at input z: phi[3j:3j+3] for dimension j."""
    return gauss_kernel(m)(z, lat)


@lru_cache(maxsize=None)
def gram_fn(m: int) -> ca.Function:
    """``(phi_a, phi_b) -> S_a^T S_b = prod_j phi_a,j^T phi_b,j`` (straight-line SX: 27 flops for
    m = 9, and no copies of the per-dimension slices)."""
    a, b = ca.SX.sym("a", 3 * m), ca.SX.sym("b", 3 * m)
    g = 1
    for j in range(m):
        g = g * ca.dot(a[3 * j:3 * j + 3], b[3 * j:3 * j + 3])
    return ca.Function(f"{PREFIX}gram{m}", [a, b], [g], ["phi_a", "phi_b"], ["g"])


def regressor(z: ca.MX, lat: ca.MX, m: int) -> ca.MX:
    """S(z) = phi_0 (x) phi_1 (x) ... (x) phi_{m-1} (node index: first dimension slowest)
    built by outer products (loops): the full right-hand side's path, independent of the
    step's Kronecker-factor kernel."""
    phi = gaussians(z, lat, m)
    return kron([phi[3 * j:3 * j + 3] for j in range(m)])


def kron(phis: list[ca.MX]) -> ca.MX:
    """S = phi_0 (x) ... (x) phi_{m-1} by outer products (node index: first dimension slowest)."""
    S = phis[-1]
    for ph in reversed(phis[:-1]):
        S = ca.reshape(ca.mtimes(S, ph.T), -1, 1)
    return S


_CONTRACT_BODY = """/* r = B^T W_mat A with W_mat NI x NO in the driver's blocked layout (see layout(): blocks of
   16 rows, the last of 8 where ST is not a multiple of 16, each block's NO columns of its rows
   consecutive): acc = W_mat A block by block, axpys over the rows of a block (the loop
   vectorizes), then r = B . acc (a vectorized reduction: a serial sum of 243 products is a
   chain of 243 dependent additions) */
casadi_real acc[ST], s = 0;
casadi_int i, o, b;
for (b = 0; b < ST; b += 16) {
  const casadi_real *w = wm + b * NO;
  const casadi_int hb = ST - b < 16 ? ST - b : 16;
  casadi_real a[16] = {0};
  for (o = 0; o < NO; ++o) {
    const casadi_real f = fa[o];
    for (i = 0; i < hb; ++i) a[i] += f * w[hb * o + i];
  }
  for (i = 0; i < hb; ++i) acc[b + i] = a[i];
}
#pragma omp simd reduction(+ : s)
for (i = 0; i < NI; ++i) s += fb[i] * acc[i];
r[0] = s;
"""


@lru_cache(maxsize=None)
def contraction(m: int) -> ca.Function:
    """``(W, A, B) -> W^T (A (x) B)`` for a network over m dimensions, as a C kernel that CasADi
    inlines into the generated code (unbuffered: W is read in place). CasADi's own dense
    ``mtimes`` loops through sparsity indices and stores per element; this one vectorizes.
    ``jit: False``: CasADi only generates it (no compiler at creation, no files in the working
    directory); it cannot be evaluated from Python, and nothing here does."""
    no, ni, st = padded(m)
    body = _CONTRACT_BODY.replace("NI", str(ni)).replace("NO", str(no)).replace("ST", str(st))
    sp = [ca.Sparsity.dense(no * st, 1), ca.Sparsity.dense(no, 1), ca.Sparsity.dense(ni, 1)]
    return ca.Function.jit(f"{PREFIX}contract{m}", body, ["wm", "fa", "fb"], ["r"], sp, [ca.Sparsity.dense(1, 1)],
                           {"buffered": False, "jit": False})


@lru_cache(maxsize=1)
def inverse_7() -> ca.Function:
    """K -> K^-1 for the 7 x 7 plant matrix of a step, as straight-line SX (CasADi's symbolic
    QR, 1,155 operations): the runtime sparse QR of an MX ``solve`` loops over sparsity indices,
    which dominates at this size."""
    K = ca.SX.sym("K", N_XP, N_XP)
    return ca.Function(f"{PREFIX}inv7", [K], [ca.solve(K, ca.SX.eye(N_XP))], ["K"], ["Kinv"])


@lru_cache(maxsize=1)
def _closed_loop() -> ClosedLoop:
    return ClosedLoop()


@lru_cache(maxsize=None)
def layout(m: int) -> dict:
    """How the driver stores the weights of the network over m inputs, and the Kronecker split
    of its regressor S = A (x) B. A runs over the network's time inputs (``rdims``: those that
    depend on the reference alone, ``ClosedLoop.time_dims``) and the ``e`` inputs before them
    (``adims``, m // 2 inputs in all: 3^4 x 3^5 for W2 measured fastest), B over the rest
    (``ndims``).

    W is held as an ni x no matrix (a column per node of A's inputs, ni rounded up to ``st``,
    a multiple of 8 rows) in blocks of 16 rows, the last of 8 if st is not a multiple of 16:
    block b holds rows 16 b .. 16 b + h_b - 1 of all no columns (h_b = min(16, st - 16 b)),
    h_b consecutive doubles a column, so element (i, c) is at ``(i // 16) 16 no + h c + i % 16``
    with h the height of its block (the driver's passes over W, a block at a time across the
    columns, then read it in order; the last block of 8 spares 8 padding rows of the 16 a pass
    would otherwise move: W2 has 243 rows), in a 64-byte aligned buffer, the padding zero. Since
    the time inputs of every stage are known before the step, the driver contracts W over them
    for all stage times in one pass (docs/integration.md). A's inputs must be consecutive (both
    networks' are): the canonical node (first input slowest) ``(p no + c) post + q`` is then
    row ``i = p post + q`` of column c.
    """
    n = DIMS.index(m)
    rd = _closed_loop().time_dims(n)
    if not rd or list(rd) != list(range(rd[0], rd[0] + len(rd))):
        raise ValueError(f"network {n + 1}: its time inputs {rd} are not consecutive inputs")
    e = max(0, min(m // 2 - len(rd), rd[0]))
    ad = tuple(range(rd[0] - e, rd[-1] + 1))
    nd = tuple(j for j in range(m) if j not in ad)
    no, ni = 3 ** len(ad), 3 ** len(nd)
    return {"rdims": rd, "adims": ad, "ndims": nd, "no": no, "ni": ni, "nx": 3 ** e, "nr": 3 ** len(rd),
            "st": -(-ni // 8) * 8, "pre": 3 ** ad[0], "post": 3 ** (m - ad[-1] - 1)}


def padded(m: int) -> tuple[int, int, int]:
    """(no, ni, stride) of a network's weights in the driver's layout (``layout``)."""
    lay = layout(m)
    return lay["no"], lay["ni"], lay["st"]


def node_order(m: int) -> np.ndarray:
    """The canonical node index (first input slowest, as ``kron``) of each position of the
    driver's blocked layout (``layout``), -1 in the padding: W_layout = W[node_order] where >= 0."""
    lay = layout(m)
    no, ni, post = lay["no"], lay["ni"], lay["post"]
    out = np.full(no * lay["st"], -1, dtype=np.int64)
    i, c = np.arange(ni)[:, None], np.arange(no)[None, :]
    out[positions(m)[:ni]] = (i // post * no + c) * post + i % post
    return out


def positions(m: int) -> np.ndarray:
    """The position in the driver's blocked layout (``layout``) of each element (row i, column
    c) of the padded st x no weight matrix, as an st x no array."""
    lay = layout(m)
    i, c = np.arange(lay["st"])[:, None], np.arange(lay["no"])[None, :]
    height = np.minimum(16, lay["st"] - i // 16 * 16)
    return i // 16 * 16 * lay["no"] + height * c + i % 16


def _kron_c(dims: list[int], out: str) -> str:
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
def factors_kernel(m: int) -> ca.Function:
    """``phi[3m] -> (A, B)``: the Kronecker factors of S = A (x) B (``layout``; phi as from
    ``gaussians``; as a matrix S_mat = B A^T, row i and column c as the driver's weights) as a C
    kernel, which the driver calls on each stage's Gaussians into its own buffers (driver.c:
    stage_factors, call_fac; as an output of the step each factor cost a copy)."""
    lay = layout(m)
    body = _kron_c(list(lay["adims"]), "A") + _kron_c(list(lay["ndims"]), "B")
    return ca.Function.jit(f"{PREFIX}factors{m}", body, ["phi"], ["A", "B"], [ca.Sparsity.dense(3 * m, 1)],
                           [ca.Sparsity.dense(lay["no"], 1), ca.Sparsity.dense(lay["ni"], 1)],
                           {"buffered": False, "jit": False})


@lru_cache(maxsize=None)
def stage_kron_kernel(k1: int, k2: int) -> ca.Function:
    """``phi -> (R1, R2)``: the Kronecker products of the two networks' time inputs at three
    stage times as a C kernel (``Generator.stage_factors``); phi holds per stage time the
    Gaussians of network 1's k1 inputs, then network 2's k2; R_n has a column per stage time."""
    k, body = k1 + k2, ""
    for s_ in range(3):
        body += _kron_c(list(range(s_ * k, s_ * k + k1)), f"(R1 + {s_ * 3 ** k1})")
        body += _kron_c(list(range(s_ * k + k1, s_ * k + k)), f"(R2 + {s_ * 3 ** k2})")
    return ca.Function.jit(f"{PREFIX}stagekron", body, ["phi"], ["R1", "R2"], [ca.Sparsity.dense(9 * k, 1)],
                           [ca.Sparsity.dense(3 ** k1, 3), ca.Sparsity.dense(3 ** k2, 3)],
                           {"buffered": False, "jit": False})


_PDOT_BODY = """/* r = sum_x E[x] (P[(J NX + x) st : ... + NI] . b): the stage's W^T S from W contracted over
   the time inputs in advance (driver: precontract, weight_apply), b = the Kronecker factor B
   of the stage's regressor and E = the Gaussians of A's other inputs (one 1 if there are
   none), both formed here from phi; vectorized reductions */
casadi_real s = 0, b[NI];
casadi_int i, x;
KRON
for (x = 0; x < NX; ++x) {
  const casadi_real *pj = p + (J * NX + x) * ST;
  casadi_real u = 0;
#pragma omp simd reduction(+ : u)
  for (i = 0; i < NI; ++i) u += pj[i] * b[i];
  s += E[x] * u;
}
r[0] = s;
"""


@lru_cache(maxsize=None)
def pdot_kernel(m: int, j: int) -> ca.Function:
    """``(P, phi) -> W^T S`` at stage j + 1 of a step, for the network over m inputs: P holds
    W contracted over its time inputs at the stage times 1..3 (``3 nx`` columns of stride st),
    phi the stage's Gaussians (for B and for A's inputs other than the time inputs)."""
    lay = layout(m)
    ex = [d for d in lay["adims"] if d not in lay["rdims"]]
    kron = (f"casadi_real E[{lay['nx']}];\n" + _kron_c(ex, "E")) if ex else "const casadi_real E[1] = {1};\n"
    kron += _kron_c(list(lay["ndims"]), "b")
    body = _PDOT_BODY.replace("KRON", kron).replace("NX", str(lay["nx"])).replace("NI", str(lay["ni"]))
    body = body.replace("ST", str(lay["st"])).replace("J", str(j))
    return ca.Function.jit(f"{PREFIX}pdot{m}_{j}", body, ["p", "phi"], ["r"],
                           [ca.Sparsity.dense(3 * lay["nx"] * lay["st"], 1), ca.Sparsity.dense(3 * m, 1)],
                           [ca.Sparsity.dense(1, 1)], {"buffered": False, "jit": False})


def vmax(a: ca.MX, b: ca.MX) -> ca.MX:
    """Elementwise max as (a + b + |a - b|) / 2: exact, and vectorizes (C fmax() is a libm call)."""
    return 0.5 * (a + b + ca.fabs(a - b))


def _is_zero(c) -> bool:
    return isinstance(c, (int, float)) and c == 0


def _comb(weights, coefs: list[list], base: bool) -> list:
    """Coefficients (over basis W, S0..S3) of [W if base] + sum_j weights_j U_j."""
    out = [1 if base else 0, 0, 0, 0, 0]
    for w, u in zip(weights, coefs):
        if w != 0:
            out = [a if _is_zero(b) else a + w * b for a, b in zip(out, u + [0] * (5 - len(u)))]
    return out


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
    ids = [f.instruction_id(k) for k in range(n)]
    work = sorted({f.instruction_output(k)[0] for k in range(n) if ids[k] != ca.OP_OUTPUT})
    lines = [f"casadi_real {', '.join(f'w{j}[{lanes}]' for j in work)};", "casadi_int l;"]
    loop = f"for (l = 0; l < {lanes}; ++l) "
    for k in range(n):
        op, i, o = ids[k], f.instruction_input(k), f.instruction_output(k)
        w = lambda j: f"w{j}[l]"  # noqa: E731
        if op == ca.OP_INPUT:
            src = "x[l]" if i[0] == 0 else f"arg{i[0]}[{i[1]}]"
            lines.append(loop + f"{w(o[0])} = {src};")
        elif op == ca.OP_OUTPUT:
            lines.append(f"for (l = 0; l < {n_out}; ++l) out[{o[1]} + {f.nnz_out(0)} * l] = {w(i[0])};")
        elif op == ca.OP_CONST:
            v = float(f.instruction_constant(k))
            lit = repr(v) if np.isfinite(v) else ("NAN" if np.isnan(v) else ("HUGE_VAL" if v > 0 else "-HUGE_VAL"))
            lines.append(loop + f"{w(o[0])} = {lit};")
        elif op in (ca.OP_EXP, ca.OP_TANH):
            x = w(i[0])
            if op == ca.OP_EXP:
                body = (f"const casadi_real x0 = {x}; casadi_real e;\n"
                        + _exp_c(f"(x0 >= -708.0 ? (x0 <= {_EXP_MAX!r} ? x0 : {_EXP_MAX!r}) : -708.0)", "e", wide=True)
                        + f"{w(o[0])} = x0 >= -708.0 ? (x0 <= {_EXP_MAX!r} ? e : (x0 == x0 ? HUGE_VAL : x0)) "
                          f": (x0 == x0 ? 0.0 : x0);")
            else:
                body = (f"const casadi_real x0 = {x}, a = -2 * fabs(x0); casadi_real m;\n"
                        + _expm1_c("a", "m")
                        + f"{w(o[0])} = x0 == x0 ? copysign(-m / (2 + m), x0) : x0;")
            lines.append("#pragma omp simd\n" + loop + "{\n" + body + "\n}")
        elif op in _LANE_OPS:
            lines.append(loop + f"{w(o[0])} = " + _LANE_OPS[op].format(*(w(j) for j in i)) + ";")
        else:
            raise ValueError(f"{f.name()}: no lane code for CasADi operation {op}")
    ins = [ca.Sparsity.dense(lanes, 1)] + [f.sparsity_in(j) for j in range(1, f.n_in())]
    names = ["x"] + [f"arg{j}" for j in range(1, f.n_in())]
    return ca.Function.jit(name, "\n".join(lines) + "\n", names, ["out"], ins,
                           [ca.Sparsity.dense(f.nnz_out(0), n_out)], {"buffered": False, "jit": False})


class _Segments:
    """Straight-line SX between the C kernels of an MX function.

    MX evaluates its graph operation by operation through a work vector: the step's small
    algebra (7-vectors, a 7 x 7 matrix, coefficients) cost copies, sparsity projections and a
    loop per operation. Here that algebra is SX: each MX value it reads is bound to an SX
    symbol (a leaf), and where a kernel needs MX arguments, one straight-line SX function of
    the leaves they use evaluates them (``flush``), together with values that later segments
    read (``keep``: they become leaves, so that no segment recomputes them). Kernel outputs
    are bound as leaves by the caller.
    """

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.leaves: dict[str, tuple[ca.SX, ca.MX]] = {}
        self.count = 0

    def leaf(self, mx: ca.MX) -> ca.SX:
        """An SX symbol standing for the MX value ``mx`` (same sparsity)."""
        name = f"L{len(self.leaves)}"
        sym = ca.SX.sym(name, mx.sparsity())
        self.leaves[name] = (sym, mx)
        return sym

    def flush(self, exprs: list, keep: list = ()) -> tuple[list[ca.MX], list[ca.SX]]:
        """The MX values of the SX expressions ``exprs``, and leaves for those in ``keep``: one
        SX function (a segment) over the leaves they depend on."""
        outs = [ca.SX(e) for e in [*exprs, *keep]]
        used = {re.match(r"(L\d+)", v.name()).group(1) for e in outs for v in ca.symvar(e)}
        names = sorted(used, key=lambda k: int(k[1:]))
        f = shared_reciprocals(ca.Function(f"{self.prefix}_seg{self.count}", [self.leaves[k][0] for k in names], outs))
        self.count += 1
        res = f.call([self.leaves[k][1] for k in names])
        return res[:len(exprs)], [self.leaf(m) for m in res[len(exprs):]]


class Generator:
    """Builds the MX functions from the symbolic closed loop."""

    def __init__(self):
        self.cl = _closed_loop()
        self.t = ca.MX.sym("t")
        self.h = ca.MX.sym("h")
        self.x = ca.MX.sym("x", N_STATE)
        self.xp = ca.MX.sym("xp", N_XP)
        # W contracted over the time inputs at the stage times 1..3 of a step (driver: precontract)
        self.P = [ca.MX.sym(f"p{n + 1}", 3 * layout(m)["nx"] * layout(m)["st"]) for n, m in enumerate(DIMS)]
        self.rs = ca.MX.sym("rs", len(REF), 3)  # the reference values at the stage times 1..3
        self.r0 = ca.MX.sym("r0", len(REF))  # and at t (the driver keeps them from the step before)
        self.pp = ca.MX.sym("pp", len(PARAMETERS))
        self.pc = ca.MX.sym("pc", len(CTRL))
        self.lat1 = ca.MX.sym("lat1", DIMS[0], 3)
        self.lat2 = ca.MX.sym("lat2", DIMS[1], 3)
        self.pm = ca.MX.sym("pm", len(PARAMETERS))
        self.atol = ca.MX.sym("atol", N_STATE)
        self.ws0 = ca.MX.sym("ws0", 2)
        # stage 0's Gaussians (network 1's, then network 2's) and switching values (heli_fac1/2)
        self.phi0 = ca.MX.sym("phi0", 3 * sum(DIMS))
        self.sw0 = ca.MX.sym("sw0", 2)
        self.rtol = ca.MX.sym("rtol")
        # the core functions take the reference values r = ref_fn(t), formed once per stage time
        self.f = {k: shared_reciprocals(self.cl.staged(k)) for k in ("z1", "z2", "core", "jac", "aux")}
        self.f["ref"] = shared_reciprocals(self.cl.ref_fn)

    def pc_(self, name):
        return self.pc[CTRL.index(name)]

    def switching(self, n: int, z: ca.MX) -> ca.MX:
        """v_n(z) of network n (0, 1) by the C kernel."""
        lat, r = (self.lat1, ("r11", "r12")) if n == 0 else (self.lat2, ("r21", "r22"))
        return switch_kernel(DIMS[n])(z, lat, ca.vertcat(*(self.pc_(k) for k in r)))

    def split(self, x):
        return x[:N_XP], x[N_XP:N_XP + NODES[0]], x[N_XP + NODES[0]:]

    def evaluate(self, t, x) -> tuple[ca.MX, ca.MX]:
        """Full right-hand side at (t, x) and the network outputs y = (y1, y2)."""
        xp, W1, W2 = self.split(x)
        r = self.f["ref"](t, self.pc)
        z1 = self.f["z1"](r, xp, self.pc)
        S1 = regressor(z1, self.lat1, DIMS[0])
        y1 = ca.dot(W1, S1)
        sw1 = self.switching(0, z1)
        z2 = self.f["z2"](r, sw1, xp, y1, self.pc, self.lat1, self.pm)
        S2 = regressor(z2, self.lat2, DIMS[1])
        y2 = ca.dot(W2, S2)
        xp_dot, s1, s2, v1, v2 = self.f["core"](r, sw1, self.switching(1, z2), xp, y1, y2, self.pp, self.pc,
                                                self.lat1, self.lat2, self.pm)
        k1 = self.pc_("adapt") * self.pc_("wsign") * self.pc_("Gamma1")
        k2 = self.pc_("adapt") * self.pc_("wsign") * self.pc_("Gamma2")
        W1_dot = k1 * (s1 * v1 * S1 - self.pc_("sigma1") * W1)
        W2_dot = k2 * (s2 * v2 * S2 - self.pc_("sigma2") * W2)
        return ca.vertcat(xp_dot, W1_dot, W2_dot), ca.vertcat(y1, y2)

    def step(self) -> ca.Function:
        """One ROS34PW2 step with the structured Jacobian: the new plant state, the plant's
        error (max-norm) and, per network, the coefficients of the new weights and their error
        and the Gaussians of stages 1..3 (the driver forms the weights from them).

        The weight dynamics are linear and the weights enter only through W^T S, so every
        weight-space vector of the step lies in span{W, S(stage 0..3)}: the stages carry
        5 coefficients per network instead of 21,870 numbers. Products W^T S come from the
        driver's contractions (stage 0's as ``ws0``, the later stages' from ``P``: no S built),
        and S_a^T S_b = prod_d phi_a,d^T phi_b,d costs 27 flops.

        The algebra between the C kernels is straight-line SX (``_Segments``): a stage's
        plant, controller and coefficient algebra in one function, not MX operation by
        operation.
        """
        co = ros_transformed()
        tr = _Segments("heli_step")
        leaf = tr.leaf
        h, xp, ws0, rs, r0 = (leaf(v) for v in (self.h, self.xp, self.ws0, self.rs, self.r0))
        phi0, sw0 = leaf(self.phi0), leaf(self.sw0)
        pp, pc, lat1, lat2, pm = (leaf(v) for v in (self.pp, self.pc, self.lat1, self.lat2, self.pm))
        atol, rtol = leaf(self.atol), leaf(self.rtol)
        pcx = lambda name: pc[CTRL.index(name)]  # noqa: E731
        lats, dims = (self.lat1, self.lat2), DIMS
        kap = [pcx("adapt") * pcx("wsign") * pcx(f"Gamma{i + 1}") for i in range(2)]
        sig = [pcx(f"sigma{i + 1}") for i in range(2)]
        rr, _ = tr.flush([ca.vertcat(pcx("r11"), pcx("r12")), ca.vertcat(pcx("r21"), pcx("r22"))])
        phis = ([], [])        # per network: the Gaussians (phi, 3 per dimension) of each stage
        wdots = ([], [])       # per network: W . S(stage)
        gauss = ([], [])       # per network: each stage's Gaussians (MX, for the outputs)

        def gram(n, k, i):
            """<basis_k, S(stage i)> for network n; basis 0 is W, basis k>=1 is S(stage k-1)."""
            if k == 0:
                return wdots[n][i]
            a, b = sorted((k - 1, i))
            return gram_fn(dims[n])(phis[n][a], phis[n][b])

        def kernels(n, z, i):
            """Network n's C kernels at stage i > 0 on its input z (MX): Gaussians, W^T S
            (from W contracted over the time inputs in advance, P) and the switching value
            (a leaf)."""
            phi = gaussians(z, lats[n], dims[n])
            gauss[n].append(phi)
            phis[n].append(leaf(phi))
            wdots[n].append(leaf(pdot_kernel(dims[n], i - 1)(self.P[n], phi)))
            return leaf(switch_kernel(dims[n])(z, lats[n], rr[n]))

        def output(n, coef, i):
            return sum(coef[k] * gram(n, k, i) for k in range(len(coef)) if not _is_zero(coef[k]))

        hg = 1 / (h * co["gamma"])
        Up, UW, keep = [], ([], []), []
        def point(i):
            """Stage i's plant state xp + sum_j a_ij U_j."""
            return xp + sum((co["A"][i, j] * Up[j] for j in range(i) if co["A"][i, j] != 0), ca.SX.zeros(N_XP))

        for i in range(4):
            # the later stages' reference values come in (the driver formed them for P)
            ri = r0 if i == 0 else rs[:, i - 1]
            if i > 0:
                (z1,), kept = tr.flush([self.f["z1"](ri, point(i), pc)], keep)
                # the stage before's values from here on as leaves (not recomputed)
                it = iter(kept)
                Up[-1] = next(it)
                for n in range(2):
                    UW[n][-1] = [a if _is_zero(a) else next(it) for a in UW[n][-1]]
                if i == 1:
                    Kinv, g, c, v0 = next(it), (next(it), next(it)), (next(it), next(it)), (next(it), next(it))
            Xp = point(i)  # from the leaves
            XW = [_comb([co["A"][i, j] for j in range(i)], UW[n], base=True) for n in range(2)]
            if i == 0:  # stage 0 is at (t, xp) for every attempt: its values come in
                d1 = 3 * dims[0]
                phis[0].append(phi0[:d1])
                phis[1].append(phi0[d1:])
                wdots[0].append(ws0[0])
                wdots[1].append(ws0[1])
                sw1, sw2, y1, y2 = sw0[0], sw0[1], ws0[0], ws0[1]
            else:
                sw1 = kernels(0, z1, i)
                y1 = output(0, XW[0], i)
                (z2,), (y1,) = tr.flush([self.f["z2"](ri, sw1, Xp, y1, pc, lat1, pm)], [y1])
                sw2 = kernels(1, z2, i)
                y2 = output(1, XW[1], i)
            xp_dot, s1, s2, v1, v2 = self.f["core"](ri, sw1, sw2, Xp, y1, y2, pp, pc, lat1, lat2, pm)
            if i == 0:
                Jpp, g1, g2, c1, c2 = self.f["jac"](ri, Xp, y1, y2, pp, pc, lat1, lat2, pm)
                g, c, v0 = (g1, g2), (c1, c2), (v1, v2)
                K = hg * ca.SX.eye(N_XP) - Jpp
                for n in range(2):
                    K = K - g[n] @ (kap[n] * v0[n] * gram(n, 1, 0) / (hg + kap[n] * sig[n]) * c[n].T)
                # a W-method keeps K for all stages: invert it once (7 x 7)
                Kinv = inverse_7()(ca.densify(K))
            aw = [hg + kap[n] * sig[n] for n in range(2)]
            # right-hand side of stage i in coefficients: F + sum C_ij / h U_j
            rp = xp_dot + sum(((co["C"][i, j] / h) * Up[j] for j in range(i) if co["C"][i, j] != 0), ca.SX.zeros(N_XP))
            rW = []
            for n, (s_, v_) in enumerate(((s1, v1), (s2, v2))):
                coef = [0 if _is_zero(a) else -kap[n] * sig[n] * a for a in XW[n]]
                coef[i + 1] = coef[i + 1] + kap[n] * s_ * v_
                for j in range(i):
                    if co["C"][i, j] != 0:
                        coef = [a if _is_zero(b) else a + (co["C"][i, j] / h) * b for a, b in zip(coef, UW[n][j])]
                rW.append(coef)
            rhs = rp
            for n in range(2):
                rhs = rhs + g[n] * (sum(rW[n][k] * gram(n, k, 0) for k in range(5) if not _is_zero(rW[n][k])) / aw[n])
            up = ca.mtimes(Kinv, rhs)
            Up.append(up)
            for n in range(2):
                u = [0 if _is_zero(a) else a / aw[n] for a in rW[n]]
                u[1] = u[1] + kap[n] * v0[n] * ca.dot(c[n], up) / aw[n]
                UW[n].append(u)
            # kept as leaves at the next stage's first kernel call (the later stages use them)
            keep = [up, *(a for n in range(2) for a in UW[n][-1] if not _is_zero(a))]
            if i == 0:
                keep += [Kinv, *g, *c, *v0]
        xp_new = xp + sum(co["m"][i] * Up[i] for i in range(4))
        err_p = sum((co["m"][i] - co["mhat"][i]) * Up[i] for i in range(4))
        ap = atol[:N_XP]
        err = ca.norm_inf(err_p / (ap + rtol * vmax(ca.fabs(xp), ca.fabs(xp_new))))
        coefs = []
        for n in range(2):
            # The weights' x_new and error are W_mat c0 + B diag(c) A^T (rank 4); the driver
            # forms them from these factors (driver.c: weight_error, weight_apply).
            cn = _comb(list(co["m"]), UW[n], base=True)
            ce = _comb(list(co["m"] - co["mhat"]), UW[n], base=False)
            coefs.append(ca.vertcat(*(ca.SX(a) for a in cn + ce)))
        (xp_new, err, cf1, cf2), _ = tr.flush([xp_new, err, *coefs])
        # the driver forms the stages' Kronecker factors from their Gaussians in its own
        # buffers (a kernel call each, stage 0's at the accepted point before: accept)
        outs = [xp_new, err, cf1, ca.horzcat(*gauss[0]), cf2, ca.horzcat(*gauss[1])]
        names = ["xp_new", "err_p", "c1", "phi1", "c2", "phi2"]
        return ca.Function("heli_step", [self.t, self.h, self.xp, *self.P, self.ws0, self.phi0, self.sw0, self.rs,
                                          self.r0, self.pp, self.pc, self.lat1, self.lat2, self.pm, self.atol, self.rtol],
                           outs, ["t", "h", "xp", "p1", "p2", "ws0", "phi0", "sw0", "rs", "r0", "pp", "pc", "lat1",
                                  "lat2", "pm", "atol", "rtol"], names)

    def stage_factors(self) -> ca.Function:
        """``heli_stagefac(t, h, pc, lat1, lat2) -> (rs, R1, R2)``: the reference values at the
        stage times 1..3 of a step of size h from t (the step takes them) and per network the
        Kronecker factor A of its time inputs there (3 columns), with which the driver contracts
        the weights before the step (precontract, weight_apply)."""
        co = ros_transformed()
        if co["alpha"][3] != 1.0:
            # the driver takes the last stage's reference values as the next step's stage 0's
            raise ValueError("the tableau's last stage time must be t + h exactly (alpha_4 = 1)")
        rds = [list(layout(m)["rdims"]) for m in DIMS]
        zref = self.cl.zref_fn()
        # the reference at the three stage times in one lane kernel (a fourth lane pads)
        ts = ca.vertcat(*(self.t + co["alpha"][i] * self.h for i in (1, 2, 3, 3)))
        r3 = lanes_kernel(self.f["ref"], 4, 3, f"{PREFIX}ref_lanes")(ts, self.pc)
        rs = [r3[:, i] for i in range(3)]
        # the time inputs of both networks at the three stage times: one Gaussian kernel (54 exp
        # in one vectorized loop) and one kernel for the six Kronecker products
        lat = ca.vertcat(self.lat1[rds[0], :], self.lat2[rds[1], :])
        phi = gauss_kernel(3 * lat.size1())(ca.vertcat(*(zref(r, self.pc) for r in rs)), ca.repmat(lat, 3, 1))
        R1, R2 = stage_kron_kernel(len(rds[0]), len(rds[1]))(phi)
        return ca.Function("heli_stagefac", [self.t, self.h, self.pc, self.lat1, self.lat2],
                           [r3, R1, R2],
                           ["t", "h", "pc", "lat1", "lat2"], ["rs", "R1", "R2"])

    def stage0(self) -> tuple[ca.Function, ca.Function]:
        """The Gaussians phi and the switching value sw of network 1 and of network 2 at
        (t, xp), with r the reference values at t (network 2's input also needs y1 = W1^T S1
        and sw1): a step's stage 0 for every attempt from (t, xp). The driver forms the
        Kronecker factors from phi and contracts the weights with them for the next step's
        stage 0, fused into the pass that updates the weights; the step takes phi and sw."""
        xp, y1, sw1, r = ca.MX.sym("xp", N_XP), ca.MX.sym("y1"), ca.MX.sym("sw1"), self.r0
        z1 = self.f["z1"](r, xp, self.pc)
        z2 = self.f["z2"](r, sw1, xp, y1, self.pc, self.lat1, self.pm)
        return (ca.Function("heli_fac1", [r, xp, self.pc, self.lat1],
                            [gaussians(z1, self.lat1, DIMS[0]), self.switching(0, z1)],
                            ["r", "xp", "pc", "lat1"], ["phi", "sw"]),
                ca.Function("heli_fac2", [r, xp, y1, sw1, self.pc, self.lat1, self.lat2, self.pm],
                            [gaussians(z2, self.lat2, DIMS[1]), self.switching(1, z2)],
                            ["r", "xp", "y1", "sw1", "pc", "lat1", "lat2", "pm"], ["phi", "sw"]))

    def reference(self) -> ca.Function:
        """``heli_ref(t, pc) -> r``: the reference values at t (the driver's, where no step
        formed them: at the start and after a step that landed on a breakpoint)."""
        return ca.Function("heli_ref", [self.t, self.pc], [self.f["ref"](self.t, self.pc)], ["t", "pc"], ["r"])

    def _jacobian(self, args):
        Jpp, g1, g2, c1, c2 = self.f["jac"](*args)
        return Jpp, (g1, g2), (c1, c2)

    def rhs(self) -> ca.Function:
        f, y = self.evaluate(self.t, self.x)
        return ca.Function("heli_rhs", [self.t, self.x, self.pp, self.pc, self.lat1, self.lat2, self.pm],
                           [f, y], ["t", "x", "pp", "pc", "lat1", "lat2", "pm"], ["xdot", "y"])

    def aux(self) -> ca.Function:
        """The logged signals (controller.AUX) from a logged sample (t, xp, y): the driver's
        heli_aux_series runs it over a whole log."""
        xp, y = ca.MX.sym("xp", N_XP), ca.MX.sym("y", 2)
        a = self.f["aux"](self.f["ref"](self.t, self.pc), xp, y[0], y[1], self.pp, self.pc, self.lat1, self.lat2,
                          self.pm)
        return ca.Function("heli_aux", [self.t, xp, y, self.pp, self.pc, self.lat1, self.lat2, self.pm],
                           [a], ["t", "xp", "y", "pp", "pc", "lat1", "lat2", "pm"], ["aux"])


@lru_cache(maxsize=1)
def functions() -> dict[str, ca.Function]:
    """The MX functions (built once per process)."""
    g = Generator()
    fac1, fac2 = g.stage0()
    return {"step": g.step(), "rhs": g.rhs(), "aux": g.aux(), "fac1": fac1, "fac2": fac2, "stagefac": g.stage_factors(),
            "ref": g.reference(),
            "contract1": contraction(DIMS[0]), "contract2": contraction(DIMS[1]),
            "gauss1": gauss_kernel(DIMS[0]), "gauss2": gauss_kernel(DIMS[1]),
            "switch1": switch_kernel(DIMS[0]), "switch2": switch_kernel(DIMS[1]),
            "factors1": factors_kernel(DIMS[0]), "factors2": factors_kernel(DIMS[1])}


def _header_defines() -> str:
    lines = [f"#define HELI_N_STATE {N_STATE}", f"#define HELI_N_XP {N_XP}", f"#define HELI_N1 {NODES[0]}",
             f"#define HELI_N2 {NODES[1]}", f"#define HELI_N_PP {len(PARAMETERS)}", f"#define HELI_N_PC {len(CTRL)}",
             f"#define HELI_D1 {DIMS[0]}", f"#define HELI_D2 {DIMS[1]}", f"#define HELI_N_AUX {len(AUX)}",
             f"#define HELI_N_REF {len(REF)}"]
    for n, m in enumerate(DIMS, start=1):
        lay = layout(m)
        lines += [f"#define HELI_NO{n} {lay['no']}", f"#define HELI_NI{n} {lay['ni']}",
                  f"#define HELI_ST{n} {lay['st']}", f"#define HELI_PRE{n} {lay['pre']}",
                  f"#define HELI_POST{n} {lay['post']}", f"#define HELI_NX{n} {lay['nx']}",
                  f"#define HELI_NR{n} {lay['nr']}",
                  f"#define HELI_NB{n} {len(lay['ndims'])}",
                  f"#define HELI_BDIMS{n} {{{', '.join(str(d) for d in lay['ndims'])}}}",
                  f"#define HELI_CONTRACT{n} {contraction(m).name()}", f"#define HELI_GAUSS{n} {gauss_kernel(m).name()}",
                  f"#define HELI_SWITCH{n} {switch_kernel(m).name()}",
                  f"#define HELI_FACTORS{n} {factors_kernel(m).name()}"]
    return "\n".join(lines) + "\n"


def _static_scalar_helpers(text: str) -> str:
    """CasADi's scalar helpers (x^2, |x|, sign, max) made static: as global symbols of a shared
    library they are called through the PLT and never inlined, about 150 calls a step (12.78 ->
    12.12 us an attempt). Only these: with all of CasADi's helpers static (copies, clears,
    dense products) the step took 15.4 us, as with -fno-semantic-interposition (docs/integration.md)."""
    return re.sub(r"^casadi_real (casadi_(?:sq|fabs|sign|fmax))\(", r"static casadi_real \1(", text, flags=re.M)


def generate(out_dir: Path | str, scenario: dict | None = None) -> list[Path]:
    """Write the generated C (closed_loop.c/.h), the driver, main.c and a Makefile to out_dir,
    and scenario.h (the numbers main.c runs) for the configuration ``scenario`` if given.

    The output depends only on the symbolic model and the lattice sizes, never on numeric
    configuration values, so the same files serve every configuration.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fns = functions()
    cg = ca.CodeGenerator("closed_loop.c", {"with_header": True, "casadi_real": "double", "casadi_int": "long long int",
                                            "verbose": False, "indent": 2})
    for f in fns.values():
        cg.add(f)
    tmp = out / ".gen"
    tmp.mkdir(exist_ok=True)
    cwd = os.getcwd()
    try:
        os.chdir(tmp)
        cg.generate()
    finally:
        os.chdir(cwd)
    written = []
    for name in ("closed_loop.c", "closed_loop.h"):
        text = (tmp / name).read_text()
        if name.endswith(".c"):
            text = _static_scalar_helpers(text)
        if name.endswith(".h"):
            text = text.replace("#ifdef __cplusplus\nextern \"C\" {", _header_defines() + "#ifdef __cplusplus\nextern \"C\" {", 1)
        (out / name).write_text(text)
        written.append(out / name)
    shutil.rmtree(tmp)
    for name in ("driver.c", "driver.h", "main.c", "Makefile"):
        shutil.copyfile(TEMPLATES / name, out / name)
        written.append(out / name)
    if scenario is not None:
        (out / "scenario.h").write_text(scenario_header(scenario))
        written.append(out / "scenario.h")
    return written


def scenario_header(cfg) -> str:
    """scenario.h for main.c: the numeric inputs of one configuration (a ``Config``) as C arrays."""
    inp, sim = cfg.packed, cfg.simulation
    arr = lambda name, v: f"static const double {name}[{max(len(v), 1)}] = {{{', '.join(repr(float(a)) for a in v) or '0'}}};"  # noqa: E731
    br = cfg.breakpoints(sim.t_final)
    lines = [f"/* scenario '{cfg.name}' generated by heli-sym from its configuration */",
             "#ifndef HELI_SCENARIO_H", "#define HELI_SCENARIO_H",
             arr("scn_pp", inp["pp"]), arr("scn_pc", inp["pc"]),
             arr("scn_lat1", inp["lat1"].T.ravel()), arr("scn_lat2", inp["lat2"].T.ravel()),  # column-major
             arr("scn_pm", inp["pm"]), arr("scn_x0", cfg.initial_state), arr("scn_breaks", br),
             arr("scn_bounds", [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]),
             f"#define SCN_N_BREAKS {len(br)}", f"#define SCN_T_FINAL {sim.t_final!r}",
             f"#define SCN_RTOL {sim.rtol!r}", f"#define SCN_ATOL {sim.atol!r}",
             f"#define SCN_ATOL_DQ {sim.atol_dq!r}", f"#define SCN_ATOL_W {sim.atol_w!r}",
             f"#define SCN_H0 {sim.h0!r}", f"#define SCN_H_MAX {sim.h_max!r}",
             f"#define SCN_LOG_DT {sim.log_dt!r}", f"#define SCN_MAX_STEPS {sim.max_steps}LL", "#endif", ""]
    return "\n".join(lines)


def source_hash(files: list[Path]) -> str:
    """SHA-256 over the generated sources (names and contents)."""
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


# --- compile and cache ---------------------------------------------------------------------
# -ffp-contract=fast: fused multiply-adds (ISO C mode turns them off); -fopenmp-simd: the
# driver's "omp simd" max reductions vectorize (no threads, no OpenMP runtime); on x86-64, 512-bit
# vectors where the CPU has them (measured 9 % faster per step than the 256-bit default). Not
# -fno-semantic-interposition: it lets gcc inline the exported kernels into the step, and libm's
# tanh (SSE code) then ran about 4x slower per call (perf): 15.6 against 13.5 us an attempt.
# -fno-math-errno -fno-trapping-math: nothing here reads errno or traps on floating-point
# exceptions (NaN is tested for explicitly), and gcc may then if-convert and inline more
# (1.3-1.8 % an attempt, docs/integration.md).
CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared", "-std=c99", "-ffp-contract=fast", "-fopenmp-simd",
          "-fno-math-errno", "-fno-trapping-math",
          *(("-mprefer-vector-width=512",) if platform.machine().lower() in ("x86_64", "amd64") else ()))


def compiler() -> str:
    """The system C compiler ($CC, else cc/gcc); BuildError if there is none."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang): install gcc or clang, or run "
                     "simulate/learn with --backend numpy")


def compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        raise BuildError(f"C compiler '{cc}' does not run: install gcc or clang, or run simulate/learn with "
                         f"--backend numpy") from None


def cache_dir() -> Path:
    """User cache directory for compiled libraries ($HELI_SYM_CACHE overrides)."""
    env = os.environ.get("HELI_SYM_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("heli-sym"))


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _verified_meta(meta: Path) -> dict | None:
    """The metadata of a cached library if its recorded checksum matches the library beside it
    (``libheli-<key>.so``), else None (missing, corrupt or truncated)."""
    import json

    try:
        d = json.loads(meta.read_text())
        return d if isinstance(d, dict) and d.get("sha256") == _sha256_file(meta.with_suffix(".so")) else None
    except (ValueError, OSError):
        return None


def _cached_build(root: Path, src: str) -> tuple[Path, str] | None:
    """A verified cached library built from the sources with hash ``src`` and our flags by
    any compiler: (path, compiler identity), or None."""
    for meta in sorted(root.glob("libheli-*.json")) if root.is_dir() else []:
        d = _verified_meta(meta)
        if d is not None and d.get("source") == src and d.get("flags") == list(CFLAGS):
            return meta.with_suffix(".so"), str(d.get("compiler"))
    return None


def build_library(src_dir: Path | None = None, quiet: bool = True) -> tuple[Path, dict]:
    """Generate (if needed), compile and cache the shared library; return its path and info.

    The cache key is SHA-256 of (generated sources, compiler identity, flags). A library
    whose recorded checksum does not match (corrupt or truncated) is rebuilt. Without a
    compiler, a verified library built earlier from the same sources and flags is used.
    Builds are serialized by a file lock and land by atomic rename, so concurrent runs are safe.
    """
    import json
    import tempfile
    import time

    from filelock import FileLock

    try:
        cc = compiler()
        cid = compiler_id(cc)
        no_cc = None
    except BuildError as exc:
        cc = cid = None
        no_cc = exc
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="heli-gen-") as tmp:
        files = generate(src_dir or tmp)
        gen_s = time.perf_counter() - t0
        src = source_hash([f for f in files if f.suffix in (".c", ".h")])
        root = cache_dir()
        if no_cc is not None:
            # no compiler here: a library built earlier from the same sources and flags will do
            hit = _cached_build(root, src)
            if hit is None:
                raise no_cc
            return hit[0], {"key": hit[0].stem[len("libheli-"):], "compiler": hit[1], "flags": list(CFLAGS),
                            "generate_s": gen_s, "compile_s": 0.0, "cached": True, "path": str(hit[0])}
        key = hashlib.sha256((src + cid + " ".join(CFLAGS)).encode()).hexdigest()[:24]
        root.mkdir(parents=True, exist_ok=True)
        lib = root / f"libheli-{key}.so"
        meta = root / f"libheli-{key}.json"
        info = {"key": key, "compiler": cid, "flags": list(CFLAGS), "generate_s": gen_s, "compile_s": 0.0,
                "cached": True, "path": str(lib)}
        with FileLock(str(root / f"libheli-{key}.lock"), timeout=600):
            if _verified_meta(meta) is not None:
                return lib, info
            t1 = time.perf_counter()
            srcs = [str(f) for f in files if f.name in ("closed_loop.c", "driver.c")]
            out_tmp = root / f".libheli-{key}.{os.getpid()}.so"
            cmd = [cc, *CFLAGS, "-o", str(out_tmp), *srcs, "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            except (OSError, subprocess.SubprocessError) as exc:
                raise BuildError(f"C compiler failed to run ({exc}); use --backend numpy") from None
            if proc.returncode != 0:
                out_tmp.unlink(missing_ok=True)
                first = ((proc.stderr or proc.stdout).strip().splitlines() or ["no message"])[0]
                raise BuildError(f"C compilation with {cc} failed (exit status {proc.returncode}: {first}); "
                                 f"run simulate/learn with --backend numpy")
            os.replace(out_tmp, lib)
            from ..io import atomic_write_text

            atomic_write_text(meta, json.dumps({"sha256": _sha256_file(lib), "compiler": cid, "flags": list(CFLAGS),
                                                "source": src}))
            info |= {"compile_s": time.perf_counter() - t1, "cached": False}
            return lib, info
