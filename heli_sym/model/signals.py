"""The signals of the closed loop a network may take, named once for the whole package.

``SIGNALS`` gives each name its meaning, unit and a short plotting label; a network's inputs
are any of them (``[network] inputs1``/``inputs2`` of the configuration, docs/configuration.md).
``Z1`` and ``Z2`` are the arguments of the unknown functions ``f1(z1)`` and ``f2(z2)`` of the
derivations (paper, eqs. 20 and 39; docs/model.md), with the raw azimuth ``q3``: the true
``f_i`` are always evaluated along them, whatever the networks take.
"""

from __future__ import annotations

# name: (meaning, unit, label for tables and plots)
SIGNALS: dict[str, tuple[str, str, str]] = {
    "q1": ("altitude", "m", "q1"),
    "q2": ("yaw angle", "rad", "q2"),
    "q3": ("main-rotor azimuth (raw)", "rad", "q3"),
    "dq1": ("altitude rate", "m/s", "q1'"),
    "dq2": ("yaw rate", "rad/s", "q2'"),
    "dq3": ("rotor speed", "rad/s", "q3'"),
    "ddq3": ("rotor acceleration from the derivative filter", "rad/s^2", "q3''"),
    "tau1": ("main collective (the controller's first output)", "1", "tau1"),
    "q1d": ("altitude reference", "m", "q1d"),
    "dq1d": ("altitude reference rate", "m/s", "q1d'"),
    "ddq1d": ("altitude reference acceleration", "m/s^2", "q1d''"),
    "q2d": ("yaw reference", "rad", "q2d"),
    "dq2d": ("yaw reference rate", "rad/s", "q2d'"),
    "ddq2d": ("yaw reference acceleration", "rad/s^2", "q2d''"),
    "cos_psi": ("rotor phase embedding cos(psi), psi = 2 m22_k q3 (nominal m22_k)", "1", "cos psi"),
    "sin_psi": ("rotor phase embedding sin(psi), psi = 2 m22_k q3 (nominal m22_k)", "1", "sin psi"),
}

Z1: tuple[str, ...] = ("q1", "dq1", "dq3", "ddq3", "q1d", "dq1d", "ddq1d")
Z2: tuple[str, ...] = ("tau1", "q2", "dq2", "dq2d", "ddq2d", "q2d", "q3", "dq3", "ddq3")
# the signals that depend on the first network's output (network 1 cannot take them: an
# algebraic loop, tau1 = -k1 s1 - W1^T S1(z1(tau1)))
OUTPUT_SIGNALS: tuple[str, ...] = ("tau1",)


def labels(names: tuple[str, ...]) -> tuple[str, ...]:
    """Short labels of signal names (for tables and plot axes)."""
    return tuple(SIGNALS[n][2] for n in names)


def unit(name: str) -> str:
    """The unit of a signal, e.g. ``'rad/s'`` for ``'dq3'``."""
    return SIGNALS[name][1]


def latex(name: str) -> str:
    """LaTeX of a signal name: ``dq1`` -> ``\\dot q_{1}``, ``ddq2d`` -> ``\\ddot q_{2d}``, ``tau1`` -> ``\\tau_{1}``."""
    if name.startswith("tau"):
        return rf"\tau_{{{name[3:]}}}"
    if name.endswith("_psi"):
        return rf"\{name[:3]}\psi"
    dots = len(name) - len(name.lstrip("d"))
    body = name[dots:]  # q1, q1d
    acc = {0: "", 1: r"\dot ", 2: r"\ddot "}[dots]
    return rf"{acc}q_{{{body[1:]}}}"
