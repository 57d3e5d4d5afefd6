"""Stability analysis of the plant: python-control linearization, poles, transmission zeros,
the minimum-phase verdict and the report of ``heli-sym analyze`` (SPEC section 2)."""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import control
import numpy as np
import sympy as sp

from . import __version__
from .derivations import Z1_NAMES, Decomposition, UnknownFunctions, ZeroDynamics, property_check
from .io import atomic_write_text, savefig_atomic
from .model import PARAMETERS, Plant
from .sympy_bridge import to_sympy

OUTPUTS = ("q1", "q2")
STATES = ("q1", "q2", "q3", "dq1", "dq2", "dq3")


def nonlinear_system(plant: Plant, pvec: np.ndarray) -> control.NonlinearIOSystem:
    """The plant as ``control.nlsys``: states [q, q'], inputs tau, outputs [q1, q2]."""
    fwd = plant.forward

    def upd(t, x, u, params):
        return np.concatenate([x[3:], np.asarray(fwd(x[:3], x[3:], u, pvec)).ravel()])

    def out(t, x, u, params):
        return x[:2]

    return control.nlsys(upd, out, states=list(STATES), inputs=["tau1", "tau2"],
                         outputs=list(OUTPUTS), name="vario")


def casadi_linearization(plant: Plant, pvec: np.ndarray, x0: np.ndarray, u0: np.ndarray):
    """A, B, C, D at (x0, u0) from CasADi Jacobians of the symbolic model."""
    x = ca.vertcat(plant.q, plant.dq)
    f = ca.vertcat(plant.dq, plant.ddq)
    jac = ca.Function("lin", [x, plant.tau, plant.p], [ca.jacobian(f, x), ca.jacobian(f, plant.tau)])
    A, B = (np.asarray(m) for m in jac(x0, u0, pvec))
    C = np.zeros((2, 6))
    C[0, 0] = C[1, 1] = 1.0
    return A, B, C, np.zeros((2, 2))


def _classify_zeros(zeros: np.ndarray, tol: float = 1e-6) -> dict:
    finite = zeros[np.isfinite(zeros)]
    at_origin = finite[np.abs(finite) < tol]
    other = finite[np.abs(finite) >= tol]
    return {"finite": finite, "origin": at_origin, "other": other,
            "minimum_phase": bool(np.all(other.real < 0))}


def linearization_report(plant: Plant, pvec: np.ndarray, eq: dict, q3: float = 0.0) -> dict:
    """Linearize at the hover equilibrium and compare CasADi with control.linearize.

    ``q3`` (rad) fixes the rotor azimuth: the model depends on it only through m22(q3),
    so the LTI model is the frozen-azimuth linearization; the spread of the poles over a
    rotor revolution is reported too.
    """
    x0 = np.array([0.0, 0.0, q3, 0.0, 0.0, eq["dq3"]])
    u0 = np.array([eq["tau1"], eq["tau2"]])
    A, B, C, D = casadi_linearization(plant, pvec, x0, u0)
    lin = control.linearize(nonlinear_system(plant, pvec), x0, u0)
    scale = max(np.max(np.abs(A)), 1.0), max(np.max(np.abs(B)), 1.0)
    diff = {"A_max_rel": float(np.max(np.abs(lin.A - A)) / scale[0]),
            "B_max_rel": float(np.max(np.abs(lin.B - B)) / scale[1])}
    sys = control.ss(A, B, C, D)
    poles = np.sort_complex(sys.poles())
    zeros = np.sort_complex(sys.zeros())
    cls = _classify_zeros(zeros)
    # Independent check of each zero: the Rosenbrock system matrix loses rank there.
    R = lambda s: np.block([[s * np.eye(6) - A, -B], [C, D]])  # noqa: E731
    rank_drop = [float(np.linalg.svd(R(z), compute_uv=False)[-1]) for z in cls["finite"]]
    spread = []
    for q3s in np.linspace(0, np.pi / pvec[list(PARAMETERS).index("m22_k")], 9):
        Ai = casadi_linearization(plant, pvec, np.r_[x0[:2], q3s, x0[3:]], u0)[0]
        spread.append(np.linalg.eigvals(Ai))
    spread = np.array(spread)
    return {
        "x0": x0, "u0": u0, "A": A, "B": B, "C": C, "poles": poles, "zeros": zeros,
        "finite_zeros": cls["finite"], "zero_at_origin": cls["origin"], "other_zeros": cls["other"],
        "minimum_phase": cls["minimum_phase"], "casadi_vs_control": diff,
        "zero_min_singular_value": rank_drop,
        "pole_spread_over_azimuth": {"max_real": float(spread.real.max()), "min_real": float(spread.real.min())},
    }


def analyze(plant: Plant, pvec: np.ndarray, dq3_start: float = -120.0) -> dict:
    """Every derivation and check of SPEC section 2, as numbers (raises ConvergenceError)."""
    props = property_check(plant, pvec)
    dec = Decomposition(plant)
    dcheck = dec.check(pvec)
    zd = ZeroDynamics(plant)
    eq = zd.equilibrium(pvec, dq3_start)
    lam = zd.eigenvalue(pvec, eq["dq3"])
    lin = linearization_report(plant, pvec, eq)
    other = lin["other_zeros"]
    nearest = other[np.argmin(np.abs(other - lam))] if other.size else complex("nan")
    return {"plant": plant, "pvec": pvec, "props": props, "decomposition": dcheck, "dec": dec,
            "equilibrium": eq, "eigenvalue": lam, "lin": lin, "zd": zd,
            "zd_vs_zero": {"zero": nearest, "abs_diff": float(abs(nearest - lam))}}


def summary_json(res: dict) -> dict:
    """The JSON document of ``heli-sym analyze --json`` (fields fixed by issue 2)."""
    lin, eq = res["lin"], res["equilibrium"]
    pair = lambda zs: [[float(z.real), float(z.imag)] for z in zs]  # noqa: E731
    return {
        "equilibrium": {k: eq[k] for k in ("dq3", "tau1", "tau2", "residual")} | {"start": eq["start"]},
        "zero_dynamics": {"eigenvalue": res["eigenvalue"],
                          "nearest_transmission_zero": res["zd_vs_zero"]["zero"].real,
                          "abs_diff_to_transmission_zero": res["zd_vs_zero"]["abs_diff"]},
        "linearization": {"poles": pair(lin["poles"]), "transmission_zeros": pair(lin["finite_zeros"]),
                          "minimum_phase": lin["minimum_phase"],
                          "zero_at_origin": bool(lin["zero_at_origin"].size > 0),
                          "casadi_vs_control_linearize": lin["casadi_vs_control"]},
        "properties": {"skew_symmetry_max_abs": res["props"]["skew_symmetry"]["max_abs"],
                       "m22dot_minus_2d22_max_abs": res["props"]["m22dot_minus_2d22"]["max_abs"],
                       "skew_symmetry_symbolic": res["props"]["skew_symmetry"]["symbolic_zero"],
                       "m22dot_minus_2d22_symbolic": res["props"]["m22dot_minus_2d22"]["symbolic_zero"]},
        "decomposition": {"max_abs_residual": res["decomposition"]["max_abs_residual"]},
        "d_variant": res["plant"].d_variant,
        "version": __version__,
    }


# --- readable equations -------------------------------------------------------------------
def _pretty_names(names: dict[str, sp.Symbol]) -> dict:
    ren = {}
    for n, s in names.items():
        if n.startswith(("q_", "dq_", "tau_")):
            base, idx = n.split("_")
            sym = {"q": "q_{%d}", "dq": r"\dot q_{%d}", "tau": r"\tau_{%d}"}[base] % (int(idx) + 1)
            ren[s] = sp.Symbol(sym, real=True)
    return ren


def latex_of(expr: ca.SX, plant: Plant, extra: list[ca.SX] = ()) -> str:
    """LaTeX of a model expression, with q_1.. numbered as in the paper."""
    m, names = to_sympy(expr, [plant.q, plant.dq, plant.tau, plant.p, *extra])
    e = m[0] if m.shape == (1, 1) else m
    return sp.latex(sp.simplify(e.subs(_pretty_names(names))))


# --- pictures -----------------------------------------------------------------------------
def _multiplicities(pts: np.ndarray, tol: float = 1e-6) -> list[tuple[complex, int]]:
    """Distinct points of pts (within tol relative to their size, at least tol absolute) and
    how many times each occurs."""
    out: list[list] = []
    for v in np.asarray(pts, dtype=complex).ravel():
        for o in out:
            if abs(v - o[0]) <= tol * max(1.0, abs(o[0])):
                o[1] += 1
                break
        else:
            out.append([v, 1])
    return [(v, n) for v, n in out]


def plot_pole_zero(lin: dict, path: Path) -> None:
    """Pole-zero map of the hover linearization (PNG)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    p, z = lin["poles"], lin["finite_zeros"]
    ax.scatter(p.real, p.imag, marker="x", s=70, label="poles")
    ax.scatter(z.real, z.imag, marker="o", s=70, facecolors="none", edgecolors="C3", label="transmission zeros")
    # coincident points (e.g. repeated poles at the origin) are labelled with their count
    for pts, dy in ((p, 8), (z, -14)):
        for v, n in _multiplicities(pts):
            if n > 1:
                ax.annotate(f"x{n}" if pts is p else f"o{n}", (v.real, v.imag), textcoords="offset points",
                            xytext=(6, dy), fontsize=8)
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("Re (1/s)")
    ax.set_ylabel("Im (1/s)")
    ax.set_title("Hover linearization, outputs q1, q2")
    ax.legend()
    ax.grid(alpha=0.3)
    savefig_atomic(fig, path)


def plot_phase_portrait(res: dict, path: Path) -> None:
    """Zero dynamics q3'' = phi(q3') with the equilibrium marked (PNG)."""
    import matplotlib.pyplot as plt

    eq, pvec, zd = res["equilibrium"], res["pvec"], res["zd"]
    w = np.linspace(eq["dq3"] - 25, eq["dq3"] + 25, 401)
    phi = zd.phi.map(w.size)(np.zeros((3, w.size)), np.vstack([0 * w, 0 * w, w]),
                             np.repeat(pvec[:, None], w.size, axis=1))
    phi = np.asarray(phi).ravel()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(w, phi, label=r"$\ddot q_3 = \varphi(\dot q_3)$ (outputs at rest)")
    ax.axhline(0, color="k", lw=0.6)
    ax.plot([eq["dq3"]], [0], "o", color="C3", label=f"equilibrium {eq['dq3']:.3f} rad/s")
    for x0 in (w[20], w[-20]):
        ax.annotate("", xy=(x0 + np.sign(np.interp(x0, w, phi)) * 4, 0), xytext=(x0, 0),
                    arrowprops={"arrowstyle": "->", "color": "C2"})
    ax.set_xlabel(r"$\dot q_3$ (rad/s)")
    ax.set_ylabel(r"$\ddot q_3$ (rad/s$^2$)")
    ax.set_title(f"Rotor-speed zero dynamics, eigenvalue {res['eigenvalue']:.3f} 1/s")
    ax.legend()
    ax.grid(alpha=0.3)
    savefig_atomic(fig, path)


def _fmt_c(z: complex) -> str:
    return f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.6g}j"


def write_report(res: dict, out: Path) -> Path:
    """Write DIR/report.md with equations, numbers, verdicts, and the two pictures."""
    out.mkdir(parents=True, exist_ok=True)
    plot_pole_zero(res["lin"], out / "pole_zero.png")
    plot_phase_portrait(res, out / "zero_dynamics.png")
    P, lin, eq, props = res["plant"], res["lin"], res["equilibrium"], res["props"]
    dec = res["dec"]
    uf = UnknownFunctions(P)
    lines = [
        "# heli-sym stability analysis", "",
        f"heli-sym {__version__}, D variant `{P.d_variant}`. Every equation below is derived by "
        "the toolkit from the symbolic model and translated to LaTeX; none is retyped.", "",
        "## Plant", "",
        f"$$M(q) = {latex_of(P.M, P)}$$", "",
        f"$$D(q,\\dot q) = {latex_of(P.D, P)}$$", "",
        f"$$C(\\dot q) = {latex_of(P.C, P)}$$", "",
        "Parameters (defaults are the printed Vario numbers):", "",
        "| name | value | unit | meaning |", "|---|---|---|---|",
        *[f"| `{k}` | {v:.6g} | {PARAMETERS[k][1]} | {PARAMETERS[k][2]} |" for k, v in zip(PARAMETERS, res["pvec"])],
        "", "## Properties 1 and 2", "",
        "| check | symbolic proof (SymPy) | max abs at 500 random states |", "|---|---|---|",
        f"| $\\dot M - 2D$ skew: $N + N^T = 0$ | {props['skew_symmetry']['symbolic_zero']} | {props['skew_symmetry']['max_abs']:.3g} |",
        f"| $\\dot m_{{22}} - 2 d_{{22}} = 0$ | {props['m22dot_minus_2d22']['symbolic_zero']} | {props['m22dot_minus_2d22']['max_abs']:.3g} |",
        "", "The symbolic proof translates the CasADi expression exactly into SymPy and simplifies "
        "it to zero; the numeric check evaluates the same expression at random states.", "",
        "## Subsystem decomposition (eqs. 4-6)", "",
        "Derived by eliminating the coupled acceleration (Schur complement of $M$); the "
        "eliminated coefficient is proven zero symbolically.", "",
        *[f"- subsystem {s.index + 1}: effective inertia $a_{s.index + 1} = {latex_of(s.a, P)}$" for s in dec.subsystems],
        "",
        f"Compared with the full model's $M^{{-1}}(C\\tau - D\\dot q - G - H)$ at 500 random states "
        f"and inputs: max abs difference of the accelerations "
        f"**{res['decomposition']['max_abs_residual']:.3g}**.", "",
        "The printed eq. 6 lists the coupling term twice (once with $m_{23}$, once with "
        "$m_{23}/m_{22}$); the derivation keeps only the $m_{23}/m_{22}$ term.", "",
        "## Unknown functions", "",
        f"$f_1(z_1)$ (eq. 20, sign of the $\\bar c_{{11}}$ term corrected), $z_1$ = [{', '.join(Z1_NAMES)}]: "
        "evaluable as `heli_sym.derivations.UnknownFunctions(plant).f1`. At hover "
        f"(q1 = q1d = -0.2, rest at zero, q3' at the equilibrium) f1 = "
        f"{float(uf.f1([-0.2, 0, eq['dq3'], 0, -0.2, 0, 0], 1.0, res['pvec'])):.6g}, i.e. minus the hover collective "
        f"{eq['tau1']:.6g}.", "",
        "## Zero dynamics and hover equilibrium (eq. 64)", "",
        f"Rootfinder (CasADi Newton) on the full model with $\\ddot q = 0$, $\\dot q_1 = \\dot q_2 = 0$, "
        f"started at q3' = {eq['start']['dq3']} rad/s with the collectives that hold the outputs there:", "",
        "| quantity | value |", "|---|---|",
        f"| $\\dot q_3^*$ (rad/s) | {eq['dq3']:.9g} |",
        f"| $\\tau_1^*$ | {eq['tau1']:.9g} |",
        f"| $\\tau_2^*$ | {eq['tau2']:.3g} |",
        f"| residual max abs (rad/s^2) | {eq['residual']:.3g} |",
        f"| zero-dynamics eigenvalue $\\partial\\varphi/\\partial\\dot q_3$ (1/s) | {res['eigenvalue']:.9g} |",
        "", f"The paper states $\\dot q_3^* \\approx -124$ with a negative eigenvalue: "
        f"{'confirmed' if abs(eq['dq3'] + 124) < 1.5 and res['eigenvalue'] < 0 else 'NOT confirmed'}.", "",
        "![zero dynamics](zero_dynamics.png)", "",
        "## Linearization at hover (python-control)", "",
        f"States {', '.join(STATES)}; inputs tau1, tau2; outputs q1, q2; rotor azimuth frozen at "
        f"q3 = {lin['x0'][2]} rad. A and B from CasADi Jacobians; `control.linearize` of the "
        f"`control.nlsys` plant agrees to {lin['casadi_vs_control']['A_max_rel']:.2g} (A, relative) and "
        f"{lin['casadi_vs_control']['B_max_rel']:.2g} (B).", "",
        "| poles (1/s) | |", "|---|---|", *[f"| {_fmt_c(p)} | |" for p in lin["poles"]], "",
        "| transmission zeros (1/s) | smallest singular value of the system matrix there |", "|---|---|",
        *[f"| {_fmt_c(z)} | {sv:.2g} |" for z, sv in zip(lin["finite_zeros"], lin["zero_min_singular_value"])], "",
        f"Over a rotor revolution (m22 depends on q3) the real parts of the poles span "
        f"[{lin['pole_spread_over_azimuth']['min_real']:.4g}, {lin['pole_spread_over_azimuth']['max_real']:.4g}] 1/s: "
        "the yaw damping m22'(q3) q3' of the Coriolis term changes sign with the azimuth. These are "
        "frozen-azimuth poles only: at hover the coefficient oscillates at 2 m22_k |q3'*| (about 1030 "
        "rad/s, 164 Hz) and averages to zero over a revolution, so they say nothing about stability by "
        "themselves (a periodic system; the damping term's average, zero, is its value at q3 = 0, "
        "where the poles above were computed). The transmission "
        "zeros do not depend on the azimuth.", "",
        "**Verdict.** "
        + ("One zero sits at the origin: q3 is cyclic (no force depends on the azimuth at hover), so "
           "the rotor angle drifts with any constant speed error; it is the integral of the rotor "
           "speed, not a dynamic of its own, and does not make the system non-minimum phase in the "
           "sense that matters (the rotor speed). " if lin["zero_at_origin"].size else "")
        + ("The other zero(s) lie in the open left half-plane: the rotor-speed zero dynamics is "
           "**minimum phase** (in the rotor speed; with the zero at the origin the full zero dynamics "
           "[q3, q3'] is only weakly minimum phase, and q3 grows without bound, about -124.7 t rad, so "
           "Theorem 1's 'all signals bounded' holds for the rotor speed, not for the azimuth). "
           if lin["minimum_phase"] else "A zero lies in the right half-plane: **non-minimum phase**. ")
        + f"The nonzero transmission zero {_fmt_c(res['zd_vs_zero']['zero'])} and the zero-dynamics "
          f"eigenvalue {res['eigenvalue']:.6g} are two routes to one number; they differ by "
          f"{res['zd_vs_zero']['abs_diff']:.2g}.", "",
        "![pole-zero map](pole_zero.png)", "",
    ]
    return atomic_write_text(out / "report.md", "\n".join(lines) + "\n")


def write_json(res: dict, path: Path) -> Path:
    """Write the analyze JSON atomically."""
    return atomic_write_text(path, json.dumps(summary_json(res), indent=2) + "\n")
