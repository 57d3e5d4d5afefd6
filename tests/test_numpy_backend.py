"""The independent NumPy backend against the generated C, the symbolic derivations and SciPy."""

import numpy as np
import pytest

from heli_sym import config
from heli_sym.control.vectors import N_XP
from heli_sym.sim.numpy_backend import NumpyBackend, f1_model, f2_model, reference
from heli_sym.sim.backend import Log
from heli_sym.sim.run import initial_full_state, run

from _helpers import advance as _advance

TIGHT = ["simulation.rtol=1e-10", "simulation.atol=1e-12", "simulation.atol_dq=1e-10", "simulation.atol_w=1e-12"]
# A soft robust term (slope f^2/omega = 0.04) keeps the tight-tolerance runs short: with the
# default slope of 40 the start, off network 2's domain, is 40x stiffer. The comparison is
# between backends, so any valid configuration serves.
SOFT = ["controller.f1U=2e-4", "controller.f2U=1e-4", "controller.omega1=1e-6", "controller.omega2=1e-6"]
# the default configuration's networks: the size of the state in the tests that use it
N_STATE = config.load_config("default").networks.n_state


def _weights(cfg):
    """The slices of W1, W2 in the state of configuration cfg."""
    spec = cfg.networks
    return spec.weights(0), spec.weights(1)


def _numpy_for(nb, cfg):
    """The NumPy backend of cfg's networks (``nb``, the default's, when they are the same: the
    'printed' configuration takes the raw q3 where the default takes cos_psi)."""
    return nb if cfg.networks == nb.spec else NumpyBackend(cfg.networks)


def _c_for(cb, cfg):
    """The C backend of cfg's networks (``cb``, the default's, when they are the same)."""
    from heli_sym.sim.c_backend import CBackend

    return cb if cfg.networks == cb.spec else CBackend(cfg.networks)


@pytest.fixture(scope="module")
def cb():
    from heli_sym.sim.c_backend import CBackend

    return CBackend()


@pytest.fixture(scope="module")
def nb():
    return NumpyBackend()




# --- reference -------------------------------------------------------------------------------
@pytest.mark.parametrize("periodic", [0.0, 1.0])
@pytest.mark.parametrize("smooth", [0.0, 1.0])
def test_reference_matches_symbolic(smooth, periodic):
    from heli_sym.model.reference import BREAKS, reference_function

    f = reference_function()
    rng = np.random.default_rng(3)
    ts = np.r_[rng.uniform(0, 78, 40), BREAKS, np.array(BREAKS) - 1e-9, 0.0, 78.0, 6.0 + 1e-9, 345.6]
    for t in ts:
        for scale, phase in ((1.0, 0.0), (0.7, 0.3)):
            want = np.array([float(v) for v in f(t, scale, phase, smooth, 0.5, periodic)])
            got = np.array(reference(t, scale, phase, smooth, 0.5, periodic))
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14, err_msg=f"t={t}")


# --- right-hand side -------------------------------------------------------------------------
CASES = {
    "default": ("default", []),
    "model-based": ("default", ["controller.kind='model-based'"]),
    "model-based-error": ("default", ["controller.kind='model-based'", "controller.model_error=0.1"]),
    "d_printed": ("default", ["plant.d_variant='printed'"]),
    "printed": ("printed", []),
    "smoothed": ("default", ["reference.variant='smoothed'", "reference.q2d_scale=0.8"]),
    "periodic": ("default", ["reference.q2d_shape='periodic'", "reference.variant='smoothed'"]),
    "learned-printed-law": ("default", ["controller.kind='learned'", "controller.weight_law='printed'"]),
}


def _states(cfg, rng, n=10):
    """Random (t, x): half near the operating point (networks active), half broadly scattered."""
    tau_f = cfg.filter.tau_f
    c = cfg.reference
    n_state = cfg.networks.n_state
    out = []
    for k in range(n):
        t = rng.uniform(6.5, 75)
        r = reference(t, c.q2d_scale, c.q1d_phase, 1.0 if c.variant == "smoothed" else 0.0, c.smooth_width)
        x = np.zeros(n_state)
        if k % 2 == 0:
            dq3, ddq3 = rng.uniform(-130, -120), rng.uniform(-20, 20)
            x[:N_XP] = [r[0] + 1e-4 * rng.normal(), r[3] + 0.05 * rng.normal(), rng.uniform(-50, 50),
                        r[1] + 1e-4 * rng.normal(), r[4] + 0.05 * rng.normal(), dq3, dq3 - tau_f * ddq3]
        else:
            t = rng.uniform(0, 78)
            x[:N_XP] = cfg.initial_state + rng.normal(size=N_XP) * [0.05, 0.3, 1, 0.05, 0.1, 3, 3]
        x[N_XP:] = 1e-4 * rng.normal(size=n_state - N_XP)
        out.append((t, x))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_rhs_matches_c(cb, nb, case):
    name, sets = CASES[case]
    cfg = config.load_config(name, sets)
    inp = cfg.packed
    cb, nb = _c_for(cb, cfg), _numpy_for(nb, cfg)
    rng = np.random.default_rng(7)
    active = 0
    for t, x in _states(cfg, rng):
        fc, yc = cb.rhs(t, x, inp)
        fn, yn = nb.rhs(t, x, inp)
        assert fn.shape == (cfg.networks.n_state,) and yn.shape == (2,)
        np.testing.assert_allclose(fn[:N_XP], fc[:N_XP], rtol=1e-10, atol=1e-12, err_msg=f"{case} t={t}")
        np.testing.assert_allclose(yn, yc, rtol=1e-10, atol=1e-100, err_msg=f"{case} t={t}")  # S < 1e-121 is flushed
        for sl in _weights(cfg):
            scale = max(np.max(np.abs(fc[sl])), 1e-300)
            assert np.max(np.abs(fn[sl] - fc[sl])) <= 1e-10 * scale, f"{case} t={t}"
        active += np.all(np.abs(yc) > 1e-12)
    if name == "default":
        assert active >= 3  # the comparison did exercise both networks


# --- model-based terms against the symbolic derivations --------------------------------------
def test_f_model_matches_derivations():
    from heli_sym.model.derivations import UnknownFunctions
    from heli_sym.model.plant import plant

    P = plant()
    uf = UnknownFunctions(P)
    rng = np.random.default_rng(11)
    p0 = P.pvec()
    for k in range(30):
        p = p0 * (1 + 0.2 * rng.uniform(-1, 1, p0.size)) if k % 2 else p0
        gamma = rng.uniform(0.5, 2.0)
        dq3 = rng.uniform(-140, -100) if k % 3 else rng.uniform(50, 140)  # both signs of the rotor speed
        z1 = np.array([rng.uniform(-0.4, -0.1), rng.normal(0, 0.05), dq3, rng.normal(0, 20),
                       rng.uniform(-0.4, -0.2), rng.normal(0, 0.01), rng.normal(0, 0.001)])
        z2 = np.array([rng.normal(0, 2e-4), rng.normal(0, 0.5), rng.normal(0, 0.2), rng.normal(0, 0.1),
                       rng.normal(0, 0.03), rng.normal(0, 0.5), rng.uniform(-50, 50), dq3, rng.normal(0, 20)])
        np.testing.assert_allclose(f1_model(z1, gamma, p), float(uf.f1(z1, gamma, p)), rtol=1e-10)
        np.testing.assert_allclose(f2_model(z2, gamma, p), float(uf.f2(z2, gamma, p)), rtol=1e-10)


# --- one step --------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["default", "model-based", "printed"])
def test_step_matches_c(cb, nb, case):
    """One ROS34PW2 step with the structured Jacobian: increments and error estimate."""
    if not hasattr(cb, "step"):
        pytest.skip("this C backend exposes no single step")
    name, sets = CASES[case]
    cfg = config.load_config(name, sets)
    inp, atol, rtol = cfg.packed, cfg.tolerances, cfg.simulation.rtol
    cb, nb = _c_for(cb, cfg), _numpy_for(nb, cfg)
    rng = np.random.default_rng(17)
    for k, (t, x) in enumerate(_states(cfg, rng, 4)):
        h = (1e-5, 1e-4, 1e-3, 3e-5)[k]
        xc, ec, yc = cb.step(t, h, x, inp, atol, rtol)
        xn, en, yn = nb.step(t, h, x, inp, atol, rtol)
        np.testing.assert_allclose(yn, yc, rtol=1e-10, atol=1e-100)
        np.testing.assert_allclose(en, ec, rtol=1e-7)
        dc, dn = xc - x, xn - x  # increments, resolved down to the rounding of x
        ulp = 8 * np.finfo(float).eps * np.abs(x)
        tol_p = 1e-8 * np.max(np.abs(dc[:N_XP])) + ulp[:N_XP].max()
        np.testing.assert_allclose(dn[:N_XP], dc[:N_XP], rtol=1e-8, atol=tol_p)
        for sl in _weights(cfg):
            assert np.all(np.abs(dn[sl] - dc[sl]) <= 1e-8 * np.max(np.abs(dc[sl])) + ulp[sl])


# --- integration -----------------------------------------------------------------------------
def test_run_matches_c(cb, nb):
    """Tight-tolerance run over the initial transient: same steps, same end state, same log."""
    cfg = config.load_config("default", TIGHT + SOFT)
    rc = run(cfg, cb, t_final=0.01)
    rn = run(cfg, nb, t_final=0.01)
    assert rc.status == rn.status == "ok"
    assert abs(rn.steps - rc.steps) <= max(2, rc.steps // 200) and rn.steps > 100
    assert rc.rejected > 0  # a retry's own contraction pass (driver: precontract) is exercised
    np.testing.assert_allclose(rn.x_final[:N_XP], rc.x_final[:N_XP], rtol=1e-8, atol=1e-12)
    W = rc.x_final[N_XP:]
    assert np.max(np.abs(W)) > 0
    assert np.max(np.abs(rn.x_final[N_XP:] - W)) <= 1e-8 * np.max(np.abs(W))
    assert rn.t.shape == rc.t.shape
    np.testing.assert_allclose(rn.t, rc.t, rtol=0, atol=1e-8)
    np.testing.assert_allclose(rn.xp, rc.xp, rtol=1e-7, atol=1e-10)


def test_moving_reference_with_retries_matches_c(cb, nb):
    """Where the reference moves fast (q2d rising after t = 6 s, the stage times matter to the
    contractions the C driver forms in advance) and steps are rejected (retries form their
    own): the same steps and the same state as the NumPy backend."""
    cfg = config.load_config("default", SOFT)
    x0 = initial_full_state(cfg)
    x0[0], x0[1] = -0.2, 0.02
    x0[N_XP:] = 1e-4 * np.random.default_rng(1).normal(size=N_STATE - N_XP)
    out = {}
    for be in (cb, nb):
        x, stats, log = x0.copy(), np.zeros(6), Log()
        st, h = _advance(be, cfg, 7.0, 7.3, x, 5e-3, log, stats)
        out[be.name] = (st, h, stats.copy(), x)
    (sc, hc, stc, xc), (sn, hn, stn, xn) = out["c"], out["numpy"]
    assert sc == sn == 0 and stc[1] > 0, stc  # some attempts were rejected
    assert hn == pytest.approx(hc, rel=1e-6)  # the same next step size
    np.testing.assert_array_equal(stn[[0, 1]], stc[[0, 1]])
    np.testing.assert_allclose(xn[:N_XP], xc[:N_XP], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(xn[N_XP:], xc[N_XP:], rtol=0, atol=1e-8 * np.max(np.abs(xc[N_XP:])))


def test_weight_error_with_decay_term_matches_c(cb, nb):
    """With a strong leakage (sigma = 1) the bound on the decay term c5 W of the weights' error
    is not small enough, so the C driver scans W (heli_driver_counts[2]) instead: the same steps
    and state as the NumPy backend, which always forms the whole error. (The scan's indexing is
    checked directly in test_specs.py: here the W term stays too small to move a step.)"""
    cfg = config.load_config("default", ["controller.sigma1=1", "controller.sigma2=1"])
    x0 = initial_full_state(cfg)
    x0[N_XP:] = 1e-2 * np.random.default_rng(2).normal(size=N_STATE - N_XP)
    c0, c1 = np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
    out = {}
    for be in (cb, nb):
        x, stats, log = x0.copy(), np.zeros(6), Log()
        if be is cb:
            cb.hook("heli_driver_counts", c0)
        st, _ = _advance(be, cfg, 1.0, 1.03, x, 1e-4, log, stats)
        if be is cb:
            cb.hook("heli_driver_counts", c1)
        out[be.name] = (st, stats.copy(), x)
    (sc, stc, xc), (sn, stn, xn) = out["c"], out["numpy"]
    assert sc == sn == 0 and stc[0] > 50
    assert (c1 - c0)[2] > stc[0]  # most attempts of both networks scanned W
    np.testing.assert_array_equal(stn[[0, 1]], stc[[0, 1]])
    np.testing.assert_allclose(xn[:N_XP], xc[:N_XP], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(xn[N_XP:], xc[N_XP:], rtol=0, atol=1e-8 * np.max(np.abs(xc[N_XP:])))


def test_driver_forms_contractions_and_reference_once(cb):
    """The C driver forms the next step's contractions in the update's pass and takes its
    stage-0 reference from the accepted step's last stage: a pass of their own only at the start
    and for each retry, heli_ref only at the start and after landings on a breakpoint."""
    cfg = config.load_config("default")
    before, after = np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
    x, stats, log = initial_full_state(cfg), np.zeros(6), Log()
    cb.hook("heli_driver_counts", before)
    st, _ = _advance(cb, cfg, 5.9, 6.4, x, 1e-3, log, stats, breaks=[6.0, 12.0])
    cb.hook("heli_driver_counts", after)
    d_ref, d_pre, _ = after - before
    assert st == 0 and stats[0] > 100 and stats[1] > 0
    assert d_pre == 1 + stats[1]
    assert 1 <= d_ref <= 2  # the start, and the landing on t = 6 unless t + h is 6 bitwise


def test_breakpoint_landing_matches_c(cb, nb):
    """Land on t = 6, restart there (also when a chunk starts on it), as the C driver does."""
    cfg = config.load_config("default")
    x0 = initial_full_state(cfg)
    x0[0], x0[1] = -0.2, 0.0
    x0[N_XP:] = 1e-4 * np.random.default_rng(0).normal(size=N_STATE - N_XP)
    res = {}
    for be in (cb, nb):
        x, stats, log, h = x0.copy(), np.zeros(6), Log(), 1e-4
        out = []
        for a, b in ((5.99, 6.0), (6.0, 6.01)):
            st, h = _advance(be, cfg, a, b, x, h, log, stats, breaks=[6.0, 12.0], log_dt=1e-3)
            out.append((st, h, stats.copy()))
        res[be.name] = (x, out, log)
    (xc, oc, lc), (xn, on, ln) = res["c"], res["numpy"]
    for (sc, hc, stc), (sn, hn, stn) in zip(oc, on):
        assert sc == sn == 0
        np.testing.assert_allclose(hn, hc, rtol=1e-6)
        np.testing.assert_array_equal(stn[[0, 1, 4, 5]], stc[[0, 1, 4, 5]])
        np.testing.assert_allclose(stn[2:4], stc[2:4], rtol=1e-6)
    assert on[0][2][4] == 6.0  # landed exactly on the breakpoint
    np.testing.assert_allclose(xn[:N_XP], xc[:N_XP], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(xn[N_XP:], xc[N_XP:], rtol=0, atol=1e-8 * np.max(np.abs(xc[N_XP:])))
    for a, b in zip(ln.arrays(), lc.arrays()):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9)
    assert ln.last == pytest.approx(lc.last, abs=1e-9)


def test_integrator_matches_scipy(nb):
    """The ROS34PW2 loop against SciPy's BDF on the plant (learned kind: weights constant)."""
    from scipy.integrate import solve_ivp

    cfg = config.load_config("default", SOFT + ["simulation.rtol=1e-9", "simulation.atol=1e-11", "simulation.atol_dq=1e-9",
                                  "controller.kind='learned'"])
    inp = cfg.packed
    x0 = initial_full_state(cfg)
    x0[N_XP:] = 1e-3 * np.random.default_rng(5).normal(size=N_STATE - N_XP)
    W = x0[N_XP:].copy()

    def f(t, xp):
        return nb.rhs(t, np.r_[xp, W], inp)[0][:N_XP]

    T = 0.005
    ref = solve_ivp(f, (0, T), x0[:N_XP], method="BDF", rtol=1e-12, atol=1e-14)
    assert ref.success
    x, stats = x0.copy(), np.zeros(6)
    st, _ = _advance(nb, cfg, 0.0, T, x, cfg.simulation.h0, Log(), stats)
    assert st == 0 and stats[4] == T and stats[0] > 100
    assert np.array_equal(x[N_XP:], W)  # no adaptation
    xr = ref.y[:, -1]
    assert np.all(np.abs(x[:N_XP] - xr) <= 1e-8 * np.maximum(np.abs(xr), 1.0)), (x[:N_XP], xr)


# --- divergence and budget -------------------------------------------------------------------
def test_divergence_bound_returns_1(cb, nb):
    cfg = config.load_config("default", ["simulation.max_abs_q1=0.1505"])  # the initial transient leaves it
    got = {}
    for be in (cb, nb):
        x, stats, log = initial_full_state(cfg), np.zeros(6), Log()
        st, _ = _advance(be, cfg, 0.0, 0.5, x, cfg.simulation.h0, log, stats)
        assert st == 1
        assert abs(x[0]) > 0.1505 and stats[4] < 0.5
        got[be.name] = stats.copy()
    assert got["numpy"][0] == got["c"][0]
    # the same step at which the bound is left; its time through the step sizes, which follow
    # the two error estimates: those agree to ~4e-8 in this stiff transient (near-cancelling
    # stages), and the step ceiling carries a rejected size forward (measured 4e-9 apart)
    assert got["numpy"][4] == pytest.approx(got["c"][4], rel=1e-8)


def test_nan_state_returns_1(nb):
    cfg = config.load_config("default")
    x, stats = initial_full_state(cfg), np.zeros(6)
    x[N_XP + 5] = np.nan
    st, h = _advance(nb, cfg, 0.0, 0.1, x, 1e-6, Log(), stats)
    assert st == 1 and stats[5] == 1 and stats[0] == 0 and stats[1] > 0 and h < 1e-14


def test_a_retry_is_never_snapped_back_to_the_landing_it_replaces(nb, monkeypatch):
    """A step lands on a breakpoint when it comes within 1e-13 |target| of it. A rejected landing's
    retry, shorter by the controller's factor, came that close again and was lengthened back to the
    rejected size: an endless loop where the landing's error falls too slowly (the reference jumps
    at 12 s; seen with all tolerances 1000x tighter). Here an attempt's error is its size over
    6.6e-12 s, from 7.73e-12 s before the breakpoint: the retry halves the rest and the loop ends."""
    cfg = config.load_config("default")
    sizes = []

    def step(self, P, t, h, x, atol, rtol, x_new, U, Xs):
        sizes.append(h)
        if len(sizes) > 100:
            raise RuntimeError(f"endless retries of a {h:.3g} s step")
        np.copyto(x_new, x)
        return h / 6.6e-12, (0.0, 0.0)

    monkeypatch.setattr(NumpyBackend, "_step", step)
    x, stats = initial_full_state(cfg), np.zeros(6)
    st, _ = _advance(nb, cfg, 12.0 - 7.729e-12, 12.0, x, 7.729e-12, Log(), stats, breaks=[12.0])
    assert st == 0 and stats[4] == 12.0 and stats[1] == 1 and len(sizes) == 3
    assert sizes[1] < sizes[0] and sizes[1] + sizes[2] == pytest.approx(sizes[0], rel=1e-3)


def test_step_budget_returns_2(nb):
    """The budget is on the cumulative accepted steps: status 2 with detail 2 once stats[0]
    reaches it (before or during the span); the run reports it as step_budget, not diverged."""
    cfg = config.load_config("default")
    x, stats = initial_full_state(cfg), np.zeros(6)
    stats[0] = 15
    st, _ = _advance(nb, cfg, 0.0, 0.1, x, 1e-6, Log(), stats, max_steps=15)
    assert st == 2 and stats[5] == 2 and stats[0] == 15
    x, stats = initial_full_state(cfg), np.zeros(6)
    st, _ = _advance(nb, cfg, 0.0, 0.1, x, 1e-6, Log(), stats, max_steps=12)
    assert st == 2 and stats[5] == 2 and stats[0] == 12 and 0 < stats[4] < 0.1

    class Capped:  # the NumPy backend with a budget of 12 steps whatever the run passes
        name = "numpy"
        rhs = staticmethod(nb.rhs)

        def advance(self, *a):
            return nb.advance(*a[:11], 12, *a[12:])

    res = run(cfg, Capped(), t_final=0.5)
    assert res.status == "step_budget" and res.steps == 12 and "budget" in res.reason
