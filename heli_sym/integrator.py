"""The integrator's method: Rosenbrock-W tableaus, their order conditions, stability function and
transformed form, and the tableau of ROS34PW2, the method of every closed-loop run.

A tableau is given in the Hairer-Wanner form: ``alpha`` (s x s, strictly lower), ``Gamma``
(s x s, lower, diagonal gamma), weights ``b`` (and an embedded ``b_hat``). A W-method keeps
its order with any approximation T of the Jacobian; its order conditions are indexed by
Steihaug-Wolfbrandt trees, whose vertices are either f (any number of children: derivatives
of f) or T (exactly one child: the Jacobian approximation). The exact solution has no T, so
every tree with a T vertex has target 0. All quantities here are dimensionless.
"""

from __future__ import annotations

import itertools
from fractions import Fraction
from functools import cache

import numpy as np


@cache
def trees(n: int) -> tuple:
    """All W-trees with n vertices, as nested tuples ``('f', child, ...)`` or ``('T', child)``
    (1, 2, 5, 13 of them for n = 1..4)."""
    if n == 1:
        return (("f",),)
    out = [("T", c) for c in trees(n - 1)]
    for parts in _partitions(n - 1, n - 1):
        combos = {tuple(sorted(c, key=repr)) for c in itertools.product(*(trees(p) for p in parts))}
        out += [("f",) + c for c in sorted(combos, key=repr)]
    return tuple(out)


def _partitions(n: int, m: int):
    """Partitions of n into parts of at most m, largest first."""
    if n == 0:
        yield ()
        return
    for k in range(min(n, m), 0, -1):
        for p in _partitions(n - k, k):
            yield (k,) + p


def has_T(t) -> bool:
    """Whether the tree has a T (Jacobian-approximation) vertex."""
    return t[0] == "T" or any(has_T(c) for c in t[1:])


def _size(t) -> int:
    return 1 + sum(_size(c) for c in t[1:])


def density(t) -> float:
    """The tree's density gamma(t) (the exact solution's coefficient is 1 / gamma(t))."""
    return _size(t) * float(np.prod([density(c) for c in t[1:]]))


def _stage_weights(t, al: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Elementary weights of the stages: f vertices through alpha, T vertices through Gamma."""
    if t[0] == "T":
        return G @ _stage_weights(t[1], al, G)
    v = np.ones(al.shape[0])
    for c in t[1:]:
        v = v * (al @ _stage_weights(c, al, G))
    return v


def residuals(b, al, G, order: int) -> np.ndarray:
    """``b^T Phi(t) - target`` over all W-trees with up to ``order`` vertices, in the order of
    ``trees``: the method has W-order p if the entries for trees of <= p vertices vanish
    (1 + 2 + 5 = 8 conditions for p = 3)."""
    return np.array([np.asarray(b) @ _stage_weights(t, al, G) - (0.0 if has_T(t) else 1.0 / density(t))
                     for n in range(1, order + 1) for t in trees(n)])


def stability(al, G, b, z: complex) -> complex:
    """The stability function R(z) = 1 + z b^T (I - z (alpha + Gamma))^-1 1 (z = h lambda)."""
    s = len(b)
    return complex(1 + z * np.asarray(b) @ np.linalg.solve(np.eye(s) - z * (al + G), np.ones(s)))


def _exact_inverse_lower(G: list[list[Fraction]]) -> list[list[Fraction]]:
    """The inverse of a lower-triangular matrix by forward substitution in exact arithmetic."""
    s = len(G)
    inv = [[Fraction(0)] * s for _ in range(s)]
    for j in range(s):
        for i in range(j, s):
            acc = Fraction(int(i == j)) - sum((G[i][k] * inv[k][j] for k in range(j, i)), Fraction(0))
            inv[i][j] = acc / G[i][i]
    return inv


def transformed(al, G, b, b_hat) -> dict[str, np.ndarray]:
    """Coefficients of the transformed (J-product free) form, u_i = sum_j gamma_ij k_j:
    ``(I/(h gamma) - T) u_i = f(t + alpha_i h, x + sum A_ij u_j) + sum C_ij u_j / h``,
    ``x_new = x + sum m_i u_i``, error estimate ``sum (m_i - mhat_i) u_i``.

    Computed exactly from the given floats (rational arithmetic) and rounded once, so the
    coefficients, and the generated C that embeds them, do not depend on the LAPACK build.
    """
    F = lambda a: [[Fraction(float(v)) for v in row] for row in np.atleast_2d(a)]  # noqa: E731
    alF, GF = F(al), F(G)
    Gi = _exact_inverse_lower(GF)
    s = len(GF)
    mat = lambda X, Y: [[sum((X[i][k] * Y[k][j] for k in range(s)), Fraction(0)) for j in range(s)]  # noqa: E731
                        for i in range(s)]
    vec = lambda v: [sum((Fraction(float(v[k])) * Gi[k][j] for k in range(s)), Fraction(0)) for j in range(s)]  # noqa: E731
    arr = lambda X: np.array([[float(v) for v in row] for row in X])  # noqa: E731
    C = [[(Gi[i][i] if i == j else Fraction(0)) - Gi[i][j] for j in range(s)] for i in range(s)]
    return {"A": arr(mat(alF, Gi)), "C": arr(C), "m": np.array([float(v) for v in vec(b)]),
            "mhat": np.array([float(v) for v in vec(b_hat)]),
            "alpha": np.array([float(sum(row, Fraction(0))) for row in alF]), "gamma": float(G[0][0])}


# ROS34PW2 (Rang & Angermann 2005: 4 stages, order 3, L-stable, embedded order 2) in the
# Hairer-Wanner form: Gamma (with diagonal gamma), alpha, b, b_hat.
ROS_GAMMA = 0.435866521508459
ROS_A = np.array([[0, 0, 0, 0], [8.7173304301691801e-01, 0, 0, 0],
                  [8.4457060015369423e-01, -1.1299064236484185e-01, 0, 0], [0, 0, 1.0, 0]])
ROS_G = np.array([[ROS_GAMMA, 0, 0, 0], [-8.7173304301691801e-01, ROS_GAMMA, 0, 0],
                  [-9.0338057013044082e-01, 5.4180672388095326e-02, ROS_GAMMA, 0],
                  [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, ROS_GAMMA]])
ROS_B = np.array([2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, ROS_GAMMA])
ROS_BHAT = np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01])


@cache
def _ros_transformed() -> dict[str, np.ndarray]:
    return transformed(ROS_A, ROS_G, ROS_B, ROS_BHAT)


def ros_transformed() -> dict[str, np.ndarray]:
    """ROS34PW2 in the transformed (J-product free) form (:func:`transformed`):
    ``(I/(h gamma) - J) u_i = f(t + alpha_i h, x + sum A_ij u_j) + sum C_ij u_j / h``,
    ``x_new = x + sum m_i u_i``, error ``sum (m_i - mhat_i) u_i``. Dimensionless."""
    return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in _ros_transformed().items()}
