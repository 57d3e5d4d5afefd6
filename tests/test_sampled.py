"""The sampled-data closed loop (heli_sym.embedded.sampled): the embedded controller at a sample
rate, its inputs held on the plant in C, against heli-sym's continuous-time run.

Measured on the default configuration over the first second (max over the log every 10 ms of
|sampled - continuous|; q1 m, q2 q3 rad, dq1 m/s, dq2 dq3 rad/s):

    rate     q1       q2       q3       dq1      dq2      dq3
    20 kHz   1.2e-6   7.7e-5   5.2e-5   2.0e-6   1.3e-4   1.7e-4
    40 kHz   6.1e-7   3.9e-5   2.6e-5   9.6e-7   3.9e-5   8.6e-5
    80 kHz   3.1e-7   1.9e-5   1.3e-5   4.7e-7   2.0e-5   4.3e-5

first order in T, as a zero-order hold is. The tests take 40 and 80 kHz: below about 30 kHz the
sampled loop chatters in channel 2 during the transient (network 2 is off, v2 = 0, and the robust
term's slope f2U^2/omega2 = 10 through b2 = c22 q3'^2 gives a mode near -6e4 1/s, T |lambda| > 2),
and there the state depends on perturbations of 1e-12 by up to 1e-3 rad/s in dq2: a tolerance at
20 kHz would test that chattering, not the agreement.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import heli_sym
from heli_sym.control.vectors import AUX
from heli_sym.errors import BuildError, ConfigError
from heli_sym.sim.run import run

# 2x the errors measured at 40 kHz (table above)
TOL_40K = np.array([1.3e-6, 8e-5, 5.5e-5, 2e-6, 8e-5, 1.8e-4])


@pytest.fixture(scope="module")
def cfg():
    return heli_sym.load_config()


@pytest.fixture(scope="module")
def continuous(cfg, cbackend):
    """The continuous-time run over 1 s, landing on every 10 ms (the sampled run's log times)."""
    return run(cfg, cbackend, t_final=1.0, sync_dt=0.01)


def _sampled(*args, **kw):
    from heli_sym.embedded.sampled import run_sampled

    try:
        return run_sampled(*args, **kw)
    except BuildError as exc:
        pytest.skip(f"no C compiler: {exc}")


@pytest.fixture(scope="module")
def sampled(cfg):
    return {rate: _sampled(cfg, rate, t_final=1.0) for rate in (40000, 80000)}


def _errors(res, ref):
    assert res.t.shape == ref.t.shape and np.allclose(res.t, ref.t, rtol=0, atol=1e-12)
    return np.max(np.abs(res.xp[:, :6] - ref.xp[:, :6]), axis=0)


def test_high_rate_agrees_with_the_continuous_run(sampled, continuous, cfg):
    res = sampled[40000]
    assert res.status == "ok" and res.backend == "embedded" and res.t_reached == pytest.approx(1.0)
    assert res.steps == 40000 and res.build["substeps"] == 1 and res.build["rate_hz"] == 40000.0
    err = _errors(res, continuous)
    assert np.all(err < TOL_40K), err
    # the end state against heli_sym.simulate (measured 2.7e-7 1.4e-5 3.2e-6 2.6e-7 1.4e-5 1.5e-6)
    ref = heli_sym.simulate(cfg, t_final=1.0)
    assert np.all(np.abs(res.x_final[:6] - ref.x_final[:6]) < TOL_40K)
    # the logged signals are the controller's: the same laws along (nearly) the same states
    for name, tol in (("e1", 1.3e-6), ("e2", 8e-5), ("tau1", 1.3e-8), ("y1", 7e-7)):
        j = AUX.index(name)
        assert np.max(np.abs(res.aux[:, j] - continuous.aux[:, j])) < tol, name
    assert np.array_equal(res.y, res.aux[:, [AUX.index("y1"), AUX.index("y2")]])


def test_the_error_falls_as_the_rate_grows(sampled, continuous):
    e40, e80 = _errors(sampled[40000], continuous), _errors(sampled[80000], continuous)
    assert np.all(e80 < 0.7 * e40), e80 / e40   # measured 0.50 to 0.51: first order in T


def test_weights_and_results_files(sampled, cfg, tmp_path):
    res = sampled[40000]
    spec = cfg.networks
    assert res.w_t.tolist() == [0.0, 1.0] and res.W1.shape == (2, spec.nodes[0])
    assert np.all(res.W1[0] == 0) and np.array_equal(res.W1[-1], res.x_final[spec.weights(0)])
    assert np.array_equal(res.xp[-1], res.x_final[:7])
    assert np.max(np.abs(res.W1[-1])) > 0   # network 1 adapted
    s = res.save(tmp_path / "run")
    assert s["status"] == "ok" and s["backend"] == "embedded" and s["steps"] == 40000
    back = heli_sym.Result.load(tmp_path / "run")
    assert np.array_equal(back.xp, res.xp) and np.array_equal(back.W1, res.W1)


def test_chunks_and_peeks_do_not_change_the_run(cfg):
    """The loop run in one call or in pieces with the controller peeked between: the same bits."""
    from heli_sym.embedded.sampled import SampledLoop

    try:
        loop = SampledLoop(cfg, 40000)
    except BuildError as exc:
        pytest.skip(f"no C compiler: {exc}")
    _, _, xp, aux = loop.advance(4000, 40)
    x_one, W_one = loop.x.copy(), loop.peek()[3]
    loop.reset()
    parts = []
    for n in (1, 999, 1000, 2000):
        parts.append(loop.advance(n, 40))
        loop.peek()
    assert loop.k == 4000 and np.array_equal(loop.x, x_one) and np.array_equal(loop.peek()[3], W_one)
    assert np.array_equal(np.concatenate([p[2] for p in parts]), xp)
    assert np.array_equal(np.concatenate([p[3] for p in parts]), aux)


def test_a_10x_finer_plant_substep_changes_nothing(cfg):
    """The plant's default substep (0.1 ms, one a sample at 10 kHz) against ten a sample, closed
    loop over 1 s: measured 3.7e-11 rad/s (dq3). With omega2 = 1e-5 (robust slope 0.1): the
    default omega2 chatters at 10 kHz (module docstring), where nothing is separable from it."""
    c = cfg.replace({"controller.omega2": 1e-5})
    a = _sampled(c, 10000, t_final=1.0)
    b = _sampled(c, 10000, t_final=1.0, substeps=10)
    assert a.build["substeps"] == 1 and b.build["substeps"] == 10 and a.status == b.status == "ok"
    scale = np.array([1.0, 1.0, 100.0, 1.0, 1.0, 100.0])
    assert np.max(np.abs(a.xp[:, :6] - b.xp[:, :6]) / scale) < 1e-10


def test_a_far_too_low_rate_diverges_as_a_result(cfg):
    res = _sampled(cfg, 500.0, t_final=1.0)
    assert res.status == "diverged" and "500 Hz" in res.reason
    assert 0 < res.t_reached < 0.1 and res.steps == round(res.t_reached * 500)
    assert res.summary["status"] == "diverged" and res.t.size >= 1


@pytest.mark.parametrize("rate", [0, 0.0, -10.0, math.nan, math.inf, "1000", True, None])
def test_a_bad_rate_is_a_config_error(cfg, rate):
    from heli_sym.embedded.sampled import run_sampled

    with pytest.raises(ConfigError, match="rate"):
        run_sampled(cfg, rate, t_final=0.1)


@pytest.mark.parametrize("kw", [{"substeps": 0}, {"substeps": 1.5}, {"t_final": -1.0}])
def test_bad_substeps_or_t_final_are_config_errors(cfg, kw):
    from heli_sym.embedded.sampled import run_sampled

    with pytest.raises(ConfigError):
        run_sampled(cfg, 1000.0, **kw)


def test_learned_controller_agrees_with_the_continuous_run(cfg):
    n1, n2 = cfg.networks.nodes
    rng = np.random.default_rng(3)
    kn = heli_sym.Knowledge(rng.normal(size=n1) * 1e-5, rng.normal(size=n2) * 1e-5, cfg, [(0.0, 1.0), (0.0, 1.0)])
    lc = cfg.replace({"controller.kind": "learned"})
    with pytest.raises(ConfigError, match="knowledge"):
        _sampled(lc, 40000, t_final=0.1)
    res = _sampled(lc, 40000, t_final=1.0, knowledge=kn)
    ref = run(lc, "c", t_final=1.0, sync_dt=0.01, knowledge=kn)
    assert res.status == "ok" and res.summary["knowledge"]["sha256"] == kn.sha256
    assert np.all(_errors(res, ref) < TOL_40K)   # measured as the adaptive's
    assert np.array_equal(res.W1[-1], kn.W1) and np.array_equal(res.W2[-1], kn.W2)


def test_loop_sources_compile_as_strict_c99(cfg, tmp_path):
    import subprocess

    from heli_sym.codegen.build import compiler_command
    from heli_sym.embedded.sampled import write_sampled

    try:
        cc = compiler_command()
    except BuildError as exc:
        pytest.skip(f"no C compiler: {exc}")
    names = {f.name for f in write_sampled(cfg, tmp_path, 10000.0)}
    assert {"heli_sampled.c", "heli_sampled.h", "heli_plant.c", "heli_plant.h", "heli_ctrl.h"} <= names
    for src in ("heli_sampled.c", "heli_plant.c"):
        proc = subprocess.run([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-c", src,
                               "-o", f"{src}.o"], cwd=tmp_path, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stderr
