"""The exported controller (heli-sym export controller): C99 that compiles warning-free with no
heap, and whose samples are the continuous controller's law (the symbolic closed loop, evaluated
by CasADi) with the weights updated by the exact solution of the weight law over a period."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from heli_sym import config
from heli_sym.control.closed_loop import closed_loop
from heli_sym.control.vectors import AUX, CTRL
from heli_sym.embedded.controller import split, write_controller
from heli_sym.errors import ConfigError

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="needs a C compiler")
RATE = 5000.0


def _lib(d):
    srcs = [str(d / n) for n in ("heli_ctrl.c", "heli_ctrl_fn.c")]
    subprocess.run([CC, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared", "-o",
                    str(d / "libctrl.so"), *srcs, "-lm"], check=True, capture_output=True, timeout=300)
    lib = ctypes.CDLL(str(d / "libctrl.so"))
    P = ctypes.POINTER(ctypes.c_double)
    lib.heli_ctrl_state_size.restype = ctypes.c_ulong
    lib.heli_ctrl_init.argtypes = [ctypes.c_void_p, P]
    lib.heli_ctrl_step.argtypes = [ctypes.c_void_p, P, P, P]
    lib.heli_ctrl_aux.argtypes = [ctypes.c_void_p, P]
    lib.heli_ctrl_weights.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.heli_ctrl_weights.restype = P
    lib.heli_ctrl_filter_state.argtypes = [ctypes.c_void_p]
    lib.heli_ctrl_filter_state.restype = ctypes.c_double
    return lib


def _p(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _regressor(z, lat, centres):
    import itertools
    axes = [lat[j, 0] + np.arange(c) * lat[j, 1] for j, c in enumerate(centres)]
    return np.exp(-np.sum(((z - np.array(list(itertools.product(*axes)))) / lat[:, 2]) ** 2, axis=1))


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    cfg = config.load_config("default", {"controller.Gamma1": 300.0, "controller.Gamma2": 300.0,
                                         "controller.sigma1": 0.5, "controller.sigma2": 0.5})
    d = tmp_path_factory.mktemp("ctrl")
    write_controller(cfg, d, RATE)
    return cfg, d, _lib(d)


def test_exported_sources_compile_strictly_and_use_no_heap(adaptive):
    cfg, d, _ = adaptive
    for flags in (["-O0"], ["-O3", "-march=native"]):
        for src in ("heli_ctrl.c", "heli_ctrl_fn.c"):
            subprocess.run([CC, *flags, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(d / src),
                            "-o", str(d / (src + ".o"))], check=True, capture_output=True, timeout=300)
    syms = subprocess.run(["nm", str(d / "heli_ctrl.c.o"), str(d / "heli_ctrl_fn.c.o")], capture_output=True,
                          text=True).stdout
    defined = {line.split()[-1] for line in syms.splitlines() if len(line.split()) == 3}
    undefined = {line.split()[-1] for line in syms.splitlines() if " U " in line} - defined
    assert not undefined & {"malloc", "calloc", "realloc", "free"}, undefined
    # libm only (gcc merges sin and cos of one argument into libm's sincos where the target's libm has it)
    assert undefined <= {"cos", "sin", "sincos", "exp", "expm1", "tanh", "sqrt", "fabs", "memset", "memcpy", "pow", "fmax",
                         "fmin"}
    # no static mutable data: nothing in .data or .bss (nm: d/D, b/B)
    assert not [line for line in syms.splitlines() if line.split()[-2:-1] and line.split()[-2] in "dDbB"], syms
    if shutil.which("make"):
        subprocess.run(["make", "-s", "-C", str(d), "heli_ctrl_main"], check=True, capture_output=True, timeout=300)
        out = subprocess.run([str(d / "heli_ctrl_main"), "2000"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "heli_ctrl_step: median" in out.stdout, out.stderr


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_strict_c99_with_gcc_and_clang(compiler, adaptive):
    """-std=c99 -Wall -Wextra -Werror -pedantic with both compilers the interface promises."""
    exe = shutil.which(compiler)
    if exe is None:
        pytest.skip(f"{compiler} is not installed on this machine")
    _, d, _ = adaptive
    for src in ("heli_ctrl.c", "heli_ctrl_fn.c", "heli_ctrl_main.c"):
        subprocess.run([exe, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(d / src), "-o",
                        str(d / f"{src}.{compiler}.o")], check=True, capture_output=True, timeout=300)


def test_export_without_a_compiler_writes_the_sources_and_says_so(tmp_path):
    import os
    import sys

    env = dict(os.environ, PATH=str(tmp_path), CC="")
    out = subprocess.run([sys.executable, "-m", "heli_sym.cli", "export", "controller", "--rate", "10000", "--out",
                          str(tmp_path / "c")], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "no C compiler found: the sources are written, not built" in out.stdout
    assert (tmp_path / "c" / "heli_ctrl.c").exists() and not (tmp_path / "c" / "heli_ctrl_main").exists()


def test_samples_follow_the_continuous_law_and_the_exact_weight_update(adaptive, rng):
    """Drive the controller with measurements along a perturbed hover; at every sample tau and
    the logged signals are the symbolic law at (t, q, dq, xf, y) with y = W^T S from the explicit
    regressor, and the weights move by W <- d W + s v (1 - d) / sigma S."""
    cfg, d, lib = adaptive
    inp, spec = cfg.packed, cfg.networks
    cl = closed_loop(spec)
    st = ctypes.create_string_buffer(int(lib.heli_ctrl_state_size()))
    T = 1.0 / RATE
    pc = dict(zip(CTRL, inp["pc"]))
    decay = [np.exp(-pc[f"Gamma{n}"] * pc[f"sigma{n}"] * T) for n in (1, 2)]
    # near the reference at hover, where both networks are on (v1, v2 > 0)
    meas = np.array([-0.2 + 2e-5, 1e-3, 0.3, 1e-5, 1e-3, -124.7])
    lib.heli_ctrl_init(st, _p(meas))
    W_prev, S_prev, gv_prev = None, None, None
    P = (inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
    for k in range(40):
        t = k * T
        meas = meas + rng.normal(size=6) * [1e-6, 1e-5, 0.0, 1e-6, 1e-5, 0.01]
        meas[2] = 0.3 - 124.7 * t
        xf = lib.heli_ctrl_filter_state(st)
        W = [np.ctypeslib.as_array(lib.heli_ctrl_weights(st, n), shape=(spec.nodes[n],)).copy() for n in (0, 1)]
        tau, aux = np.zeros(2), np.zeros(len(AUX))
        assert lib.heli_ctrl_step(st, _p(meas), None, _p(tau)) == 0
        lib.heli_ctrl_aux(st, _p(aux))
        W_used = [np.ctypeslib.as_array(lib.heli_ctrl_weights(st, n), shape=(spec.nodes[n],)).copy() for n in (0, 1)]
        if W_prev is not None:  # the last sample's update, applied in this sample's pass
            for n in (0, 1):
                expect = decay[n] * W_prev[n] + gv_prev[n] * S_prev[n]
                np.testing.assert_allclose(W_used[n], expect, rtol=1e-12, atol=1e-22)
        else:
            assert all(np.all(w == 0) for w in W_used) and all(np.all(w == 0) for w in W)
        xp = np.r_[meas, xf]
        z1 = np.asarray(cl.z1_fn(t, xp, inp["pc"])).ravel()
        S1 = _regressor(z1, inp["lat1"], spec[0].centres)
        y1 = W_used[0] @ S1
        z2 = np.asarray(cl.z2_fn(t, xp, y1, inp["pc"], inp["lat1"], inp["pm"])).ravel()
        S2 = _regressor(z2, inp["lat2"], spec[1].centres)
        y2 = W_used[1] @ S2
        want = np.asarray(cl.aux_fn(t, xp, y1, y2, *P)).ravel()
        np.testing.assert_allclose(aux, want, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(tau, want[[AUX.index("tau1"), AUX.index("tau2")]], rtol=1e-10, atol=1e-14)
        s_, v_ = want[[AUX.index("s1"), AUX.index("s2")]], want[[AUX.index("v1"), AUX.index("v2")]]
        gv_prev = [s_[n] * v_[n] * (1 - decay[n]) / pc[f"sigma{n + 1}"] for n in (0, 1)]
        W_prev, S_prev = W_used, (S1, S2)
        step = -np.expm1(-T / pc["tau_f"]) * (meas[5] - xf)   # the exact filter update over a period
        assert lib.heli_ctrl_filter_state(st) - xf == pytest.approx(step, rel=0, abs=1e-12)  # xf ~ 125: ulps
    assert np.max(np.abs(W_used[0])) > 0 and np.max(np.abs(W_used[1])) > 0  # the weights moved
    assert aux[AUX.index("v1")] > 0.5 and aux[AUX.index("v2")] > 0.5


def test_learned_controller_uses_the_stored_weights(tmp_path, rng):
    from heli_sym.knowledge import Knowledge

    cfg = config.load_config("default", {"controller.kind": "learned"})
    spec = cfg.networks
    # small enough that tau1 stays inside network 2's range (v2 > 0)
    kn = Knowledge(rng.normal(size=spec.nodes[0]) * 1e-7, rng.normal(size=spec.nodes[1]) * 1e-7, cfg,
                   [(10.0, 78.0), (42.0, 78.0)])
    write_controller(cfg, tmp_path, RATE, knowledge=kn)
    assert "HELI_CTRL_ADAPTIVE 0" in (tmp_path / "heli_ctrl.h").read_text()
    lib = _lib(tmp_path)
    st = ctypes.create_string_buffer(int(lib.heli_ctrl_state_size()))
    assert lib.heli_ctrl_state_size() < 8 * sum(spec.nodes) / 10  # no weights in the state
    meas = np.array([-0.2 + 2e-5, 1e-3, 0.3, 1e-5, 1e-3, -124.7])   # both networks on
    lib.heli_ctrl_init(st, _p(meas))
    tau, aux = np.zeros(2), np.zeros(len(AUX))
    lib.heli_ctrl_step(st, _p(meas), None, _p(tau))
    lib.heli_ctrl_aux(st, _p(aux))
    assert aux[AUX.index("v1")] > 0.5 and aux[AUX.index("v2")] > 0.5
    cl, inp = closed_loop(spec), cfg.packed
    xp = np.r_[meas, meas[5]]
    S1 = _regressor(np.asarray(cl.z1_fn(0.0, xp, inp["pc"])).ravel(), inp["lat1"], spec[0].centres)
    y1 = kn.W1 @ S1
    S2 = _regressor(np.asarray(cl.z2_fn(0.0, xp, y1, inp["pc"], inp["lat1"], inp["pm"])).ravel(), inp["lat2"],
                    spec[1].centres)
    want = np.asarray(cl.aux_fn(0.0, xp, y1, kn.W2 @ S2, inp["pp"], inp["pc"], inp["lat1"], inp["lat2"],
                                inp["pm"])).ravel()
    np.testing.assert_allclose(aux, want, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(tau, want[[AUX.index("tau1"), AUX.index("tau2")]], rtol=1e-10, atol=1e-14)
    for n, W in ((0, kn.W1), (1, kn.W2)):
        np.testing.assert_array_equal(np.ctypeslib.as_array(lib.heli_ctrl_weights(st, n), shape=W.shape), W)


def test_factor_split_and_other_networks(tmp_path):
    cfg = config.load_config("default", {"network.inputs1": ["q1", "dq1", "q1d"], "network.centres1": [2, 5, 3],
                                         "network.ranges1": [[-1, 1], [-0.4, 0.4], [-0.9, 0.3]]})
    assert split(cfg.networks[0]) in (1, 2)
    write_controller(cfg, tmp_path, RATE)
    lib = _lib(tmp_path)
    st = ctypes.create_string_buffer(int(lib.heli_ctrl_state_size()))
    meas = np.array([-0.15, -0.02, 0.3, 0.01, 0.02, -124.0])
    lib.heli_ctrl_init(st, _p(meas))
    tau = np.zeros(2)
    assert lib.heli_ctrl_step(st, _p(meas), None, _p(tau)) == 0 and np.all(np.isfinite(tau))
    bad = meas.copy()
    bad[1] = np.nan
    assert lib.heli_ctrl_step(st, _p(bad), None, _p(tau)) == 1


@pytest.mark.parametrize("rate,msg", [(0.0, "must be a positive number"), (-5.0, "must be a positive number"),
                                      (100.0, "far below the estimated minimum")])
def test_bad_rates_are_refused_naming_the_minimum(rate, msg, tmp_path):
    with pytest.raises(ConfigError, match=msg) as exc:
        write_controller(config.load_config(), tmp_path, rate)
    if rate > 0:
        assert " Hz for this configuration" in str(exc.value)
