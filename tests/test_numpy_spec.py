"""The NumPy backend sized from a network specification (control.networks.NetworkSpec).

Needs neither the generated C nor a compiler: the backend is checked against a naive
re-computation written here (regressors by a loop over the lattice nodes, the switching
function from the configured ranges), against the symbolic closed loop (CasADi) on the
plant side, and its step against ten steps of a tenth of the size.
"""

import itertools
import math

import numpy as np
import pytest
from _helpers import advance as _advance

from heli_sym.config import load_config
from heli_sym.control.vectors import CTRL, N_XP
from heli_sym.errors import ConfigError
from heli_sym.model.signals import SIGNALS, Z1, Z2
from heli_sym.sim.backend import Log
from heli_sym.sim.numpy_backend import (
    NumpyBackend,
    centres,
    forward,
    reference,
    switching,
)

# lattice ranges per signal, one table per network (network 2 sees tau1 and the rotor from the
# yaw channel's side); near the default configuration's
RANGES1 = {"q1": [-0.975, 0.425], "dq1": [-0.4, 0.4], "dq3": [-165.0, -85.0], "ddq3": [-120.0, 120.0],
           "q1d": [-0.9, 0.3], "dq1d": [-0.06, 0.06], "ddq1d": [-0.006, 0.006], "q2": [-0.8, 0.8],
           "dq2": [-0.3, 0.3], "q3": [-60.0, 60.0], "cos_psi": [-1.0, 1.0], "sin_psi": [-1.0, 1.0],
           "q2d": [-0.6, 0.6], "dq2d": [-0.15, 0.15], "ddq2d": [-0.05, 0.05]}
RANGES2 = {"tau1": [-3e-4, 2e-4], "q2": [-0.8, 0.8], "dq2": [-0.3, 0.3], "dq2d": [-0.15, 0.15],
           "ddq2d": [-0.05, 0.05], "q2d": [-0.6, 0.6], "cos_psi": [-1.0, 1.0], "sin_psi": [-1.0, 1.0],
           "q3": [-60.0, 60.0], "dq3": [-135.0, -115.0], "ddq3": [-30.0, 30.0], "q1": [-0.975, 0.425],
           "dq1": [-0.4, 0.4], "q1d": [-0.9, 0.3]}

# name: (inputs1, centres1, inputs2, centres2)
SPECS = {
    "2c-on-3": (["q1", "dq1", "dq3"], 2, ["tau1", "q2", "dq2", "cos_psi"], 3),
    "5c-on-2": (["q1", "q1d"], 5, ["tau1", "dq2"], [5, 4]),
    "sincos": (["q1", "dq1"], 3, ["tau1", "q2", "cos_psi", "sin_psi"], 3),
    "net2-smaller": (["q1", "dq1", "dq3", "ddq3", "q1d"], 3, ["tau1", "dq2"], 2),
    "states-only": (["q1", "dq1", "ddq3"], [3, 2, 4], ["q2", "dq2", "sin_psi", "q3"], 2),
    "reference-first": (["q1d", "dq1d", "q1"], 3, ["q2d", "dq2d", "ddq2d", "tau1", "dq2"], 2),
    # every signal: network 1 all but tau1 (2^15 nodes), network 2 tau1 with the phase
    "all-signals": ([v for v in SIGNALS if v != "tau1"], 2, ["tau1", "sin_psi"], 3),
}


def spec_config(name: str, extra: dict | None = None):
    in1, c1, in2, c2 = SPECS[name]
    over = {"network.inputs1": in1, "network.centres1": c1, "network.ranges1": [RANGES1[v] for v in in1],
            "network.inputs2": in2, "network.centres2": c2, "network.ranges2": [RANGES2[v] for v in in2]}
    return load_config("default", over | (extra or {}))


def states(cfg, rng, n=6):
    """Random (t, x): most near the operating point (networks active), some scattered."""
    spec, tau_f, c = cfg.networks, cfg.filter.tau_f, cfg.reference
    out = []
    for k in range(n):
        t = rng.uniform(6.5, 75)
        r = reference(t, c.q2d_scale, c.q1d_phase, 1.0 if c.variant == "smoothed" else 0.0, c.smooth_width)
        x = np.zeros(spec.n_state)
        if k % 3 != 2:
            dq3, ddq3 = rng.uniform(-130, -120), rng.uniform(-20, 20)
            x[:N_XP] = [r[0] + 1e-4 * rng.normal(), r[3] + 0.05 * rng.normal(), rng.uniform(-50, 50),
                        r[1] + 1e-4 * rng.normal(), r[4] + 0.05 * rng.normal(), dq3, dq3 - tau_f * ddq3]
        else:
            t = rng.uniform(0, 78)
            x[:N_XP] = cfg.initial_state + rng.normal(size=N_XP) * [0.05, 0.3, 1, 0.05, 0.1, 3, 3]
        x[N_XP:] = 1e-4 * rng.normal(size=spec.n_state - N_XP)
        out.append((t, x))
    return out


# --- a naive re-computation of the right-hand side ---------------------------------------------
def _u(x, r1, r2):
    """Eq. 13 with r1 < r2 (x in half-widths from the range centre)."""
    if abs(x) <= r1:
        return 1.0
    if abs(x) >= r2:
        return 0.0
    d = r2 * r2 - r1 * r1
    return (r2 * r2 - x * x) / d * math.exp(((x * x - r1 * r1) / d) ** 2)


def naive(cfg, t, x):
    """(xp_dot, Wdot1, Wdot2, (y1, y2), (v1, v2), (z1, z2)) of the adaptive controller, every
    lattice node visited in a Python loop, the switching function from the configured ranges."""
    net, ctl, spec = cfg.network, cfg.controller, cfg.networks
    rf = cfg.reference
    assert ctl.kind == "adaptive" and ctl.weight_law == "stable"
    r = dict(zip(("q1d", "dq1d", "ddq1d", "q2d", "dq2d", "ddq2d"),
                 reference(t, rf.q2d_scale, rf.q1d_phase, 1.0 if rf.variant == "smoothed" else 0.0, rf.smooth_width)))
    q1, q2, q3, dq1, dq2, dq3, xf = x[:N_XP]
    psi = cfg.packed["pc"][CTRL.index("phase_freq")]  # 2 m22_k of the nominal rotor
    sig = {"q1": q1, "q2": q2, "q3": q3, "dq1": dq1, "dq2": dq2, "dq3": dq3, "ddq3": (dq3 - xf) / cfg.filter.tau_f,
           "cos_psi": math.cos(psi * q3), "sin_psi": math.sin(psi * q3), **r}
    s1 = (dq1 - r["dq1d"]) + ctl.gamma1 * (q1 - r["q1d"])
    s2 = (dq2 - r["dq2d"]) + ctl.gamma2 * (q2 - r["q2d"])

    def network(n, W):
        inputs, counts = spec[n].inputs, spec[n].centres
        ranges, width = (net.ranges1, net.width1) if n == 0 else (net.ranges2, net.width2)
        z = [sig[v] for v in inputs]
        r1, r2 = (ctl.r11, ctl.r12) if n == 0 else (ctl.r21, ctl.r22)
        v = 1.0
        for zj, (lo, hi) in zip(z, ranges):
            v *= _u((zj - (lo + hi) / 2) / ((hi - lo) / 2), r1, r2)
        S = np.zeros(spec[n].nodes)
        for i, ks in enumerate(itertools.product(*(range(c) for c in counts))):
            e = 0.0
            for zj, k, c, (lo, hi) in zip(z, ks, counts, ranges):
                sp = (hi - lo) / (c - 1)
                e += ((zj - (lo + k * sp)) / (width * sp)) ** 2
            S[i] = math.exp(-e)
        return z, v, S, float(sum(W[i] * S[i] for i in range(len(S))))

    W1, W2 = x[spec.weights(0)], x[spec.weights(1)]
    z1, v1, S1, y1 = network(0, W1)
    tau1 = -ctl.k1 * s1 - (v1 * y1 + (1 - v1) * ctl.f1U * math.tanh(s1 * ctl.f1U / ctl.omega1))
    sig["tau1"] = tau1
    z2, v2, S2, y2 = network(1, W2)
    tau2 = ctl.k2 * s2 + (v2 * y2 + (1 - v2) * ctl.f2U * math.tanh(s2 * ctl.f2U / ctl.omega2))
    dd = forward(cfg.plant_vector, (q1, q2, q3), (dq1, dq2, dq3), tau1, tau2,
                 1.0 if cfg.plant.d_variant == "printed" else 0.0)
    xp_dot = np.array([dq1, dq2, dq3, *dd, sig["ddq3"]])
    Wd1 = ctl.Gamma1 * (s1 * v1 * S1 - ctl.sigma1 * W1)
    Wd2 = ctl.Gamma2 * (s2 * v2 * S2 - ctl.sigma2 * W2)
    return xp_dot, Wd1, Wd2, (y1, y2), (v1, v2), (np.array(z1), np.array(z2))


def _check_against_naive(cfg, n=6, seed=7):
    spec = cfg.networks
    nb = NumpyBackend(spec)
    rng = np.random.default_rng(seed)
    active = [0, 0]
    for t, x in states(cfg, rng, n):
        f, y = nb.rhs(t, x, cfg.packed)
        assert f.shape == (spec.n_state,) and y.shape == (2,)
        xp_dot, Wd1, Wd2, yn, vn, _ = naive(cfg, t, x)
        np.testing.assert_allclose(y, yn, rtol=1e-12, atol=1e-118, err_msg=f"t={t}")  # S < exp(-280) flushed
        np.testing.assert_allclose(f[:N_XP], xp_dot, rtol=1e-10, atol=1e-12, err_msg=f"t={t}")
        for Wd, sl in ((Wd1, spec.weights(0)), (Wd2, spec.weights(1))):
            scale = max(np.max(np.abs(Wd)), 1e-300)
            assert np.max(np.abs(f[sl] - Wd)) <= 1e-12 * scale, f"t={t}"
        ev = nb.problem(cfg.packed).evaluate(t, x)[1]
        np.testing.assert_allclose(ev["v"], vn, rtol=1e-12, atol=1e-15)
        for i in (0, 1):
            active[i] += vn[i] > 0 and abs(yn[i]) > 1e-14
    return active


def test_default_rhs_matches_naive():
    active = _check_against_naive(load_config("default"), n=4)
    assert min(active) >= 1  # both networks were exercised


@pytest.mark.parametrize("name", list(SPECS))
def test_small_specs_rhs_matches_naive(name):
    cfg = spec_config(name)
    active = _check_against_naive(cfg, n=8)
    assert min(active) >= 1, active


# --- against the symbolic closed loop (plant side, switching, the networks' inputs) ------------
@pytest.mark.parametrize("name,extra", [("2c-on-3", {}), ("sincos", {}), ("states-only", {}),
                                        ("reference-first", {"controller.kind": "model-based",
                                                             "controller.model_error": 0.1}),
                                        ("5c-on-2", {"plant.d_variant": "printed"}), ("all-signals", {})])
def test_small_specs_match_symbolic(name, extra):
    """xp_dot, s_i and v_i from the symbolic closed loop (given the NumPy backend's y_i) and its
    networks' inputs z_i against the naive ones; with the model-based controller, f1, f2 along
    their own arguments whatever the networks take."""
    from heli_sym.control.closed_loop import closed_loop

    cfg = spec_config(name, extra)
    cl = closed_loop(cfg.networks)
    inp = cfg.packed
    nb = NumpyBackend(cfg.networks)
    P = nb.problem(inp)
    for t, x in states(cfg, np.random.default_rng(3), 4):
        _, y = nb.rhs(t, x, inp)
        xp = x[:N_XP]
        got = cl.core_fn(t, xp, y[0], y[1], inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
        want_dot, (s1, s2, v1, v2, _, _) = P.core(t, xp, lambda z, y=y: y[0], lambda z, y=y: y[1])
        np.testing.assert_allclose(np.array(got[0]).ravel(), want_dot, rtol=1e-9, atol=1e-10, err_msg=f"t={t}")
        np.testing.assert_allclose([float(g) for g in got[1:]], [s1, s2, v1, v2], rtol=1e-10, atol=1e-14)
        if cfg.controller.kind == "adaptive":
            _, _, _, _, _, (z1, z2) = naive(cfg, t, x)
            np.testing.assert_allclose(np.array(cl.z1_fn(t, xp, inp["pc"])).ravel(), z1, rtol=1e-12, atol=1e-15)
            z2s = cl.z2_fn(t, xp, y[0], inp["pc"], inp["lat1"], inp["pm"])
            np.testing.assert_allclose(np.array(z2s).ravel(), z2, rtol=1e-10, atol=1e-15)


def test_model_terms_take_canonical_arguments():
    """The argument orders written by hand in numpy_backend (f1_model, f2_model and the stacks
    in _Problem.core) are model.signals' Z1, Z2 (the values: test_small_specs_match_symbolic
    with the model-based controller)."""
    assert Z1 == ("q1", "dq1", "dq3", "ddq3", "q1d", "dq1d", "ddq1d")
    assert Z2 == ("tau1", "q2", "dq2", "dq2d", "ddq2d", "q2d", "q3", "dq3", "ddq3")


def test_every_signal_is_formed():
    """_Problem.core forms every signal of model.signals (tau1 after network 1)."""
    from heli_sym.sim import numpy_backend as nbm

    assert set(nbm._SIGNALS_1) | {"tau1"} == set(SIGNALS)


# --- steps ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SPECS))
def test_small_specs_step(name):
    cfg = spec_config(name)
    spec, inp = cfg.networks, cfg.packed
    nb = NumpyBackend(spec)
    for k, (t, x) in enumerate(states(cfg, np.random.default_rng(11), 3)):
        h = (1e-5, 1e-4, 3e-5)[k]
        xn, err, y = nb.step(t, h, x, inp, cfg.tolerances, cfg.simulation.rtol)
        assert xn.shape == (spec.n_state,) and y.shape == (2,)
        assert np.all(np.isfinite(xn)) and np.isfinite(err) and err >= 0
        np.testing.assert_array_equal(y, nb.rhs(t, x, inp)[1])
        assert not np.array_equal(xn[N_XP:], x[N_XP:])  # the weights moved


def test_advance_on_a_small_spec():
    cfg = spec_config("sincos")
    x = np.zeros(cfg.networks.n_state)
    x[:N_XP] = cfg.initial_state
    stats, log = np.zeros(6), Log()
    st, h = _advance(NumpyBackend(cfg.networks), cfg, 0.0, 0.01, x, cfg.simulation.h0, log, stats)
    assert st == 0 and stats[4] == 0.01 and stats[0] > 10 and h > 0
    assert np.max(np.abs(x[N_XP:])) > 0 and np.all(np.isfinite(x))
    t, xp, y = log.arrays()
    assert xp.shape == (t.size, N_XP) and y.shape == (t.size, 2) and t.size > 0


def test_step_refined_tenfold_agrees_to_order():
    """One step of h against ten of h/10: their difference is the big step's local error,
    O(h^4) for the third-order method, so it falls ~16x when h halves; the step's own error
    estimate (the embedded second-order solution's) ~8x. Steps small against the rotor
    (q3' ~ 125 rad/s): beyond ~1e-4 s they are outside the asymptotic range."""
    cfg = spec_config("2c-on-3")
    spec, inp, atol, rtol = cfg.networks, cfg.packed, cfg.tolerances, cfg.simulation.rtol
    nb = NumpyBackend(spec)
    for t, x in states(cfg, np.random.default_rng(5), 2):  # near the operating point
        w = np.maximum(np.abs(x), 1.0) * rtol + atol  # the driver's scale, plant and weights alike
        d, est = [], []
        for h in (4e-5, 2e-5, 1e-5):
            big, e, _ = nb.step(t, h, x, inp, atol, rtol)
            small = x.copy()
            for k in range(10):
                small = nb.step(t + k * h / 10, h / 10, small, inp, atol, rtol)[0]
            dd = np.abs(big - small) / w
            d.append((dd[:N_XP].max(), dd[spec.weights(0)].max(), dd[spec.weights(1)].max()))
            est.append(e)
        d = np.array(d)
        orders = np.log2(d[:-1] / d[1:])  # per step-size pair, for plant, W1, W2
        assert np.all((orders > 3.5) & (orders < 4.5)), (d, orders)
        assert d[-1, 0] < 0.1  # the two agree within the tolerance
        orders_est = np.log2(np.array(est[:-1]) / np.array(est[1:]))
        assert np.all((orders_est > 2.6) & (orders_est < 3.4)), (est, orders_est)


# --- the sizes and the errors ---------------------------------------------------------------------
def test_centres_and_switching_per_input_counts():
    lat = np.array([[0.0, 1.0, 1.0], [-1.0, 0.5, 0.5]])  # 2 centres on [0, 1], 5 on [-1, 1]
    C = centres(lat, (2, 5))
    assert C.shape == (10, 2)
    np.testing.assert_array_equal(C[:5, 0], 0.0)  # first input slowest
    np.testing.assert_array_equal(C[:5, 1], [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(C[5:, 0], 1.0)
    # at the range centres v = 1; at an input's edge (1 half-width) and beyond r2 = 1.5, 0
    assert switching(np.array([0.5, 0.0]), lat, (2, 5), 0.8, 1.5) == 1.0
    assert switching(np.array([0.5, 1.0]), lat, (2, 5), 0.8, 1.5) == pytest.approx(_u(1.0, 0.8, 1.5))
    assert switching(np.array([2.0, 0.0]), lat, (2, 5), 0.8, 1.5) == 0.0
    Z = np.array([[0.5, 0.5, 2.0], [0.0, 1.0, 0.0]])  # a batch (m, B)
    np.testing.assert_allclose(switching(Z, lat, (2, 5), 0.8, 1.5), [1.0, _u(1.0, 0.8, 1.5), 0.0])


def test_sizes_come_from_the_spec():
    cfg = spec_config("5c-on-2")
    spec = cfg.networks
    assert spec.nodes == (25, 20)
    nb = NumpyBackend(spec)
    f, _ = nb.rhs(7.0, np.r_[cfg.initial_state, np.zeros(45)], cfg.packed)
    assert f.shape == (N_XP + 45,)
    with pytest.raises(ValueError, match="state of shape"):
        nb.rhs(7.0, np.zeros(load_config("default").networks.n_state), cfg.packed)
    with pytest.raises(ConfigError, match="lat1: expected a 2 x 3"):
        nb.rhs(7.0, np.zeros(spec.n_state), load_config("default").packed)
    with pytest.raises(TypeError, match="coefficients="):
        NumpyBackend({"A": np.zeros((4, 4))})
    assert NumpyBackend().spec == load_config("default").networks
