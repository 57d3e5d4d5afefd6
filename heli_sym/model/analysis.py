"""Stability analysis of the plant: python-control linearization, poles, transmission zeros,
the minimum-phase verdict, and every derivation check of ``heli-sym analyze`` as numbers
(docs/model.md). The report itself is written by :mod:`heli_sym.reports.analysis`."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np

from ..version import __version__
from .derivations import Decomposition, ZeroDynamics, property_check
from .plant import OUTPUTS, PARAMETERS, STATES, PlantModel, nonlinear_system



def casadi_linearization(plant: PlantModel, pvec: np.ndarray, x0: np.ndarray, u0: np.ndarray):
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


def linearization_report(plant: PlantModel, pvec: np.ndarray, eq: dict, q3: float = 0.0) -> dict:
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
    sys = _hover_ss(A, B, C, D)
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


def analyze(plant: PlantModel, pvec: np.ndarray, dq3_start: float = -120.0) -> dict:
    """Every derivation and check of docs/model.md, as numbers (raises ConvergenceError)."""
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


def linearize(plant, equilibrium: dict | None = None, q3: float = 0.0) -> control.StateSpace:
    """The plant linearized at hover: the system ``heli-sym analyze`` reports.

    Parameters
    ----------
    plant : heli_sym.Plant
        The plant with its numeric parameters.
    equilibrium : dict, optional
        ``{"dq3": rad/s, "tau1": ..., "tau2": ...}``; default the hover equilibrium of
        ``heli_sym.derive(plant).equilibrium()``.
    q3 : float
        The frozen rotor azimuth (rad); the model depends on it only through ``m22(q3)``.

    Returns
    -------
    control.StateSpace
        States ``q1 q2 q3 dq1 dq2 dq3``, inputs ``tau1 tau2``, outputs ``q1 q2``; time in s.

    Examples
    --------
    >>> import numpy as np
    >>> from heli_sym import Plant, linearize
    >>> sys = linearize(Plant())
    >>> sys.output_labels, sys.nstates
    (['q1', 'q2'], 6)
    >>> bool(np.all(np.isfinite(sys.poles())))
    True
    """
    from .derivations import ZeroDynamics

    model, pvec = plant.model, plant.pvec
    eq = equilibrium if equilibrium is not None else ZeroDynamics(model).equilibrium(pvec)
    x0 = np.array([0.0, 0.0, q3, 0.0, 0.0, eq["dq3"]])
    return _hover_ss(*casadi_linearization(model, pvec, x0, np.array([eq["tau1"], eq["tau2"]])))


def _hover_ss(A, B, C, D) -> control.StateSpace:
    return control.ss(A, B, C, D, states=list(STATES), inputs=["tau1", "tau2"], outputs=list(OUTPUTS),
                      name="vario_hover")
