"""What a simulation backend is, and the two there are.

A backend integrates the closed loop's full state ``x = [xp (7), W1, W2]`` (layout in
:mod:`heli_sym.control.vectors`) from ``t0`` to ``t1`` with the adaptive ROS34PW2 method
(:mod:`heli_sym.integrator`) and logs thinned samples ``(t, xp, y1, y2)``. The C backend
(:mod:`heli_sym.sim.c_backend`) calls the generated library; the NumPy backend
(:mod:`heli_sym.sim.numpy_backend`) is an independent implementation, the test oracle and the
benchmark peer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..control.vectors import N_XP


@dataclass
class Log:
    """Thinned samples gathered over the chunks of a run: times (s), plant states ``xp`` and the
    network outputs ``y = (W1^T S1, W2^T S2)``."""

    t: list = field(default_factory=list)
    xp: list = field(default_factory=list)
    y: list = field(default_factory=list)
    last: float = -1e300

    def arrays(self):
        """``(t, xp, y)`` as arrays of shapes (n,), (n, 7), (n, 2)."""
        if not self.t:
            return np.zeros(0), np.zeros((0, N_XP)), np.zeros((0, 2))
        return np.concatenate(self.t), np.concatenate(self.xp), np.concatenate(self.y)


class Backend(Protocol):
    """The interface :func:`heli_sym.sim.run.run` drives.

    ``inp`` is a configuration's ``Config.packed`` (the generated functions' numeric inputs),
    ``atol`` its ``Config.tolerances``; times in s.
    """

    name: str

    def rhs(self, t: float, x: np.ndarray, inp: dict) -> tuple[np.ndarray, np.ndarray]:
        """The full right-hand side ``xdot`` and the network outputs ``y`` at ``(t, x)``."""

    def advance(self, t0: float, t1: float, x: np.ndarray, h: float, inp: dict, atol: np.ndarray, rtol: float,
                h_max: float, h_restart: float, breaks, bounds, max_steps: int, log_dt: float, log: Log,
                stats: np.ndarray) -> tuple[int, float]:
        """Integrate ``x`` in place from ``t0`` to ``t1``, appending samples every ``log_dt`` to
        ``log``; return ``(status, next step size)``: status 0 ok, 1 a state NaN or outside
        ``bounds``, 2 step-size underflow or step budget exhausted. ``max_steps`` is a budget on
        the cumulative accepted steps ``stats[0]`` (the run passes ``ceil(max_steps_per_s t1) +
        1000``, or 2**62 for none). ``stats`` accumulates ``[steps, rejected, smallest step,
        largest step, t reached, failure detail]``; the detail (index 5) is 1 for a step-size
        underflow, 2 for the exhausted budget."""
