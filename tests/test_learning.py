"""Deterministic-learning diagnostics (heli_sym.learning) against plain implementations: the
Kronecker Gram against an explicit regressor, the dual ridge fit against the primal one, the
spectrum against the eigenvalues of Phi^T Phi / M, the per-period means against analytic means."""

import math

import numpy as np
import pytest

from heli_sym import learning as L
from heli_sym.errors import ConfigError

CENTRES = (2, 3, 4)
LAT = np.array([[-1.0, 2.0, 1.5], [0.0, 0.5, 0.4], [-2.0, 1.0, 0.8]])  # [lo, spacing, length]


def _regressor(Z):
    """S(z) for each row, node order first input slowest, from the definition (np.kron)."""
    rows = []
    for z in Z:
        s = np.ones(1)
        for d, c in enumerate(CENTRES):
            s = np.kron(s, np.exp(-(((z[d] - (LAT[d, 0] + np.arange(c) * LAT[d, 1])) / LAT[d, 2]) ** 2)))
        rows.append(s)
    return np.array(rows)


@pytest.fixture
def orbit():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    Z = np.c_[np.cos(t), 0.5 + 0.4 * np.sin(t), 0.3 * np.cos(3 * t)]
    return t, Z


def test_gram_and_output_match_the_explicit_regressor(orbit):
    _, Z = orbit
    Phi = _regressor(Z)
    phis = L.input_gaussians(Z, LAT, CENTRES)
    v = 0.5 + 0.5 * np.cos(np.arange(Z.shape[0]))
    assert np.allclose(L.gram(phis, phis), Phi @ Phi.T, rtol=1e-12, atol=1e-14)
    assert np.allclose(L.gram(phis, phis, v, v), (v[:, None] * Phi) @ (v[:, None] * Phi).T, rtol=1e-12, atol=1e-14)
    W = np.random.default_rng(1).normal(size=math.prod(CENTRES))
    assert np.allclose(L.network_output(W, Z, LAT, CENTRES, chunk=37), Phi @ W, rtol=1e-12, atol=1e-14)


def test_spectrum_is_that_of_psi(orbit):
    _, Z = orbit
    Phi = _regressor(Z)
    phis = L.input_gaussians(Z, LAT, CENTRES)
    ev = L.pe_spectrum(L.gram(phis, phis))
    ref = np.sort(np.linalg.eigvalsh(Phi.T @ Phi / Z.shape[0]))[::-1]
    n = Phi.shape[1]
    assert np.allclose(ev[:n], ref, rtol=1e-8, atol=1e-12 * ref[0])
    assert np.all(ev[n:] < 1e-12 * ev[0])   # rank at most the node count


def test_dual_ridge_fit_equals_the_primal_one(orbit):
    t, Z = orbit
    Phi = _regressor(Z)
    f = np.sin(t) + 0.1 * np.cos(5 * t)
    tr, te = np.arange(0, 400, 2), np.arange(1, 400, 2)
    phis = L.input_gaussians(Z, LAT, CENTRES)
    pa, pb = [p[tr] for p in phis], [p[te] for p in phis]
    fit = L.ridge_fit(L.gram(pa, pa), f[tr], L.gram(pb, pa), f[te])
    lam = fit["ridge"] * np.mean(np.sum(Phi[tr] ** 2, axis=1))
    A = Phi[tr]
    w = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ f[tr])
    err = np.sqrt(np.mean((Phi[te] @ w - f[te]) ** 2)) / np.sqrt(np.mean(f[te] ** 2))
    assert fit["rel_rms"] == pytest.approx(err, rel=1e-4)   # conditioning at the smallest ridge level
    # a function the lattice holds exactly is fitted to nothing; the best level wins
    w0 = np.random.default_rng(2).normal(size=A.shape[1])
    exact = L.ridge_fit(L.gram(pa, pa), Phi[tr] @ w0, L.gram(pb, pa), Phi[te] @ w0)
    assert exact["rel_rms"] < 1e-3


def test_ridge_at_a_level_in_units_of_psi_is_the_primal_ridge(orbit):
    """ridge_at's level is in units of Psi = Phi^T Phi / M: (Psi + level I) w = Phi^T f / M."""
    t, Z = orbit
    Phi = _regressor(Z)
    f = np.cos(t) + 0.3
    tr, te = np.arange(0, 400, 2), np.arange(1, 400, 2)
    phis = L.input_gaussians(Z, LAT, CENTRES)
    pa, pb = [p[tr] for p in phis], [p[te] for p in phis]
    A, M, level = Phi[tr], tr.size, 1e-3
    w = np.linalg.solve(A.T @ A / M + level * np.eye(A.shape[1]), A.T @ f[tr] / M)
    err = np.sqrt(np.mean((Phi[te] @ w - f[te]) ** 2)) / np.sqrt(np.mean(f[te] ** 2))
    assert L.ridge_at(L.gram(pa, pa), f[tr], L.gram(pb, pa), f[te], level) == pytest.approx(err, rel=1e-8)


def test_pe_summary_counts_and_time_constants():
    ev = np.array([2.0, 1.0, 1e-2, 1.5e-3, 5e-4, 1e-8])
    s = L.pe_summary(ev, Gamma=4.0, k=0.5, sigma=1e-3)
    assert s["directions_above_1e-3"] == 3   # 2.0, 1.0, 1e-2 (1.5e-3 / 2 < 1e-3)
    assert s["eig_ratio_5"] == pytest.approx(5e-4 / 2.0)
    assert s["tau_s"]["1"] == pytest.approx(1 / (4.0 * (2.0 / 0.5 + 1e-3)))
    assert s["lambda_last_above"] == 1e-2


def test_period_sink_keeps_the_mean_of_each_period_and_the_last_period_only():
    sink = L._PeriodSink(3)

    class Info:
        pass

    sink.open(Info())
    T = L.PERIOD
    for t in np.arange(0.0, L.periods_t_final(3) + 0.5, 0.5):
        W = np.array([t, t * t])
        ts = np.array([t])
        sink.chunk(ts, np.zeros((1, 7)), np.zeros((1, 2)), np.zeros((1, 3)), (t, W, -W))
    for p in (1, 2, 3):
        a, b = L.period_window(p)
        m = sink.means[0][p - 1].mean()
        assert m[0] == pytest.approx((a + b) / 2, rel=1e-9)               # linear: exact
        assert m[1] == pytest.approx((b ** 3 - a ** 3) / (3 * T), rel=1e-4)  # trapezoid on t^2
        assert np.allclose(sink.means[1][p - 1].mean(), -m)
    kept = np.concatenate([r[0] for r in sink.rows])
    assert kept.min() >= L.period_window(3)[0] - 1e-9
    assert sink.means[0][0].prev is None and sink.means[1][0].prev is None   # closed periods keep their sum only


def test_settle_time_and_period_statistics():
    t = np.linspace(0, L.periods_t_final(2), 20001)
    e = np.exp(-t)
    assert L.settle_time(t, e, 1e-3) == pytest.approx(-np.log(1e-3), abs=0.02)
    assert L.settle_time(t, 0 * t, 1e-3) == 0.0
    rms, mx = L._by_period(t, e, 2)
    assert mx[0] == pytest.approx(1.0) and mx[1] == pytest.approx(math.exp(-L.period_window(2)[0]), rel=1e-3)
    a, b = 0.0, L.period_window(1)[1]
    assert rms[0] == pytest.approx(math.sqrt((1 - math.exp(-2 * b)) / (2 * (b - a))), rel=1e-4)


def test_learning_runs_refuse_bad_lengths():
    from heli_sym import load_config

    cfg = load_config("designed")
    with pytest.raises(ConfigError, match="periods"):
        L.learn_periods(cfg, 0)
    with pytest.raises(ConfigError, match="average"):
        L.learn_periods(cfg, 2, average=3)
    with pytest.raises(ConfigError, match="adaptive"):
        L.learn_periods(cfg.replace({"controller.kind": "learned"}), 2)
    with pytest.raises(ConfigError, match="controller"):
        L.controller_config(cfg, "bogus")


def test_adaptation_is_chosen_from_the_spectrum():
    from heli_sym import load_config
    from heli_sym.reports import learning as R

    cfg = load_config("designed")
    pe = lambda lam: {"pe": {"lambda_last_above": lam}}  # noqa: E731
    ad = R.choose_adaptation({"n1": pe(0.02), "n2": pe(1e-9)}, cfg)
    # the last direction above 1e-3 converges in a quarter period: Gamma lambda / k = 1 / TARGET_TAU
    assert ad["Gamma1"] * 0.02 / cfg.controller.k1 * R.TARGET_TAU == pytest.approx(1.0, rel=0.05)
    assert ad["sigma1"] == pytest.approx(R.SIGMA_SHARE * 0.02 / cfg.controller.k1, rel=0.05)
    assert ad["Gamma2"] == R.ADAPT_LIMIT   # a weak direction: Gamma capped
    assert ad["sigma2"] <= cfg.controller.sigma2


def test_learn_periods_from_the_command_line(tmp_path):
    """heli-sym learn --periods: one period of the designed networks, W_bar stored and loadable;
    bad lengths are one error line and exit 2."""
    import subprocess
    import sys

    from heli_sym import Knowledge, load_config

    out = tmp_path / "k.h5"
    cmd = [sys.executable, "-m", "heli_sym.cli", "learn", "--config", "designed", "--periods", "1", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "learned over 1 period (" in r.stdout and "W_bar over the last 1" in r.stdout and "n/a (one period)" in r.stdout
    kn = Knowledge.load(out, load_config("designed"))
    assert kn.windows[0] == pytest.approx(L.period_window(1)) and np.any(kn.W1 != 0)
    for bad, field in ((["--periods", "0"], "periods"), (["--periods", "2", "--average", "3"], "average"),
                       (["--periods", "2", "--t-final", "10"], "--periods"), (["--average", "1"], "--average")):
        r = subprocess.run([sys.executable, "-m", "heli_sym.cli", "learn", *bad, "--out", str(tmp_path / "x.h5")],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and field in r.stderr, (bad, r.stderr)
    assert not (tmp_path / "x.h5").exists()
