"""The stability report of ``heli-sym analyze``: equations in LaTeX, numbers, verdicts and two
pictures, from the results of :func:`heli_sym.model.analysis.analyze`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..version import __version__
from ..io import atomic_write_text
from ..model.analysis import STATES, summary_json
from ..model.derivations import UnknownFunctions
from ..model.plant import PARAMETERS
from ..model.signals import Z1
from ..model.symbolic import latex_of
from .figures import legend_above, new_figure, savefig_atomic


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
    savefig_atomic(pole_zero_figure(lin), path)


def pole_zero_figure(lin: dict):
    """The pole-zero map of the hover linearization as a matplotlib figure."""
    fig, ax = new_figure(figsize=(6.5, 4.8))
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
    ax.grid(alpha=0.3)
    legend_above(ax, ncol=2)
    fig.suptitle("Hover linearization, outputs q1, q2", fontsize=11)
    return fig


def plot_phase_portrait(res: dict, path: Path) -> None:
    """Zero dynamics q3'' = phi(q3') with the equilibrium marked (PNG)."""
    savefig_atomic(phase_portrait_figure(res), path)


def phase_portrait_figure(res: dict):
    """The zero dynamics q3'' = phi(q3') with the equilibrium marked, as a matplotlib figure."""
    eq, pvec, zd = res["equilibrium"], res["pvec"], res["zd"]
    w = np.linspace(eq["dq3"] - 25, eq["dq3"] + 25, 401)
    phi = zd.phi.map(w.size)(np.zeros((3, w.size)), np.vstack([0 * w, 0 * w, w]),
                             np.repeat(pvec[:, None], w.size, axis=1))
    phi = np.asarray(phi).ravel()
    fig, ax = new_figure(figsize=(6.5, 4.8))
    ax.plot(w, phi, label=r"$\ddot q_3 = \varphi(\dot q_3)$ (outputs at rest)")
    ax.axhline(0, color="k", lw=0.6)
    ax.plot([eq["dq3"]], [0], "o", color="C3", label=f"equilibrium {eq['dq3']:.3f} rad/s")
    for x0 in (w[20], w[-20]):
        ax.annotate("", xy=(x0 + np.sign(np.interp(x0, w, phi)) * 4, 0), xytext=(x0, 0),
                    arrowprops={"arrowstyle": "->", "color": "C2"})
    ax.set_xlabel(r"$\dot q_3$ (rad/s)")
    ax.set_ylabel(r"$\ddot q_3$ (rad/s$^2$)")
    ax.grid(alpha=0.3)
    legend_above(ax, ncol=2)
    fig.suptitle(f"Rotor-speed zero dynamics, eigenvalue {res['eigenvalue']:.3f} 1/s", fontsize=11)
    return fig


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
        f"$f_1(z_1)$ (eq. 20, sign of the $\\bar c_{{11}}$ term corrected), $z_1$ = [{', '.join(Z1)}]: "
        "evaluable as `heli_sym.derive(heli_sym.Plant()).f1`. At hover "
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
