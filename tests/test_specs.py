"""Size-generic checks: the weight layout, the generated kernels and driver, and the NumPy
oracle on network specifications of several shapes (tests/conftest.py: SPEC_SHAPES), each
against an independent NumPy construction from the explicit lattice centres."""

import itertools

import casadi as ca
import numpy as np
import pytest

from conftest import SPEC_SHAPES, spec_config
from heli_sym import codegen
from heli_sym.control.closed_loop import ClosedLoop

SHAPES = list(SPEC_SHAPES)
CASES = [(s, n) for s in SHAPES for n in (0, 1)]


def _explicit_regressor(z, lat, centres):
    """S over the nodes in product order (first input slowest), from the explicit centres."""
    axes = [lat[j, 0] + np.arange(c) * lat[j, 1] for j, c in enumerate(centres)]
    C = np.array(list(itertools.product(*axes)))
    return np.exp(-np.sum(((z - C) / lat[:, 2]) ** 2, axis=1))


def _inside(lat, centres, rng, frac=1.0):
    """A point of the lattice's box (a fraction of its half-width about the centre)."""
    lo, hi = lat[:, 0], lat[:, 0] + (np.asarray(centres) - 1) * lat[:, 1]
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    return mid + frac * half * rng.uniform(-1, 1, lat.shape[0])


@pytest.mark.parametrize("shape", SHAPES)
def test_layout_places_every_node_once(shape):
    spec = spec_config(shape).networks
    for n in (0, 1):
        order = codegen.node_order(spec, n)
        no, ni, st = codegen.padded(spec, n)
        assert no * ni == spec[n].nodes and st % 8 == 0 and st >= ni
        assert sorted(order[order >= 0]) == list(range(spec[n].nodes))
        assert np.sum(order < 0) == no * (st - ni)
        pos = codegen.positions(spec, n)
        assert len(np.unique(pos)) == pos.size == no * st


@pytest.mark.parametrize("shape,n", CASES)
def test_kernels_match_the_explicit_regressor(shape, n, rng, backend_for):
    """Gaussians, Kronecker factors, the layout's node order and W^T (A (x) B) by the generated
    kernels of this specification, against S from the explicit centres."""
    cfg = spec_config(shape)
    spec, be = cfg.networks, backend_for(cfg.networks)
    net, lat = spec[n], cfg.lattices[n]
    no, ni, st = codegen.padded(spec, n)
    for _ in range(3):
        z = _inside(lat, net.centres, rng, 1.2)
        phi = np.zeros(net.nphi)
        assert be.hook("heli_gauss_net", n, z, lat.T.ravel(), phi) == 0
        ps = [ca.MX.sym(f"p{j}", c) for j, c in enumerate(net.centres)]
        S = np.asarray(ca.Function("f", ps, [codegen.kron(ps)])(*np.split(phi, np.cumsum(net.centres)[:-1]))).ravel()
        expect = _explicit_regressor(z, lat, net.centres)
        np.testing.assert_allclose(S, expect, rtol=1e-13, atol=1e-300)
        a, b = np.zeros(no), np.zeros(ni)
        assert be.hook("heli_factors_net", n, phi, a, b) == 0
        S2 = np.zeros(no * st)
        S2[codegen.positions(spec, n)] = np.outer(np.r_[b, np.zeros(st - ni)], a)
        order = codegen.node_order(spec, n)
        np.testing.assert_allclose(S2[order >= 0], expect[order[order >= 0]], rtol=1e-13, atol=1e-300)
        w = rng.normal(size=net.nodes)
        assert be.hook("heli_contract_net", n, w, a, b) == pytest.approx(w @ expect, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("shape,n", CASES)
def test_switching_kernel_matches_the_symbolic_switching_function(shape, n, rng, backend_for):
    cfg = spec_config(shape)
    spec, be = cfg.networks, backend_for(cfg.networks)
    net, lat = spec[n], cfg.lattices[n]
    m = net.m
    zs, ls, r1, r2 = ca.SX.sym("z", m), ca.SX.sym("lat", m, 3), ca.SX.sym("r1"), ca.SX.sym("r2")
    f = ca.Function("v", [zs, ls, r1, r2], [ClosedLoop._v(zs, ls, net.centres, r1, r2)])
    inside = 0
    for rr in ((1.0, 2.0), (0.5, 1.2)):
        for frac in (0.5, 1.0, 1.6, 3.0):
            for _ in range(8):
                z = _inside(lat, net.centres, rng, frac)
                expect = float(f(z, lat, *rr))
                assert be.hook("heli_switch_net", n, z, lat.T.ravel(), np.array(rr)) == pytest.approx(
                    expect, rel=1e-14, abs=1e-300)
                inside += expect > 0
    assert inside > 10


@pytest.mark.parametrize("shape,n", CASES)
def test_gram_from_gaussians_and_error_scan(shape, n, rng, backend_for):
    """The driver's B^T B from the Gaussians against the factors' dot products, and its scan of
    |c5 W + eps| over W in the blocked layout against NumPy on W in node order."""
    cfg = spec_config(shape)
    spec, be = cfg.networks, backend_for(cfg.networks)
    net = spec[n]
    no, ni, st = codegen.padded(spec, n)
    phis = rng.uniform(0, 1, (4, net.nphi))
    B = np.zeros((4, ni))
    for k in range(4):
        assert be.hook("heli_factors_net", n, phis[k], np.zeros(no), B[k]) == 0
    got = np.zeros(10)
    be.hook("heli_bgram_net", n, phis.ravel(), got)
    np.testing.assert_allclose(got, [B[k] @ B[j] for k in range(4) for j in range(k, 4)], rtol=1e-13)
    c = rng.normal(size=10)
    A, Bm, W = rng.uniform(0, 1, (no, 4)), rng.uniform(0, 1, (ni, 4)), rng.normal(size=net.nodes)
    order = codegen.node_order(spec, n)
    eps = np.zeros(no * st)
    eps[codegen.positions(spec, n)] = np.r_[Bm, np.zeros((st - ni, 4))] @ (c[6:10][:, None] * A.T)
    e_nodes = np.zeros(net.nodes)
    e_nodes[order[order >= 0]] = eps[order >= 0]
    got = be.hook("heli_error_scan_net", n, c, A.T.ravel(), Bm.T.ravel(), W)
    assert got == pytest.approx(np.max(np.abs(c[5] * W + e_nodes)), rel=1e-13)


@pytest.mark.parametrize("shape", SHAPES)
def test_generated_rhs_matches_the_numpy_oracle(shape, rng, backend_for):
    """The generated full right-hand side against the NumPy oracle's, at states near the reference
    (inside both lattices: both networks on, v1, v2 > 0) with random small weights."""
    from heli_sym.control.vectors import CTRL
    from heli_sym.sim.numpy_backend import NumpyBackend, reference

    cfg = spec_config(shape)
    spec, be, nb = cfg.networks, backend_for(cfg.networks), NumpyBackend(cfg.networks)
    inp = cfg.packed
    pc = dict(zip(CTRL, inp["pc"]))
    for t in (0.2, 7.0, 20.0):
        q1d, dq1d, _, q2d, dq2d, _ = reference(t, pc["q2d_scale"], pc["q1d_phase"], pc["smooth"], pc["smooth_width"])
        x = np.zeros(spec.n_state)
        x[:7] = [q1d + 1e-4, q2d + 1e-3, rng.uniform(-3, 3), dq1d + 1e-4, dq2d + 1e-3, -124.7, -124.7]
        x[7:] = rng.normal(size=spec.n_state - 7) * 1e-7
        fc, yc = be.rhs(t, x, inp)
        fn, yn = nb.rhs(t, x, inp)
        _, info = nb.problem(inp).evaluate(t, x)
        assert min(info["v"]) > 0.1, info["v"]   # both networks on: the regressor terms are compared
        np.testing.assert_allclose(yc, yn, rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose(fc, fn, rtol=1e-9, atol=1e-12 * np.max(np.abs(fn)))
        assert np.max(np.abs(fn[spec.weights(1)])) > 0


@pytest.mark.parametrize("shape", [s for s in SHAPES if s != "default"])
def test_generated_c_and_numpy_oracle_agree_over_a_short_horizon(shape, backend_for):
    """A whole adaptive run of 0.3 s with both backends: the final states agree to 1e-8."""
    from heli_sym.sim.numpy_backend import NumpyBackend
    from heli_sym.sim.run import run

    cfg = spec_config(shape, {"controller.Gamma1": 50.0, "controller.Gamma2": 50.0})
    rc = run(cfg, backend_for(cfg.networks), t_final=0.3)
    rn = run(cfg, NumpyBackend(cfg.networks), t_final=0.3)
    assert rc.summary["status"] == rn.summary["status"] == "ok"
    xc, xn = rc.x_final, rn.x_final
    np.testing.assert_allclose(xc[:7], xn[:7], rtol=1e-8, atol=1e-10)
    w = np.max(np.abs(xn[7:]))
    assert w > 0  # the weights moved
    np.testing.assert_allclose(xc[7:], xn[7:], rtol=0, atol=1e-8 * w)
