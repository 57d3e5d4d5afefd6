"""Rosenbrock-W tableaus: their order conditions, stability function and transformed form.

A tableau is given in the Hairer-Wanner form: ``alpha`` (s x s, strictly lower), ``Gamma``
(s x s, lower, diagonal gamma), weights ``b`` (and an embedded ``b_hat``). A W-method keeps
its order with any approximation T of the Jacobian; its order conditions are indexed by
Steihaug-Wolfbrandt trees, whose vertices are either f (any number of children: derivatives
of f) or T (exactly one child: the Jacobian approximation). The exact solution has no T, so
every tree with a T vertex has target 0. All quantities here are dimensionless.
"""

from __future__ import annotations

import itertools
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


def transformed(al, G, b, b_hat) -> dict[str, np.ndarray]:
    """Coefficients of the transformed (J-product free) form, u_i = sum_j gamma_ij k_j:
    ``(I/(h gamma) - T) u_i = f(t + alpha_i h, x + sum A_ij u_j) + sum C_ij u_j / h``,
    ``x_new = x + sum m_i u_i``, error estimate ``sum (m_i - mhat_i) u_i``."""
    Gi = np.linalg.inv(G)
    return {"A": al @ Gi, "C": np.diag(np.diag(Gi)) - Gi, "m": np.asarray(b) @ Gi, "mhat": np.asarray(b_hat) @ Gi,
            "alpha": al.sum(axis=1), "gamma": float(G[0, 0])}
