"""Derivations taken automatically from the symbolic plant (docs/model.md).

Everything here is computed from :mod:`heli_sym.model`; nothing is retyped from the paper.
Each derivation has a check in ``tests/`` that compares it with an independent computation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import ConvergenceError
from .plant import PlantModel
from .signals import Z1, Z2
from .symbolic import is_identically_zero


def time_derivative(expr: ca.SX, plant: PlantModel, ddq: ca.SX | None = None) -> ca.SX:
    """d/dt of an expression of (q, dq): chain rule along q' (and q'' if given)."""
    out = ca.jtimes(expr, plant.q, plant.dq)
    if ddq is not None:
        out += ca.jtimes(expr, plant.dq, ddq)
    return out




# --- Properties 1 and 2 ------------------------------------------------------------------
def skew_matrix(plant: PlantModel) -> ca.SX:
    """N = M' - 2D; Property 1 says N + N^T = 0."""
    return time_derivative(plant.M, plant) - 2 * plant.D


def property_expressions(plant: PlantModel) -> dict[str, ca.SX]:
    """Expressions that Properties 1 and 2 claim to vanish identically."""
    N = skew_matrix(plant)
    return {
        "skew_symmetry": N + N.T,
        "m22dot_minus_2d22": time_derivative(plant.M[1, 1], plant) - 2 * plant.D[1, 1],
    }


def property_check(plant: PlantModel, pvec: np.ndarray, n: int = 500, seed: int = 0) -> dict:
    """Check Properties 1, 2: symbolically, and numerically at ``n`` random states.

    Returns the symbolic verdicts and the largest absolute value found numerically.
    """
    exprs = property_expressions(plant)
    rng = np.random.default_rng(seed)
    out = {}
    for name, e in exprs.items():
        f = ca.Function("f", [plant.q, plant.dq, plant.p], [e]).map(n)
        Q = rng.uniform(-np.pi, np.pi, (3, n)) * np.array([[0.5], [1], [4]])
        DQ = rng.uniform(-1, 1, (3, n)) * np.array([[1], [2], [150]])
        vals = np.asarray(f(Q, DQ, np.repeat(pvec[:, None], n, axis=1)))
        out[name] = {"symbolic_zero": is_identically_zero(e, [plant.q, plant.dq, plant.p]), "max_abs": float(np.max(np.abs(vals)))}
    return out


# --- Subsystem decomposition (eqs. 4-6) --------------------------------------------------
@dataclass(frozen=True)
class Subsystem:
    """One decomposed subsystem ``a q_i'' + n = b tau_i`` (other inputs inside n)."""

    index: int          # 0, 1, 2 for q1, q2, q3
    a: ca.SX            # effective inertia (Schur complement of M)
    n: ca.SX            # drift: everything else, including the other channel's input
    b: ca.SX            # input gain of the channel's own input (0 for q3, which has none)
    residual: ca.SX     # a q_i'' + n - b tau_i as a function of (q, dq, ddq_i, tau)


class Decomposition:
    """Eliminate the coupled accelerations of ``M q'' = rhs`` (Schur complements).

    Subsystem i is row i minus M_ij / M_jj times row j for the coupled partner j
    (q2 <-> q3); q1 is already decoupled. ``ddq_i`` symbols stand for the accelerations.
    """

    def __init__(self, plant: PlantModel):
        self.plant = plant
        self.acc = ca.SX.sym("ddq", 3)
        P = plant
        # E(q, dq, ddq, tau) = M ddq + D dq + G + H - C tau = 0
        self.E = P.M @ self.acc + P.D @ P.dq + P.G + P.H - P.C @ P.tau

    def _eliminate(self, i: int, j: int | None) -> ca.SX:
        """Row i with partner acceleration j eliminated (its coefficient proven zero)."""
        if j is None:
            return self.E[i]
        M = self.plant.M
        r = self.E[i] - M[i, j] / M[j, j] * self.E[j]
        coeff = ca.jacobian(r, self.acc[j])
        if not is_identically_zero(coeff, [self.plant.q, self.plant.p]):
            raise AssertionError(f"elimination of ddq{j + 1} from row {i + 1} left a coefficient")
        return ca.substitute(r, self.acc[j], 0)

    @cached_property
    def subsystems(self) -> list[Subsystem]:
        partner = {0: None, 1: 2, 2: 1}
        own_input = {0: 0, 1: 1, 2: 0}  # q3 is driven by tau1 through c31
        subs = []
        for i in range(3):
            r = self._eliminate(i, partner[i])
            a = ca.jacobian(r, self.acc[i])
            n = ca.substitute(r, self.acc[i], 0)
            k = own_input[i]
            b = -ca.jacobian(n, self.plant.tau[k])
            if i != 2:
                n = ca.substitute(n, self.plant.tau[k], 0)
            else:
                b = ca.SX(0)  # q3 has no input of its own; tau1 stays in n
            subs.append(Subsystem(i, ca.simplify(a), n, b, r))
        return subs

    @cached_property
    def ddq(self) -> ca.SX:
        """Accelerations from the decomposed subsystems, each solved on its own.

        Subsystem i contains only ddq_i after elimination, so ddq_i = -n_i / a_i
        (with the channel input added back).
        """
        out = []
        for s in self.subsystems:
            k = {0: 0, 1: 1, 2: 0}[s.index]
            own = s.b * self.plant.tau[k] if s.index != 2 else 0
            out.append((own - s.n) / s.a)
        return ca.vertcat(*out)

    def check(self, pvec: np.ndarray, n: int = 500, seed: int = 1) -> dict:
        """Largest |ddq_decomposed - ddq_full| over n random states and inputs."""
        P = self.plant
        others = [ca.vertcat(*[self.acc[j] for j in range(3) if j != s.index]) for s in self.subsystems]
        only_own = [ca.depends_on(s.residual, o) for s, o in zip(self.subsystems, others)]
        f = ca.Function("d", [P.q, P.dq, P.tau, P.p], [self.ddq - P.ddq]).map(n)
        rng = np.random.default_rng(seed)
        Q = rng.uniform(-np.pi, np.pi, (3, n))
        DQ = rng.uniform(-1, 1, (3, n)) * np.array([[1], [2], [150]])
        T = rng.uniform(-1e-3, 1e-3, (2, n))
        r = np.asarray(f(Q, DQ, T, np.repeat(pvec[:, None], n, axis=1)))
        return {"max_abs_residual": float(np.max(np.abs(r))), "coupled_acc_eliminated": not any(only_own)}


# --- Unknown functions f1, f2 (eqs. 20, 39) ----------------------------------------------
class UnknownFunctions:
    """f1(z1) and f2(z2) of the true plant, derived from the decomposition.

    For channel i with ``a q_i'' + n = b tau_i`` and sign ``sg = sign(b)`` the Lyapunov
    function ``V = a s^2 / (2 sg b)`` gives ``V' = sg s (tau - u)`` plus a term that is
    non-positive once ``b'`` is replaced by its bound ``cbar = |b'|``, with

        u = (a q_ir'' + n - a' s / 2) / b - sg s a cbar / (2 b^2),  f_i = -sg u.

    This reproduces eq. 20 with the sign of the cbar term corrected (the printed '+' makes
    eq. 21 false) and eq. 39 with ``s2`` for the printed ``s2^2``; see docs/deviations.md.
    ``gamma`` (1/s) enters through the reference velocity ``q_ir' = q_id' - gamma e_i``.
    """

    def __init__(self, plant: PlantModel):
        self.plant = plant
        self.dec = Decomposition(plant)
        self.gamma = ca.SX.sym("gamma")
        self.ddq3 = ca.SX.sym("ddq3_in")
        self.ref = ca.SX.sym("ref", 3)  # q_id, q_id', q_id''

    def _channel(self, i: int) -> ca.SX:
        P, sub = self.plant, self.dec.subsystems[i]
        a, n, b = sub.a, sub.n, sub.b
        # Accelerations other than q3'' never appear after elimination; q3'' enters cbar.
        ddq = ca.vertcat(0, 0, self.ddq3)
        e = P.q[i] - self.ref[0]
        de = P.dq[i] - self.ref[1]
        s = de + self.gamma * e
        ddq_r = self.ref[2] - self.gamma * de
        adot = time_derivative(a, P)
        bdot = time_derivative(b, P, ddq)
        cbar = ca.fabs(bdot)
        sg = ca.sign(b)
        u = (a * ddq_r + n - adot * s / 2) / b - sg * s * a * cbar / (2 * b**2)
        return -sg * u

    def _as_function(self, i: int, names: tuple[str, ...]) -> ca.Function:
        P = self.plant
        z = ca.SX.sym(f"z{i + 1}", len(names))
        sym = {"q1": P.q[0], "q2": P.q[1], "q3": P.q[2], "dq1": P.dq[0], "dq2": P.dq[1],
               "dq3": P.dq[2], "ddq3": self.ddq3, "tau1": P.tau[0]}
        sym |= {f"q{i + 1}d": self.ref[0], f"dq{i + 1}d": self.ref[1], f"ddq{i + 1}d": self.ref[2]}
        f = self._channel(i)
        old = ca.vertcat(*[sym[nm] for nm in names])
        f = ca.substitute(f, old, z)
        return ca.Function(f"f{i + 1}", [z, self.gamma, P.p], [f], [f"z{i + 1}", "gamma", "p"], [f"f{i + 1}"])

    @cached_property
    def f1(self) -> ca.Function:
        """f1(z1, gamma, p) with z1 = [q1, q1', q3', q3'', q1d, q1d', q1d'']."""
        return self._as_function(0, Z1)

    @cached_property
    def f2(self) -> ca.Function:
        """f2(z2, gamma, p) with z2 = [tau1, q2, q2', q2d', q2d'', q2d, q3, q3', q3'']."""
        return self._as_function(1, Z2)


# --- Zero dynamics (eq. 64) and the hover equilibrium ------------------------------------
class ZeroDynamics:
    """Rotor-speed dynamics with both outputs held at rest (s1 = s2 = 0, exact cancellation).

    With q1'' = q2'' = 0 and q2' = 0 the full model is linear in (q3'', tau1, tau2); solving
    it gives ``q3'' = phi(q3, q3')`` (eq. 64 as derived) and the inputs that hold the outputs.
    """

    def __init__(self, plant: PlantModel):
        P = self.plant = plant
        acc = ca.vertcat(0, 0, ca.SX.sym("a3"))
        unknowns = ca.vertcat(acc[2], P.tau)
        dq_hover = ca.vertcat(P.dq[0], 0, P.dq[2])
        E = P.M @ acc + P.D @ P.dq + P.G + P.H - P.C @ P.tau
        E = ca.substitute(E, P.dq, dq_hover)
        A = ca.jacobian(E, unknowns)
        rhs = -ca.substitute(E, unknowns, ca.DM.zeros(3))
        sol = ca.solve(A, rhs)
        self.phi = ca.Function("phi", [P.q, P.dq, P.p], [ca.substitute(sol[0], P.dq[0], 0)])
        self.inputs = ca.Function("hold", [P.q, P.dq, P.p], [ca.substitute(sol[1:], P.dq[0], 0)])

    def equilibrium(self, pvec: np.ndarray, dq3_start: float = -120.0, tol: float = 1e-10) -> dict:
        """Hover equilibrium of the full model: solve ddq = 0 for (q3', tau1, tau2).

        A CasADi Newton rootfinder starts from ``q3' = dq3_start`` (rad/s) with the
        collectives that hold the outputs there. Raises ConvergenceError with the residual
        if it does not converge; never reports an unconverged point.
        """
        P = self.plant
        x = ca.SX.sym("x", 3)  # dq3, tau1, tau2
        q0 = ca.DM.zeros(3)
        res = ca.substitute(P.ddq, ca.vertcat(P.dq, P.tau, P.p),
                            ca.vertcat(0, 0, x[0], x[1], x[2], ca.DM(pvec)))
        res = ca.substitute(res, P.q, q0)
        g = ca.Function("g", [x], [res])
        rf = ca.rootfinder("eq", "newton", g, {"abstol": tol, "max_iter": 50, "error_on_fail": False, "show_eval_warnings": False})
        tau0 = np.asarray(self.inputs(q0, [0, 0, dq3_start], pvec)).ravel()
        x0 = np.array([dq3_start, *tau0])
        try:
            xs = np.asarray(rf(x0)).ravel()
        except RuntimeError as exc:  # pragma: no cover - casadi raises only on hard errors
            raise ConvergenceError(f"equilibrium: rootfinder failed from dq3={dq3_start}: {exc}") from None
        resid = float(np.max(np.abs(np.asarray(g(xs)))))
        ok = rf.stats()["success"] and np.isfinite(resid) and resid < 1e3 * tol
        if not ok:
            raise ConvergenceError(
                f"equilibrium: rootfinder did not converge from dq3={dq3_start} rad/s "
                f"(residual {resid:.3g} after {rf.stats().get('iter_count', '?')} iterations)")
        return {"dq3": float(xs[0]), "tau1": float(xs[1]), "tau2": float(xs[2]), "residual": resid,
                "start": {"dq3": dq3_start, "tau1": float(x0[1]), "tau2": float(x0[2])}}

    def eigenvalue(self, pvec: np.ndarray, dq3: float) -> float:
        """d phi / d q3' at the equilibrium (1/s): the zero-dynamics eigenvalue."""
        P = self.plant
        J = ca.Function("J", [P.q, P.dq, P.p], [ca.jacobian(self.phi(P.q, P.dq, P.p), P.dq[2])])
        return float(J([0, 0, 0], [0, 0, dq3], pvec))


# --- everything at once, for a numeric plant ------------------------------------------------
class Derivations:
    """Every derivation of one plant, as CasADi SX expressions with its numbers filled in.

    Built by :func:`derive`. ``decomposition``: the three subsystems ``a_i q_i'' + n_i = b_i tau_i``
    (eqs. 4-6, :class:`Subsystem`); ``f1``, ``f2``: the unknown functions of eqs. 20 and 39 in the
    symbols ``z1``, ``z2`` (the networks' inputs, named in ``heli_sym.model.signals``) and
    ``gamma`` (1/s); ``zero_dynamics``: ``q3'' = phi(q3, q3')`` with both outputs at rest (eq. 64),
    in the plant's ``q``, ``dq``. See docs/model.md for each.

    Parameters
    ----------
    plant : heli_sym.Plant
        The plant whose numbers fill the expressions.

    Examples
    --------
    >>> import casadi as ca
    >>> from heli_sym import Plant, derive
    >>> d = derive(Plant())
    >>> [float(s.a) if s.a.is_constant() else "depends on q3" for s in d.decomposition]
    [7.5, 'depends on q3', 'depends on q3']
    >>> phi = ca.Function("phi", [d.plant.dq], [d.zero_dynamics])
    >>> abs(float(phi([0, 0, d.equilibrium()["dq3"]]))) < 1e-9
    True
    """

    def __init__(self, plant):
        self.plant = plant
        self._model, self._pvec = plant.model, plant.pvec
        self._dec = Decomposition(self._model)
        self._uf = UnknownFunctions(self._model)
        self._zd = ZeroDynamics(self._model)
        self.z1 = ca.SX.sym("z1", len(Z1))
        self.z2 = ca.SX.sym("z2", len(Z2))
        self.gamma = ca.SX.sym("gamma")
        self._eq = None

    def _num(self, e: ca.SX) -> ca.SX:
        return ca.substitute(e, self._model.p, ca.DM(self._pvec))

    @cached_property
    def decomposition(self) -> list[Subsystem]:
        """The q1, q2, q3 subsystems; ``residual`` is in the accelerations ``acc`` (SX 3 x 1)."""
        return [Subsystem(s.index, *(self._num(e) for e in (s.a, s.n, s.b, s.residual)))
                for s in self._dec.subsystems]

    @property
    def acc(self) -> ca.SX:
        """The acceleration symbols of the decomposition's residuals."""
        return self._dec.acc

    @cached_property
    def f1(self) -> ca.SX:
        """``f1(z1)`` (eq. 20), z1 = [q1, q1', q3', q3'', q1d, q1d', q1d'']; units of tau1."""
        return self._uf.f1(self.z1, self.gamma, self._pvec)

    @cached_property
    def f2(self) -> ca.SX:
        """``f2(z2)`` (eq. 39), z2 = [tau1, q2, q2', q2d', q2d'', q2d, q3, q3', q3'']; units of tau2."""
        return self._uf.f2(self.z2, self.gamma, self._pvec)

    @cached_property
    def zero_dynamics(self) -> ca.SX:
        """``phi(q3, q3')`` (rad/s^2) of the zero dynamics ``q3'' = phi`` (eq. 64)."""
        return self._zd.phi(self._model.q, self._model.dq, self._pvec)

    def equilibrium(self, dq3_start: float = -120.0) -> dict:
        """The hover equilibrium: ``dq3`` (rad/s), the collectives ``tau1``, ``tau2`` that hold it,
        and the ``residual`` (rad/s^2) of ``q'' = 0`` there. ConvergenceError (exit 4) if the Newton
        rootfinder started at ``dq3_start`` (rad/s) does not converge."""
        if self._eq is None or self._eq["start"]["dq3"] != dq3_start:
            self._eq = self._zd.equilibrium(self._pvec, dq3_start)
        return {k: self._eq[k] for k in ("dq3", "tau1", "tau2", "residual")}

    def eigenvalue(self, dq3_start: float = -120.0) -> float:
        """``d phi / d q3'`` at the equilibrium (1/s): negative means the zero dynamics is stable."""
        return self._zd.eigenvalue(self._pvec, self.equilibrium(dq3_start)["dq3"])

    def latex(self) -> dict[str, str]:
        """LaTeX (through SymPy) of ``M``, ``D``, ``G``, ``H``, ``C``, the subsystems' inertias
        ``a1``..``a3``, ``f1``, ``f2`` and ``zero_dynamics``, with the paper's ``q_1``, ``\\dot q_1``, ..."""
        from .symbolic import latex_of

        P, m = self.plant, self._model
        out = {k: latex_of(getattr(P, k), m) for k in ("M", "D", "G", "H", "C")}
        out |= {f"a{s.index + 1}": latex_of(s.a, m) for s in self.decomposition}
        z1 = ca.vertcat(*(ca.SX.sym("sig_" + n) for n in Z1))
        z2 = ca.vertcat(*(ca.SX.sym("sig_" + n) for n in Z2))
        out["f1"] = latex_of(self._uf.f1(z1, self.gamma, self._pvec), m, [z1, self.gamma], simplify=False)
        out["f2"] = latex_of(self._uf.f2(z2, self.gamma, self._pvec), m, [z2, self.gamma], simplify=False)
        out["zero_dynamics"] = latex_of(self.zero_dynamics, m, simplify=False)
        return out


def derive(plant) -> Derivations:
    """Derive the decomposition, ``f1``, ``f2`` and the zero dynamics of a :class:`heli_sym.Plant`.

    Parameters
    ----------
    plant : heli_sym.Plant
        The plant, with its numeric parameters.

    Returns
    -------
    Derivations
        SX expressions and the hover equilibrium; see :class:`Derivations`.

    Examples
    --------
    >>> from heli_sym import Plant, derive
    >>> d = derive(Plant())
    >>> round(d.equilibrium()["dq3"], 3), d.eigenvalue() < 0
    (-124.711, True)
    >>> d.f1.shape, d.z1.shape
    ((1, 1), (7, 1))
    """
    return Derivations(plant)
