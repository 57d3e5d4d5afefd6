"""The signals the networks take, named once for the whole package.

``Z1`` and ``Z2`` are the inputs of networks 1 and 2 in the order of their lattices (paper,
simulation section; docs/controller.md). ``SIGNALS`` gives each name its meaning and unit, and
``LABELS`` a short plotting label. The derivations (``f1(z1)``, ``f2(z2)``), the closed loop,
the configuration's range checks and the reports all take the names from here.
"""

from __future__ import annotations

# name: (meaning, unit, label for tables and plots)
SIGNALS: dict[str, tuple[str, str, str]] = {
    "q1": ("altitude", "m", "q1"),
    "q2": ("yaw angle", "rad", "q2"),
    "q3": ("main-rotor azimuth (raw, or its phase cos(2 m22_k q3) where configured)", "rad", "q3 input"),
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
}

Z1: tuple[str, ...] = ("q1", "dq1", "dq3", "ddq3", "q1d", "dq1d", "ddq1d")
Z2: tuple[str, ...] = ("tau1", "q2", "dq2", "dq2d", "ddq2d", "q2d", "q3", "dq3", "ddq3")
INPUTS: tuple[tuple[str, ...], tuple[str, ...]] = (Z1, Z2)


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
    dots = len(name) - len(name.lstrip("d"))
    body = name[dots:]  # q1, q1d
    acc = {0: "", 1: r"\dot ", 2: r"\ddot "}[dots]
    return rf"{acc}q_{{{body[1:]}}}"
