"""Exact translation of CasADi SX expressions into SymPy, for proofs and readable equations.

CasADi's own simplification cannot prove trigonometric or rational identities; SymPy can.
The translation walks the SX function's instruction list, so nothing is re-typed.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

_UNARY = {
    ca.OP_NEG: lambda a: -a, ca.OP_SIN: sp.sin, ca.OP_COS: sp.cos, ca.OP_TAN: sp.tan,
    ca.OP_EXP: sp.exp, ca.OP_LOG: sp.log, ca.OP_SQRT: sp.sqrt, ca.OP_SQ: lambda a: a**2,
    ca.OP_TWICE: lambda a: 2 * a, ca.OP_INV: lambda a: 1 / a, ca.OP_FABS: sp.Abs,
    ca.OP_SIGN: sp.sign, ca.OP_TANH: sp.tanh, ca.OP_ASSIGN: lambda a: a,
}
_BINARY = {
    ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b,
    ca.OP_POW: lambda a, b: a**b, ca.OP_CONSTPOW: lambda a, b: a**b,
}


def to_sympy(expr: ca.SX, symbols: list[ca.SX]) -> tuple[sp.Matrix, dict[str, sp.Symbol]]:
    """Translate an SX matrix whose free symbols are among ``symbols`` (vectors allowed).

    Returns the SymPy matrix (same shape) and the name -> Symbol map. Floating constants
    are kept as exact rationals of their binary value so that cancellations are exact.
    """
    flat = [s[i] for s in symbols for i in range(s.numel())]
    names = {str(s): sp.Symbol(str(s), real=True) for s in flat}
    f = ca.Function("to_sympy", flat, [ca.densify(expr)])
    work: dict[int, sp.Expr] = {}
    out = [sp.Integer(0)] * expr.numel()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        o = f.instruction_output(k)
        i = f.instruction_input(k)
        if op == ca.OP_INPUT:
            work[o[0]] = names[str(flat[i[0]])]
        elif op == ca.OP_CONST:
            work[o[0]] = sp.nsimplify(f.instruction_constant(k), rational=True)
        elif op == ca.OP_OUTPUT:
            out[o[1]] = work[i[0]]
        elif op in _UNARY:
            work[o[0]] = _UNARY[op](work[i[0]])
        elif op in _BINARY:
            work[o[0]] = _BINARY[op](work[i[0]], work[i[1]])
        else:
            raise NotImplementedError(f"CasADi operation {op} has no SymPy translation")
    rows = expr.size1()  # CasADi stores column-major
    return sp.Matrix(rows, expr.size2(), lambda i, j: out[j * rows + i]), names


def is_identically_zero(expr: ca.SX, symbols: list[ca.SX]) -> bool:
    """Symbolic proof that every entry of ``expr`` vanishes for all values of ``symbols``."""
    m, _ = to_sympy(expr, symbols)
    return all(sp.simplify(sp.expand_trig(sp.expand(e))) == 0 for e in m)


# --- readable equations -------------------------------------------------------------------
def _pretty_names(names: dict[str, sp.Symbol]) -> dict:
    from .signals import latex as signal_latex

    ren = {}
    for n, s in names.items():
        if n.startswith("sig_"):  # a network input named by its signal (heli_sym.model.signals)
            ren[s] = sp.Symbol(signal_latex(n[4:]), real=True)
            continue
        if n.startswith(("q_", "dq_", "tau_")):
            base, idx = n.split("_")
            sym = {"q": "q_{%d}", "dq": r"\dot q_{%d}", "tau": r"\tau_{%d}"}[base] % (int(idx) + 1)
            ren[s] = sp.Symbol(sym, real=True)
    return ren


def latex_of(expr: ca.SX, plant, extra: list[ca.SX] = (), simplify: bool = True) -> str:
    """LaTeX of a model expression, with q_1.. numbered as in the paper (``plant``: the
    PlantModel whose symbols it uses; ``extra``: more symbols it may contain)."""
    m, names = to_sympy(expr, [plant.q, plant.dq, plant.tau, plant.p, *extra])
    e = m[0] if m.shape == (1, 1) else m
    e = e.subs(_pretty_names(names))
    e = sp.simplify(e) if simplify else e
    # decimals, not the exact rationals of the proofs: 0.0003, not 3/10000 (6 significant digits)
    e = e.xreplace({r: sp.Float(r, 6) for r in e.atoms(sp.Rational) if r.q != 1 or abs(r.p) > 10**6})
    return sp.latex(e)
