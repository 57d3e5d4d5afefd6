"""Controller pieces against independent NumPy constructions."""

import itertools

import casadi as ca
import numpy as np
import pytest

from heli_sym import codegen, config
from heli_sym.control.closed_loop import closed_loop, switching_u
from heli_sym.config import lattice
from heli_sym.model.reference import reference_function
from heli_sym import integrator  # noqa: E402


def test_switching_function_shape():
    x, r1, r2 = ca.SX.sym("x"), 1.0, 2.0
    f = ca.Function("u", [x], [switching_u(x, r1, r2)])
    xs = np.linspace(-3, 3, 2001)
    u = np.array([float(f(v)) for v in xs])
    assert np.all(u[np.abs(xs) <= r1] == 1) and np.all(u[np.abs(xs) >= r2] == 0)
    inner = (xs >= r1) & (xs <= r2)
    assert np.all(np.diff(u[inner]) <= 1e-15)  # monotone between the radii
    assert np.max(np.abs(np.diff(u))) < 0.02  # continuous: steps bounded by slope (<4) x grid (0.003)


def _explicit_regressor(z, lat, centres):
    axes = [lat[j, 0] + np.arange(c) * lat[j, 1] for j, c in enumerate(centres)]
    return np.exp(-np.sum(((z - np.array(list(itertools.product(*axes)))) / lat[:, 2]) ** 2, axis=1))


def test_step_error_gram_is_the_gram_of_its_factors(rng, cbackend):
    """In an attempt the weights' error bounds use the Gram from the stages' Gaussians; it must
    be the Gram of the very factors the attempt formed (stage 0's from the start point, stages
    1..3 from the step's Gaussians), for both networks (a wrongly wired stage or a scaled Gram
    leaves the run unchanged while the bounds no longer bound)."""
    from heli_sym.sim.run import run

    cfg = config.load_config()
    for t, h in ((0.3, 1e-3), (7.0, 2e-3)):
        x = run(cfg, cbackend, t_final=t).x_final
        d = cbackend.hook("heli_attempt_gram_check", cfg.packed, t, h, x, cfg.tolerances, cfg.simulation.rtol)
        assert 0 <= d < 1e-13, d


def test_gaussian_kernel_exp_against_numpy(cbackend):
    """The kernel's own exp against NumPy's over the whole argument range [-745, 0] (one
    dimension, centre 0, width 1, so phi = exp(-z^2), exp(-(z-1)^2), exp(-(z-2)^2)): at most
    2 ulp where the result is normal, 0 below -708, and NaN propagates."""
    lat = np.array([[0.0], [1.0], [1.0]])  # column-major 1 x 3: lo, spacing, width
    lat9 = np.tile(lat, (1, 9)).T  # network 2 has 9 dimensions: use each of them
    worst = 0.0
    for zz in np.split(np.sqrt(np.linspace(0.0, 745.0, 90000)), 10000):
        phi = np.zeros(27)
        assert cbackend.hook("heli_gauss_net", 1, zz, lat9.T.ravel(), phi) == 0
        arg = -((zz[:, None] - np.arange(3.0)[None, :]) ** 2)  # as the kernel forms it
        ref = np.exp(arg).ravel()
        normal = arg.ravel() >= -708.0
        worst = max(worst, float(np.max(np.abs(phi[normal] - ref[normal]) / ref[normal])))
        assert np.all(phi[~normal] == 0.0)
    assert worst <= 2 * np.finfo(float).eps
    phi = np.zeros(27)
    zz = np.full(9, np.nan)
    cbackend.hook("heli_gauss_net", 1, zz, lat9.T.ravel(), phi)
    assert np.all(np.isnan(phi))


def test_printed_lattice_in_raw_units_is_degenerate():
    cfg = config.load_config("printed")
    lat = lattice(cfg.network.ranges2, cfg.network.centres2, 1.0, "raw")
    z = np.array([(lo + hi) / 2 + 0.3 * (hi - lo) / 2 for lo, hi in cfg.network.ranges2])
    S = _explicit_regressor(z, lat, cfg.network.centres2)
    # the q2' range [-40000, 0] with raw width 1: every node but a vanishing few is zero
    assert S.max() < 1e-100


@pytest.mark.parametrize("smooth", [0.0, 1.0])
@pytest.mark.parametrize("periodic", [0.0, 1.0])
def test_reference_derivatives_against_finite_differences(periodic, smooth):
    f = reference_function()
    h = 1e-5
    for t in (3.0, 7.3, 15.0, 26.0, 44.0, 61.5, 70.0, 200.0):
        v = [float(a) for a in f(t, 1.0, 0.0, smooth, 0.5, periodic)]
        vp = [float(a) for a in f(t + h, 1.0, 0.0, smooth, 0.5, periodic)]
        vm = [float(a) for a in f(t - h, 1.0, 0.0, smooth, 0.5, periodic)]
        for k in (0, 3):  # q1d, q2d: velocity and acceleration
            assert v[k + 1] == pytest.approx((vp[k] - vm[k]) / (2 * h), abs=1e-7)
            assert v[k + 2] == pytest.approx((vp[k + 1] - vm[k + 1]) / (2 * h), abs=1e-6)


@pytest.mark.parametrize("variant,shape", [("smoothed", "paper"), ("paper", "paper"), ("paper", "periodic"),
                                           ("smoothed", "periodic")])
def test_stage_reference_lane_kernel_matches_the_symbolic_reference(variant, shape, rng, cbackend):
    """The reference at a step's three stage times as the generated step forms it (one lane
    kernel for the three times, its own exp and tanh) against the symbolic reference evaluated
    by CasADi (libm), near the breakpoints too, where tanh's argument is small."""
    from heli_sym.model.reference import BREAKS

    cfg = config.load_config(sets=[f'reference.variant="{variant}"', f'reference.q2d_shape="{shape}"'])
    inp = cfg.packed
    ref = closed_loop(cfg.networks).ref_fn
    alpha = integrator.ros_transformed()["alpha"][1:]
    ts = list(rng.uniform(0, 78, 20)) + [b + d for b in BREAKS for d in (-1e-3, -3e-9, 2e-9, 4e-4)]
    for t in ts:
        h = float(rng.uniform(1e-5, 5e-3))
        got = np.zeros((3, 6))
        assert cbackend.hook("heli_stage_refs_net", inp, t, h, got) == 0
        expect = np.array([np.asarray(ref(t + a * h, inp["pc"])).ravel() for a in alpha])
        np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)


def test_reference_jumps_at_12s_and_smoothed_variant_is_continuous():
    f = reference_function()
    before = [float(a) for a in f(12 - 1e-9, 1.0, 0.0, 0.0, 0.5, 0.0)]
    after = [float(a) for a in f(12 + 1e-9, 1.0, 0.0, 0.0, 0.5, 0.0)]
    assert after[3] - before[3] == pytest.approx(0.51 - (1 - np.exp(-36 / 50)), abs=1e-6)  # 0.0032 rad
    assert before[4] - after[4] == pytest.approx(6 / 25 * np.exp(-36 / 50), abs=1e-6)      # 0.117 rad/s
    ts = np.linspace(11, 13, 4001)
    q2 = np.array([float(f(t, 1.0, 0.0, 1.0, 0.5, 0.0)[3]) for t in ts])
    assert np.max(np.abs(np.diff(q2))) < 1e-3


@pytest.mark.parametrize("sets", [[], ["controller.sigma1=50", "controller.sigma2=50"]],
                         ids=["default", "fast-decay"])
def test_structured_step_equals_full_vector_rosenbrock_step(rng, cbackend, sets):
    """The generated step (coefficients over span{W, S_i}) against a plain full-vector
    ROS34PW2 step built from the full right-hand side. With fast weight decay the error's
    W term is no longer negligible and the driver must read W for it (its other branch)."""
    cfg = config.load_config(sets=sets)
    inp = cfg.packed
    from heli_sym.sim.run import run
    cl = closed_loop(cfg.networks)
    P = (inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
    co = integrator.ros_transformed()
    atol = cfg.tolerances
    for t, h in ((0.3, 1e-3), (7.0, 1e-2)):
        # a state on the trajectory (both networks active at 7 s), weights perturbed
        x = run(cfg, cbackend, t_final=t).x_final
        x[7:] += rng.normal(size=x.size - 7) * 1e-4
        F0, y = cbackend.rhs(t, x, inp)  # the generated full right-hand side
        xp = x[:7]
        Jpp, g1, g2, c1, c2 = (np.asarray(a) for a in cl.jac_fn(t, xp, y[0], y[1], *P))
        core = cl.core_fn(t, xp, y[0], y[1], *P)
        v1, v2 = float(core[3]), float(core[4])
        z1 = np.asarray(cl.z1_fn(t, xp, inp["pc"])).ravel()
        z2 = np.asarray(cl.z2_fn(t, xp, y[0], inp["pc"], inp["lat1"], inp["pm"])).ravel()
        S1 = _explicit_regressor(z1, inp["lat1"], cfg.network.centres1)
        S2 = _explicit_regressor(z2, inp["lat2"], cfg.network.centres2)
        pc = dict(zip(__import__("heli_sym.control.vectors", fromlist=["CTRL"]).CTRL, inp["pc"]))
        k1, k2 = pc["Gamma1"], pc["Gamma2"]
        hg = 1 / (h * co["gamma"])
        n1 = S1.size
        # assemble the structured approximate Jacobian densely on the plant rows, apply by blocks
        a1, a2 = hg + k1 * pc["sigma1"], hg + k2 * pc["sigma2"]

        def solve(r):
            rp, r1, r2 = r[:7], r[7:7 + n1], r[7 + n1:]
            K = hg * np.eye(7) - Jpp - np.outer(g1, k1 * v1 * (S1 @ S1) / a1 * c1.ravel()) \
                - np.outer(g2, k2 * v2 * (S2 @ S2) / a2 * c2.ravel())
            up = np.linalg.solve(K, rp + g1.ravel() * (S1 @ r1) / a1 + g2.ravel() * (S2 @ r2) / a2)
            return np.concatenate([up, (r1 + k1 * v1 * (c1.ravel() @ up) * S1) / a1,
                                   (r2 + k2 * v2 * (c2.ravel() @ up) * S2) / a2])

        U = []
        for i in range(4):
            xi = x + sum(co["A"][i, j] * U[j] for j in range(i)) if i else x
            Fi = F0 if i == 0 else cbackend.rhs(t + co["alpha"][i] * h, xi, inp)[0]
            if i:
                Fi = Fi + sum(co["C"][i, j] / h * U[j] for j in range(i))
            U.append(solve(Fi))
        x_ref = x + sum(co["m"][i] * U[i] for i in range(4))
        e_ref = sum((co["m"][i] - co["mhat"][i]) * U[i] for i in range(4))
        # error norm: plant states mixed absolute/relative; weights absolute, one atol per network
        scale = atol + 1e-7 * np.maximum(np.abs(x), np.abs(x_ref))
        scale[7:7 + n1], scale[7 + n1:] = atol[7:7 + n1].min(), atol[7 + n1:].min()
        err_ref = np.max(np.abs(e_ref) / scale)
        x_new, err, _ = cbackend.step(t, h, x, inp, atol, 1e-7)  # generated step + C weight passes
        np.testing.assert_allclose(x_new[:7], x_ref[:7], rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(x_new[7:], x_ref[7:], rtol=1e-9, atol=1e-16)
        assert err == pytest.approx(err_ref, rel=1e-7)
        # the weights' error alone (the driver finds its max by row bounds, not a full scan)
        loose = atol.copy()
        loose[:7] = 1e6
        w_err = np.max(np.abs(e_ref[7:]) / scale[7:])
        assert cbackend.step(t, h, x, inp, loose, 1e-7)[1] == pytest.approx(w_err, rel=1e-9)


def test_ros34pw2_is_third_order_on_a_scalar_problem():
    """The tableau integrates y' = -y + sin(t) with global error ~ h^3 (exact Jacobian)."""
    co = integrator.ros_transformed()

    def run(n):
        h, y, t = 1.0 / n, 1.0, 0.0
        for _ in range(n):
            U = []
            for i in range(4):
                yi = y + sum(co["A"][i, j] * U[j] for j in range(i))
                F = -yi + np.sin(t + co["alpha"][i] * h) + sum(co["C"][i, j] / h * U[j] for j in range(i))
                U.append(F / (1 / (h * co["gamma"]) + 1))
            y += sum(co["m"][i] * U[i] for i in range(4))
            t += h
        exact = 1.5 * np.exp(-1.0) + 0.5 * (np.sin(1.0) - np.cos(1.0))
        return abs(y - exact)

    e1, e2 = run(40), run(80)
    assert 2.6 < np.log2(e1 / e2) < 4.2


def _eps_max_c(cbackend, c, A, B):
    # column-major A, B
    return cbackend.hook("heli_eps_max", c, A.T.ravel(), B.T.ravel(), A.shape[0], B.shape[0])


def test_weight_error_max_by_row_bounds_equals_a_full_scan(rng, cbackend):
    """The driver finds max |eps| (the weights' error without W) by row 2-norm bounds; a plain
    scan over all nodes is the reference, on random data, on a row whose 2-norm is the largest
    but whose max is not, and on stages that nearly cancel."""
    no, ni = codegen.padded(config.load_config().networks, 1)[:2]  # network 2's layout (81 x 243)

    def scan(c, A, B):
        return np.max(np.abs(B @ (c[6:10][:, None] * A.T)))

    c = rng.normal(size=10)
    A, B = rng.uniform(0, 1, (no, 4)), rng.uniform(0, 1, (ni, 4))
    assert _eps_max_c(cbackend, c, A, B) == pytest.approx(scan(c, A, B), rel=1e-12)
    # row 0: spread (2-norm 1.56, max 0.1); row 1: a spike (2-norm 0.5, max 0.5)
    A, B = np.zeros((no, 4)), np.zeros((ni, 4))
    B[:, 0], B[0, 1] = 0.1, 1.0
    A[0, 0], A[1, 1] = 1.0, 0.5
    c = np.r_[np.zeros(6), 1.0, 1.0, 0.0, 0.0]
    assert _eps_max_c(cbackend, c, A, B) == pytest.approx(0.5, rel=1e-14)
    # nearly cancelling stages, as in an error estimate: |eps| ~ 1e-9 of the terms
    B0 = rng.uniform(0.1, 1, ni)
    B = np.stack([B0 * (1 + 1e-9 * rng.normal(size=ni)) for _ in range(4)], axis=1)
    A = np.tile(rng.uniform(0.1, 1, (no, 1)), (1, 4))
    c = np.r_[np.zeros(6), 1.0, -1.0, 0.5, -0.5]
    assert _eps_max_c(cbackend, c, A, B) == pytest.approx(scan(c, A, B), rel=1e-6)
