"""The integration scheme is a W-method: it keeps order 3 with any approximation of the Jacobian.

The generated step relies on that (docs/integration.md): its Jacobian leaves out the networks'
dependence on the plant state (W^T dS/dx) and the time derivative of the right-hand side. Two
independent checks of the tableau in ``heli_sym.integrator``: the W-method order conditions over
Steihaug-Wolfbrandt trees (f vertices, and T vertices with one child for the Jacobian
approximation; ``heli_sym.integrator`` enumerates them, the counts are checked here against a count
by hand), and the observed order on a small problem with a deliberately wrong Jacobian, which
does not use the trees.
RODAS3 (Sandu et al. 1997), a classical Rosenbrock method of order 3 that needs the exact
Jacobian, is the counter-example both checks must reject.
"""

import numpy as np
import pytest

from heli_sym.integrator import has_T, residuals, stability, transformed, trees
from heli_sym import integrator  # noqa: E402

# RODAS3 in the same (Hairer-Wanner) form: alpha, Gamma with diagonal gamma, b
RODAS3 = (np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1.0, 0, 0, 0], [0.75, -0.25, 0.5, 0]]),
          np.array([[0.5, 0, 0, 0], [1.0, 0.5, 0, 0], [-0.25, -0.25, 0.5, 0], [1 / 12, 1 / 12, -2 / 3, 0.5]]),
          np.array([5 / 6, -1 / 6, -1 / 6, 0.5]))


def test_tree_count_and_classical_conditions():
    """1, 2, 5, 13 W-trees of order 1-4 (8 conditions for W-order 3): each rooted tree with its
    one-child vertices coloured f or T independently (for 4 vertices: the chain 2^3, the two
    trees with one such vertex 2 each, the bush 1); the f-only trees are the classical Runge-Kutta
    ones (1, 1, 2, 4)."""
    assert [len(trees(n)) for n in range(1, 5)] == [1, 2, 5, 13]
    assert [sum(not has_T(t) for t in trees(n)) for n in range(1, 5)] == [1, 1, 2, 4]
    assert len(set(trees(4))) == 13  # no tree twice


def test_tableau_satisfies_the_w_method_conditions():
    """ROS34PW2: all 8 conditions of W-order 3, the embedded solution those of W-order 2;
    RODAS3 fails the conditions with a T vertex (it is not a W-method)."""
    al, G = integrator.ROS_A, integrator.ROS_G
    assert np.max(np.abs(residuals(integrator.ROS_B, al, G, 3))) < 1e-14
    assert np.max(np.abs(residuals(integrator.ROS_BHAT, al, G, 2))) < 1e-14
    assert np.max(np.abs(residuals(integrator.ROS_BHAT, al, G, 3))) > 0.05  # the estimate is of order 2
    r = residuals(RODAS3[2], RODAS3[0], RODAS3[1], 3)
    assert np.max(np.abs(r)) == pytest.approx(1 / 6)


def test_stability_function_is_l_stable():
    """R(z) = 1 + z b^T (I - z (alpha + Gamma))^-1 1: |R| <= 1 on the imaginary axis, R(-inf) = 0,
    and the damping at the fast mode of the closed loop (h lambda ~ -7 at h = 1 ms)."""
    def R(z):
        return stability(integrator.ROS_A, integrator.ROS_G, integrator.ROS_B, z)

    assert max(abs(R(1j * y)) for y in np.logspace(-3, 5, 400)) <= 1 + 1e-12
    assert abs(R(-1e12)) < 1e-9
    assert abs(R(-7.0)) < 0.2
    for z in (-0.1, -0.01):  # order 3: R(z) - e^z = O(z^4)
        assert abs(R(z) - np.exp(z)) < 0.1 * abs(z) ** 4


def _f(t, y, forced):
    """A small stiff, nonlinear system (y(0) = (1, 0.5)); ``forced``: non-autonomous."""
    u = (np.sin(3 * t), np.cos(t)) if forced else (1.0, 0.3)
    return np.array([-20.0 * y[0] + y[1] ** 2 + u[0], y[0] * y[1] - 0.5 * y[1] + u[1]])


def _jac(t, y):
    return np.array([[-20.0, 2 * y[1]], [y[1], y[0] - 0.5]])


def _slopes(co, wrong: bool, forced: bool) -> np.ndarray:
    """Observed orders over [0, 1] with 64, 128, 256 steps of the transformed scheme, Jacobian
    exact or with a fixed O(1) error; errors against the scheme with the exact Jacobian at 4096
    steps. The time derivative f_t is left out, as in the generated step."""

    def run(co, n, wrong):
        h, y, t = 1.0 / n, np.array([1.0, 0.5]), 0.0
        E = np.array([[3.0, -2.0], [1.5, 4.0]])
        for _ in range(n):
            M = np.eye(2) / (h * co["gamma"]) - (_jac(t, y) + (E if wrong else 0.0))
            U = []
            for i in range(4):
                yi = y + sum(co["A"][i, j] * U[j] for j in range(i))
                F = _f(t + co["alpha"][i] * h, yi, forced) + sum(co["C"][i, j] / h * U[j] for j in range(i))
                U.append(np.linalg.solve(M, F))
            y = y + sum(co["m"][i] * U[i] for i in range(4))
            t += h
        return y

    ref = run(integrator.ros_transformed(), 4096, False)
    e = np.array([np.max(np.abs(run(co, n, wrong) - ref)) for n in (64, 128, 256)])
    return np.log2(e[:-1] / e[1:])


def test_order_3_survives_a_wrong_jacobian():
    """ROS34PW2 converges at order 3 with an O(1) error in the Jacobian, also without the f_t
    term on a forced problem; RODAS3 converges at order 3 with the exact Jacobian and drops to
    order 1 with the wrong one, which shows the check can fail."""
    ros, rodas = integrator.ros_transformed(), transformed(*RODAS3, RODAS3[2])
    for co, wrong, forced, lo, hi in ((ros, True, False, 2.6, 3.5), (ros, True, True, 2.6, 3.5),
                                      (rodas, False, False, 2.7, 3.5), (rodas, True, False, 0.5, 2.0)):
        s = _slopes(co, wrong, forced)
        assert np.all((s > lo) & (s < hi)), (co is ros, wrong, forced, s)
