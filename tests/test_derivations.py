"""Derivations against independent computations."""

import numpy as np
import pytest
import scipy.optimize as so

from heli_sym.model import derivations as d
from heli_sym.model.plant import PARAMETERS, plant


def test_properties_hold_symbolically_and_numerically(P, pvec):
    res = d.property_check(P, pvec)
    for name in ("skew_symmetry", "m22dot_minus_2d22"):
        assert res[name]["symbolic_zero"] is True
        assert res[name]["max_abs"] < 1e-12


def test_property_check_fails_for_the_printed_D(pvec):
    res = d.property_check(plant("printed"), pvec)
    assert res["skew_symmetry"]["symbolic_zero"] is False
    assert res["m22dot_minus_2d22"]["max_abs"] > 1e-4


def test_decomposition_reproduces_full_model(P, pvec):
    dec = d.Decomposition(P)
    res = dec.check(pvec)
    assert res["coupled_acc_eliminated"]
    assert res["max_abs_residual"] < 1e-9
    # each subsystem is the Schur complement: a2 = m22 - m23^2 / m33
    p = dict(zip(PARAMETERS, pvec))
    import casadi as ca
    a2 = float(ca.Function("a", [P.q, P.p], [dec.subsystems[1].a])([0, 0, 0.3], pvec))
    m22 = p["m22_0"] + p["m22_1"] * np.cos(p["m22_k"] * 0.3) ** 2
    assert a2 == pytest.approx(m22 - p["m23"] ** 2 / p["m33"], rel=1e-14)


def _lyapunov_gap(P, pvec, uf, channel, rng, sign_flip=False):
    """V' - sg s (tau - u) along the full model, at random states; must be <= 0."""
    import casadi as ca
    dec = uf.dec
    sub = dec.subsystems[channel]
    ab = ca.Function("ab", [P.q, P.dq, P.p], [sub.a, sub.b])
    gaps = []
    for _ in range(200):
        q = rng.normal(size=3) * [0.3, 1, 3]
        dq = np.array([rng.normal() * 0.2, rng.normal() * 0.5, -124 + rng.normal() * 5])
        tau = rng.normal(size=2) * 1e-3
        ref = rng.normal(size=3) * [0.3, 0.1, 0.05]
        gamma = 1.3
        ddq = np.asarray(P.forward(q, dq, tau, pvec)).ravel()
        i = channel
        s = dq[i] - ref[1] + gamma * (q[i] - ref[0])
        sdot = ddq[i] - ref[2] + gamma * (dq[i] - ref[1])
        a, b = (float(x) for x in ab(q, dq, pvec))
        h = 1e-6  # a and b change along the motion: central differences in time
        ap, bp = (float(x) for x in ab(q + h * dq, dq + h * ddq, pvec))
        am, bm = (float(x) for x in ab(q - h * dq, dq - h * ddq, pvec))
        adot, bdot = (ap - am) / (2 * h), (bp - bm) / (2 * h)
        sg = np.sign(b)
        vdot = a * s * sdot / (sg * b) + s**2 * adot / (2 * sg * b) - a * s**2 * bdot / (2 * sg * b**2)
        if channel == 0:
            z = [q[0], dq[0], dq[2], ddq[2], *ref]
            f = float(uf.f1(z, gamma, pvec))
        else:
            z = [tau[0], q[1], dq[1], ref[1], ref[2], ref[0], q[2], dq[2], ddq[2]]
            f = float(uf.f2(z, gamma, pvec))
        u = -sg * f
        if sign_flip:  # the printed eq. 20: the cbar term with the opposite sign
            cbar = abs(bdot)
            u = u + 2 * (-sg * s * a * cbar / (2 * b**2)) * -1
        gaps.append((vdot - sg * s * (tau[i] - u)) / (1 + abs(vdot)))
    return np.array(gaps)


@pytest.mark.parametrize("channel", [0, 1])
def test_unknown_functions_satisfy_the_lyapunov_inequality(P, pvec, rng, channel):
    uf = d.UnknownFunctions(P)
    gaps = _lyapunov_gap(P, pvec, uf, channel, rng)
    assert gaps.max() <= 1e-7


def test_printed_sign_of_f1_breaks_the_lyapunov_inequality(P, pvec, rng):
    uf = d.UnknownFunctions(P)
    gaps = _lyapunov_gap(P, pvec, uf, 0, rng, sign_flip=True)
    assert gaps.max() > 1e-6


def test_f1_at_hover_is_minus_the_hover_collective(P, pvec):
    zd = d.ZeroDynamics(P)
    eq = zd.equilibrium(pvec)
    uf = d.UnknownFunctions(P)
    f1 = float(uf.f1([-0.2, 0, eq["dq3"], 0, -0.2, 0, 0], 1.0, pvec))
    assert f1 == pytest.approx(-eq["tau1"], rel=1e-10)


def test_equilibrium_against_scipy_fsolve_of_the_full_model(P, pvec):
    zd = d.ZeroDynamics(P)
    eq = zd.equilibrium(pvec)

    def res(x):
        return np.asarray(P.forward([0, 0, 0], [0, 0, x[0]], x[1:] * 1e-4, pvec)).ravel()

    sol = so.fsolve(res, [-120.0, -1.0, 0.0], xtol=1e-13)
    assert eq["dq3"] == pytest.approx(sol[0], abs=1e-8)
    assert eq["tau1"] == pytest.approx(sol[1] * 1e-4, rel=1e-8)
    assert eq["residual"] < 1e-10
    assert eq["dq3"] == pytest.approx(-124, abs=1.5)  # the paper's value, as a comparison


def test_zero_dynamics_eigenvalue_against_finite_difference(P, pvec):
    zd = d.ZeroDynamics(P)
    eq = zd.equilibrium(pvec)
    lam = zd.eigenvalue(pvec, eq["dq3"])
    h = 1e-4
    fd = (float(zd.phi([0, 0, 0], [0, 0, eq["dq3"] + h], pvec)) - float(zd.phi([0, 0, 0], [0, 0, eq["dq3"] - h], pvec))) / (2 * h)
    assert lam == pytest.approx(fd, rel=1e-7)
    assert lam < 0


def test_rootfinder_failure_is_reported_not_hidden(P, pvec):
    from heli_sym.errors import ConvergenceError
    with pytest.raises(ConvergenceError, match="did not converge.*residual"):
        d.ZeroDynamics(P).equilibrium(pvec, dq3_start=0.0)
