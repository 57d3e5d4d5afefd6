"""The VARIO helicopter on its test stand, symbolically (docs/model.md#plant, paper eqs. 1-2, 61-62).

``M(q) q'' + D(q, q') q' + G(q) + H(q') = C(q') tau`` with ``q = [q1 altitude (m), q2 yaw
(rad), q3 main-rotor azimuth (rad)]`` and ``tau = [tau1 main collective, tau2 tail
collective]``. Every constant is a named CasADi symbol; the printed Vario numbers are the
defaults. This module is the single source of truth: derivations, controller, generated C
and analysis all take their expressions from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import ConfigError

# name: (default, unit, meaning). The printed Vario values of paper eq. 62.
PARAMETERS: dict[str, tuple[float, str, str]] = {
    "m11": (7.5, "kg", "altitude inertia M11"),
    "m22_0": (0.43, "kg m^2", "constant part of M22(q3)"),
    "m22_1": (0.0003, "kg m^2", "amplitude of the cos^2 part of M22(q3)"),
    "m22_k": (4.143, "1", "azimuth frequency of M22: cos^2(-m22_k q3)"),
    "m23": (0.108, "kg m^2", "yaw / rotor coupling inertia M23"),
    "m33": (0.4993, "kg m^2", "rotor inertia M33"),
    "g1": (-77.259, "N", "gravity term G1"),
    "g3": (-2.642, "N m", "rotor torque term G3"),
    "h1": (-0.60, "N s/rad", "H1 = h1 q3'"),
    "h3": (-0.0001206, "N m s^2/rad^2", "H3 = h3 q3'^2"),
    "c11": (3.41, "N s^2/rad^2", "C11 = c11 q3'^2"),
    "c22": (-0.153, "N m s^2/rad^2", "C22 = c22 q3'^2"),
    "c31_1": (12.01, "N m s/rad", "C31 = c31_1 q3' + c31_0 (as simulated by the paper)"),
    "c31_0": (1.0e5, "N m", "constant part of C31"),
    "d_amp": (0.00062, "kg m^2", "printed D coefficient (variant 'printed' only)"),
    "d_freq": (8.29, "1", "printed D azimuth frequency (variant 'printed' only)"),
}

# Parameters that must be strictly positive for the model to be physical.
POSITIVE = ("m11", "m22_0", "m33")
D_VARIANTS = ("christoffel", "printed")


def default_parameters() -> dict[str, float]:
    """The printed Vario numbers, keyed by parameter name."""
    return {k: v[0] for k, v in PARAMETERS.items()}


def validate_parameters(values: dict[str, float], where: str = "parameter ") -> dict[str, float]:
    """Check names, types and physical validity; return a full parameter dict.

    ``where`` prefixes the parameter name in messages. Raises ConfigError naming the
    offending parameter and the reason.
    """
    full = default_parameters()
    for name, val in values.items():
        if name not in PARAMETERS:
            raise ConfigError(f"{where}{name}: unknown name (known: {', '.join(PARAMETERS)})")
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ConfigError(f"{where}{name}: not a number ({val!r})")
        if not math.isfinite(float(val)):
            raise ConfigError(f"{where}{name}: not finite ({val!r})")
        full[name] = float(val)
    for name in POSITIVE:
        if full[name] <= 0:
            raise ConfigError(f"{where}{name}: must be positive (mass or inertia), got {full[name]}")
    # M positive definite for every q3: m22(q3) ranges over [m22_0, m22_0 + m22_1].
    m22_min = min(full["m22_0"], full["m22_0"] + full["m22_1"])
    if m22_min <= 0:
        raise ConfigError(f"{where}m22_1: makes m22(q3) non-positive (min {m22_min})")
    if m22_min * full["m33"] - full["m23"] ** 2 <= 0:
        raise ConfigError(
            f"{where}m23: M is not positive definite (m22_min*m33 - m23^2 = "
            f"{m22_min * full['m33'] - full['m23'] ** 2:.4g} <= 0)"
        )
    return full


@dataclass(frozen=True)
class PlantModel:
    """Symbolic plant, parametric: ``q``, ``dq``, ``tau`` and ``p`` (the parameters in the order
    of PARAMETERS) are CasADi SX symbols. :class:`Plant` is the same with numbers filled in.

    ``d_variant`` is 'christoffel' (D derived from M, the default) or 'printed'
    (the paper's rounded coefficients d_amp, d_freq).
    """

    d_variant: str = "christoffel"

    def __post_init__(self):
        if self.d_variant not in D_VARIANTS:
            raise ConfigError(f"d_variant: must be one of {D_VARIANTS}, got {self.d_variant!r}")

    # --- symbols -------------------------------------------------------------------------
    @cached_property
    def q(self) -> ca.SX:
        return ca.SX.sym("q", 3)

    @cached_property
    def dq(self) -> ca.SX:
        return ca.SX.sym("dq", 3)

    @cached_property
    def tau(self) -> ca.SX:
        return ca.SX.sym("tau", 2)

    @cached_property
    def psym(self) -> dict[str, ca.SX]:
        return {name: ca.SX.sym(name) for name in PARAMETERS}

    @cached_property
    def p(self) -> ca.SX:
        """All parameters stacked in the order of PARAMETERS."""
        return ca.vertcat(*self.psym.values())

    def pvec(self, values: dict[str, float] | None = None) -> np.ndarray:
        """Numeric parameter vector in the order of ``p`` (defaults filled in)."""
        full = validate_parameters(values or {})
        return np.array([full[k] for k in PARAMETERS])

    # --- matrices ------------------------------------------------------------------------
    @cached_property
    def m22(self) -> ca.SX:
        P = self.psym
        return P["m22_0"] + P["m22_1"] * ca.cos(-P["m22_k"] * self.q[2]) ** 2

    @cached_property
    def M(self) -> ca.SX:
        P = self.psym
        z = ca.SX(0)
        return ca.vertcat(
            ca.horzcat(P["m11"], z, z),
            ca.horzcat(z, self.m22, P["m23"]),
            ca.horzcat(z, P["m23"], P["m33"]),
        )

    @cached_property
    def D_christoffel(self) -> ca.SX:
        """Coriolis matrix from Christoffel symbols of the first kind of M."""
        q, dq, M = self.q, self.dq, self.M
        dM = [ca.jacobian(M[:, j], q) for j in range(3)]  # dM[j][k, i] = dM_kj/dq_i
        D = ca.SX.zeros(3, 3)
        for k in range(3):
            for j in range(3):
                acc = ca.SX(0)
                for i in range(3):
                    c = 0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k])
                    acc += c * dq[i]
                D[k, j] = acc
        return D

    @cached_property
    def D_printed(self) -> ca.SX:
        """The paper's printed D: 0.00062 sin(-8.29 q3) times q3' or q2' (d32 = -d23)."""
        P = self.psym
        a = P["d_amp"] * ca.sin(-P["d_freq"] * self.q[2])
        D = ca.SX.zeros(3, 3)
        D[1, 1] = a * self.dq[2]
        D[1, 2] = a * self.dq[1]
        D[2, 1] = -a * self.dq[1]
        return D

    @cached_property
    def D(self) -> ca.SX:
        return self.D_christoffel if self.d_variant == "christoffel" else self.D_printed

    @cached_property
    def G(self) -> ca.SX:
        P = self.psym
        return ca.vertcat(P["g1"], 0, P["g3"])

    @cached_property
    def H(self) -> ca.SX:
        P, w = self.psym, self.dq[2]
        return ca.vertcat(P["h1"] * w, 0, P["h3"] * w**2)

    @cached_property
    def C(self) -> ca.SX:
        P, w = self.psym, self.dq[2]
        z = ca.SX(0)
        return ca.vertcat(
            ca.horzcat(P["c11"] * w**2, z),
            ca.horzcat(z, P["c22"] * w**2),
            ca.horzcat(P["c31_1"] * w + P["c31_0"], z),
        )

    # --- dynamics ------------------------------------------------------------------------
    @cached_property
    def ddq(self) -> ca.SX:
        """Forward dynamics q'' = M^-1 (C tau - D q' - G - H) (rad/s^2, m/s^2)."""
        rhs = self.C @ self.tau - self.D @ self.dq - self.G - self.H
        return ca.solve(self.M, rhs)

    @cached_property
    def forward(self) -> ca.Function:
        """CasADi Function (q, dq, tau, p) -> ddq."""
        return ca.Function("forward", [self.q, self.dq, self.tau, self.p], [self.ddq],
                           ["q", "dq", "tau", "p"], ["ddq"])

    @cached_property
    def matrices(self) -> ca.Function:
        """CasADi Function (q, dq, p) -> (M, D, G, H, C)."""
        return ca.Function("matrices", [self.q, self.dq, self.p],
                           [self.M, self.D, self.G, self.H, self.C],
                           ["q", "dq", "p"], ["M", "D", "G", "H", "C"])

    def subs_params(self, expr: ca.SX, values: dict[str, float] | None = None) -> ca.SX:
        """Substitute numeric parameter values into an expression."""
        return ca.substitute(expr, self.p, ca.DM(self.pvec(values)))


def plant(d_variant: str = "christoffel") -> PlantModel:
    """Build the parametric symbolic plant with D derived from M (default) or as printed."""
    return PlantModel(d_variant)


OUTPUTS = ("q1", "q2")
STATES = ("q1", "q2", "q3", "dq1", "dq2", "dq3")


def nonlinear_system(plant: PlantModel, pvec: np.ndarray):
    """The plant as ``control.nlsys``: states [q, q'], inputs tau, outputs [q1, q2]; ``pvec``
    the parameters in the order of PARAMETERS."""
    import control

    fwd = plant.forward

    def upd(t, x, u, params):
        return np.concatenate([x[3:], np.asarray(fwd(x[:3], x[3:], u, pvec)).ravel()])

    def out(t, x, u, params):
        return x[:2]

    return control.nlsys(upd, out, states=list(STATES), inputs=["tau1", "tau2"],
                         outputs=list(OUTPUTS), name="vario")


class Plant:
    """The VARIO helicopter on its test stand with numeric parameters, symbolically.

    ``M(q) q'' + D(q, q') q' + G(q) + H(q') = C(q') tau``. The expressions are CasADi SX in
    the symbols ``q`` (m, rad, rad: altitude, yaw, rotor azimuth), ``dq`` (their rates) and
    ``tau`` (the two collectives), with ``q[0]`` the paper's ``q1``. ``model`` is the parametric
    :class:`PlantModel` they come from (every constant a symbol, see docs/model.md).

    Parameters
    ----------
    params : dict, optional
        Plant constants by name (``heli_sym.model.plant.PARAMETERS``: name, default, unit);
        missing ones take the printed Vario values.
    d_variant : {"christoffel", "printed"}
        ``D`` derived from ``M`` (default) or the paper's printed coefficients.

    Raises
    ------
    ConfigError
        An unknown name, a non-finite value, or constants that make ``M`` not positive definite.

    Examples
    --------
    >>> import casadi as ca
    >>> from heli_sym import Plant
    >>> p = Plant({"m11": 7.2})
    >>> p.params["m11"], p.M.shape
    (7.2, (3, 3))
    >>> ca.Function("G", [p.q], [p.G])([0, 0, 0]).full().ravel().tolist()
    [-77.259, 0.0, -2.642]
    """

    def __init__(self, params: dict[str, float] | None = None, d_variant: str = "christoffel"):
        self.model = plant(d_variant)
        self.params = validate_parameters(dict(params or {}))
        self.pvec = np.array([self.params[k] for k in PARAMETERS])

    @classmethod
    def from_config(cls, config) -> "Plant":
        """The true plant of a :class:`heli_sym.Config`: its ``plant`` constants and its ``d_variant``.

        >>> import heli_sym
        >>> heli_sym.Plant.from_config(heli_sym.load_config(overrides={"plant.m11": 7.2})).params["m11"]
        7.2
        """
        if not (hasattr(config, "params") and hasattr(config, "plant")):  # the model sits below config
            raise TypeError(f"Plant.from_config: expected a heli_sym.Config, got {type(config).__name__}")
        return cls(config.params, d_variant=config.plant.d_variant)

    def _num(self, expr: ca.SX) -> ca.SX:
        return ca.substitute(expr, self.model.p, ca.DM(self.pvec))

    @property
    def d_variant(self) -> str:
        """``'christoffel'`` or ``'printed'``."""
        return self.model.d_variant

    @property
    def q(self) -> ca.SX:
        """Generalized coordinates ``[q1 (m), q2 (rad), q3 (rad)]`` (SX, 3 x 1)."""
        return self.model.q

    @property
    def dq(self) -> ca.SX:
        """Their rates ``[q1' (m/s), q2' (rad/s), q3' (rad/s)]`` (SX, 3 x 1)."""
        return self.model.dq

    @property
    def tau(self) -> ca.SX:
        """Inputs ``[tau1 main collective, tau2 tail collective]`` (SX, 2 x 1, dimensionless)."""
        return self.model.tau

    @cached_property
    def M(self) -> ca.SX:
        """Inertia matrix ``M(q)`` (kg, kg m^2), 3 x 3."""
        return self._num(self.model.M)

    @cached_property
    def D(self) -> ca.SX:
        """Coriolis matrix ``D(q, q')``, 3 x 3."""
        return self._num(self.model.D)

    @cached_property
    def G(self) -> ca.SX:
        """Gravity and rotor-torque terms ``G`` (N, N m), 3 x 1."""
        return self._num(self.model.G)

    @cached_property
    def H(self) -> ca.SX:
        """Friction terms ``H(q')`` (N, N m), 3 x 1."""
        return self._num(self.model.H)

    @cached_property
    def C(self) -> ca.SX:
        """Input matrix ``C(q')`` (N, N m per unit collective), 3 x 2."""
        return self._num(self.model.C)

    @cached_property
    def ddq(self) -> ca.SX:
        """Forward dynamics ``q'' = M^-1 (C tau - D q' - G - H)`` (m/s^2, rad/s^2), SX in q, dq, tau."""
        return self._num(self.model.ddq)

    @cached_property
    def forward_dynamics(self) -> ca.Function:
        """CasADi Function ``(q, dq, tau) -> ddq`` (units as :attr:`ddq`)."""
        return ca.Function("forward_dynamics", [self.q, self.dq, self.tau], [self.ddq],
                           ["q", "dq", "tau"], ["ddq"])

    def nlsys(self):
        """The plant as a python-control ``NonlinearIOSystem``: states ``q1 q2 q3 dq1 dq2 dq3``,
        inputs ``tau1 tau2``, outputs ``q1 q2``; time in s."""
        return nonlinear_system(self.model, self.pvec)

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.params.items() if v != PARAMETERS[k][0]}
        return f"Plant({changed or ''}{', ' if changed else ''}d_variant={self.d_variant!r})"
