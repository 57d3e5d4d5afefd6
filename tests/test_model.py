"""The symbolic plant against independent numeric constructions."""

import casadi as ca
import numpy as np
import pytest

from heli_sym.errors import ConfigError
from heli_sym.model.plant import PARAMETERS, plant, validate_parameters


def _m22(q3, p):
    return p["m22_0"] + p["m22_1"] * np.cos(-p["m22_k"] * q3) ** 2


def test_christoffel_D_matches_finite_difference_of_m22(P, pvec, rng):
    p = dict(zip(PARAMETERS, pvec))
    for _ in range(20):
        q, dq = rng.normal(size=3), rng.normal(size=3) * [1, 1, 100]
        D = np.asarray(P.matrices(q, dq, pvec)[1])
        h = 1e-6
        dm22 = (_m22(q[2] + h, p) - _m22(q[2] - h, p)) / (2 * h)
        expect = np.zeros((3, 3))
        expect[1, 1] = 0.5 * dm22 * dq[2]
        expect[1, 2] = 0.5 * dm22 * dq[1]
        expect[2, 1] = -0.5 * dm22 * dq[1]
        np.testing.assert_allclose(D, expect, atol=1e-9)


def test_printed_D_is_christoffel_up_to_rounding(pvec, rng):
    Pc, Pp = plant("christoffel"), plant("printed")
    for _ in range(20):
        q3 = rng.uniform(0, 0.05)  # near q3 = 0 the frequency rounding (8.29 vs 8.286) is small
        q, dq = np.array([0, 0, q3]), np.array([0, 0.3, -124])
        Dc = np.asarray(Pc.matrices(q, dq, pvec)[1])
        Dp = np.asarray(Pp.matrices(q, dq, pvec)[1])
        np.testing.assert_allclose(Dp, Dc, rtol=5e-3, atol=1e-9)


def test_forward_dynamics_against_numpy_solve(P, pvec, rng):
    p = dict(zip(PARAMETERS, pvec))
    for _ in range(20):
        q, dq, tau = rng.normal(size=3), rng.normal(size=3) * [1, 1, 100], rng.normal(size=2) * 1e-3
        m22 = _m22(q[2], p)
        M = np.array([[p["m11"], 0, 0], [0, m22, p["m23"]], [0, p["m23"], p["m33"]]])
        a = 0.5 * (-2 * p["m22_1"] * np.cos(-p["m22_k"] * q[2]) * np.sin(-p["m22_k"] * q[2]) * -p["m22_k"])
        D = np.array([[0, 0, 0], [0, a * dq[2], a * dq[1]], [0, -a * dq[1], 0]])
        G = np.array([p["g1"], 0, p["g3"]])
        H = np.array([p["h1"] * dq[2], 0, p["h3"] * dq[2] ** 2])
        C = np.array([[p["c11"] * dq[2] ** 2, 0], [0, p["c22"] * dq[2] ** 2], [p["c31_1"] * dq[2] + p["c31_0"], 0]])
        expect = np.linalg.solve(M, C @ tau - D @ dq - G - H)
        np.testing.assert_allclose(np.asarray(P.forward(q, dq, tau, pvec)).ravel(), expect, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("values, fragment", [
    ({"mass": 1.0}, "mass: unknown name"),
    ({"m11": "heavy"}, "m11: not a number"),
    ({"m11": 0.0}, "m11: must be positive"),
    ({"m33": -1.0}, "m33: must be positive"),
    ({"m23": 0.6}, "m23: M is not positive definite"),
    ({"m11": float("nan")}, "m11: not finite"),
])
def test_bad_parameters_name_the_parameter(values, fragment):
    with pytest.raises(ConfigError, match=fragment):
        validate_parameters(values)


def test_parameters_are_symbols_so_a_perturbed_plant_reuses_the_model(P, pvec):
    p2 = pvec.copy()
    p2[list(PARAMETERS).index("m11")] *= 1.2
    x = ([0, 0, 0], [0, 0, -124.0], [1e-4, 0])
    a1 = float(P.forward(*x, pvec)[0])
    a2 = float(P.forward(*x, p2)[0])
    # q1'' = (c11 w^2 tau1 - h1 w - g1) / m11 scales with 1/m11
    assert a2 == pytest.approx(a1 / 1.2, rel=1e-12)
    assert not ca.depends_on(P.ddq, P.psym["d_amp"])  # the printed-D constants do not leak in
