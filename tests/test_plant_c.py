"""The plant in C (heli_sym.embedded.plant): generated from the symbolic model, checked against the
NumPy oracle's hand-written plant (heli_sym.sim.numpy_backend.forward) for both D variants, its
RK4 hold of order 4 and converged at the default substep of 0.1 ms, strict C99."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from heli_sym.config import load_config
from heli_sym.errors import BuildError
from heli_sym.model.plant import PARAMETERS
from heli_sym.sim.numpy_backend import forward

_D = ctypes.POINTER(ctypes.c_double)


def _p(a):
    return a.ctypes.data_as(_D)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def lib(cfg):
    from heli_sym.embedded.plant import load_plant

    try:
        return load_plant(cfg)
    except BuildError as exc:
        pytest.skip(f"no C compiler: {exc}")


def deriv(lib, p, fl, x, tau):
    out = np.zeros(6)
    lib.heli_plant_deriv(_p(p), fl, _p(np.ascontiguousarray(x, dtype=float)),
                         _p(np.ascontiguousarray(tau, dtype=float)), _p(out))
    return out


def hold(lib, p, fl, x0, tau, T, n):
    x = np.array(x0, dtype=float)
    lib.heli_plant_hold(_p(p), fl, _p(x), _p(np.asarray(tau, dtype=float)), T, n)
    return x


@pytest.mark.parametrize("printed", [0.0, 1.0], ids=["christoffel", "printed"])
def test_deriv_matches_the_numpy_oracle_at_random_states(lib, cfg, printed):
    rng = np.random.default_rng(7)
    p0 = np.array(cfg.packed["pp"])
    for _ in range(300):
        p = p0 * rng.uniform(0.8, 1.2, p0.size)   # any parameters, not only the defaults
        x = np.concatenate([rng.uniform(-1, 1, 3) * [0.5, 4.0, 400.0], rng.uniform(-1, 1, 3) * [0.5, 0.5, 200.0]])
        tau = rng.uniform(-1, 1, 2) * [5e-4, 5e-3]
        xd = deriv(lib, p, printed, x, tau)
        assert np.array_equal(xd[:3], x[3:])
        ref = np.array(forward(p, x[:3], x[3:], tau[0], tau[1], printed))
        # the oracle forms the same sums in another order: 4e-13 relative where terms cancel
        np.testing.assert_allclose(xd[3:], ref, rtol=1e-11, atol=1e-11)


def test_constants_are_the_configurations(lib, cfg):
    p0 = (ctypes.c_double * len(PARAMETERS)).in_dll(lib, "heli_plant_p0")
    assert list(p0) == [float(v) for v in cfg.packed["pp"]]
    assert ctypes.c_double.in_dll(lib, "heli_plant_d_printed").value == 0.0


def test_printed_configuration_sets_the_flag(tmp_path):
    from heli_sym.embedded.plant import write_plant

    cfg = load_config(overrides={"plant.d_variant": "printed"})
    text = (write_plant(cfg, tmp_path)[1]).read_text()
    assert cfg.plant.d_variant == "printed" and "heli_plant_d_printed = 1.0;" in text


def test_compiles_as_strict_c99_with_only_prefixed_symbols(cfg, tmp_path):
    from heli_sym.codegen.build import compiler_command
    from heli_sym.embedded.plant import write_plant

    try:
        cc = compiler_command()
    except BuildError as exc:
        pytest.skip(f"no C compiler: {exc}")
    files = write_plant(cfg, tmp_path)
    assert [f.name for f in files] == ["heli_plant.h", "heli_plant.c"]
    obj = tmp_path / "heli_plant.o"
    proc = subprocess.run([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-c",
                           str(files[1]), "-o", str(obj)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    nm = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True, text=True, check=False)
    if nm.returncode == 0:
        names = {line.split()[-1] for line in nm.stdout.splitlines() if line.strip()}
        assert names == {"heli_plant_p0", "heli_plant_d_printed", "heli_plant_deriv", "heli_plant_hold"}, names


def _x0(cfg):
    return np.array(cfg.initial_state[:6])


TAU = np.array([-4.6e-5, 2e-3])   # about the hover collective; tail collective turning


def test_rk4_hold_is_of_order_4(lib, cfg):
    p = np.array(cfg.packed["pp"])
    T = 0.02
    ref = hold(lib, p, 0.0, _x0(cfg), TAU, T, 4000)
    err = [np.max(np.abs(hold(lib, p, 0.0, _x0(cfg), TAU, T, n) - ref)) for n in (25, 50, 100)]
    ratios = [err[0] / err[1], err[1] / err[2]]
    assert all(13.0 < r < 19.0 for r in ratios), (err, ratios)   # measured 16.1, 16.0


def test_default_substep_agrees_with_a_10x_finer_one(lib, cfg):
    """Over 0.2 s (2000 periods of 0.1 ms, the rotor ripple's 1030 rad/s resolved by h omega =
    0.1) one RK4 step a period and ten agree to 1e-10 of the states' scale (measured 1e-11)."""
    from heli_sym.embedded.sampled import MAX_SUBSTEP, default_substeps

    p = np.array(cfg.packed["pp"])
    T = 1e-4
    n = default_substeps(1.0 / T)
    assert n == 1 and T / n <= MAX_SUBSTEP
    assert default_substeps(1000.0) == 10 and default_substeps(3000.0) == 4 and default_substeps(1e6) == 1
    a, b = _x0(cfg), _x0(cfg)
    for _ in range(2000):
        a = hold(lib, p, 0.0, a, TAU, T, n)
        b = hold(lib, p, 0.0, b, TAU, T, 10 * n)
    scale = np.array([1.0, 1.0, 100.0, 1.0, 1.0, 100.0])
    assert np.max(np.abs(a - b) / scale) < 1e-10, np.abs(a - b)
