"""Generated C: committed copy is current, self-contained, cached by content hash."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from heli_sym import codegen, config
from heli_sym.codegen.build import _sha256_file
from heli_sym.control.closed_loop import closed_loop

ROOT = Path(__file__).resolve().parents[1]


def test_committed_generated_code_is_what_the_generator_produces(tmp_path):
    codegen.generate(tmp_path, scenario=config.load_config())
    build = {"README.md", "heli_sim", "libheli.so", "run.csv"}  # README and what `make` leaves (gitignored)
    committed = sorted(p.name for p in (ROOT / "generated").iterdir()
                       if p.is_file() and p.name not in build and p.suffix != ".o")
    produced = sorted(p.name for p in tmp_path.iterdir() if p.is_file())
    assert committed == produced
    for name in produced:
        assert (ROOT / "generated" / name).read_bytes() == (tmp_path / name).read_bytes(), (
            f"generated/{name} is stale: run `heli-sym generate --out generated`")


def test_generated_code_has_no_casadi_runtime_and_uses_loops():
    src = (ROOT / "generated" / "closed_loop.c").read_text()
    assert "#include <casadi" not in src and "casadi/" not in src
    assert src.count("for (") > 100          # loops, not straight-line code
    assert len(src) < 2_000_000


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and cc")
def test_standalone_driver_builds_and_writes_csv(tmp_path, cbackend):
    for f in (ROOT / "generated").iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    subprocess.run(["make", "-s", "heli_sim"], cwd=tmp_path, check=True, capture_output=True, timeout=300)
    out = subprocess.run(["./heli_sim", "0.05", "run.csv"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "run.csv").read_text().splitlines()
    assert rows[0].startswith("t,q1,q2,q3") and len(rows) > 2
    vals = np.array([float(v) for v in rows[1].split(",")])
    assert vals[1] == pytest.approx(-0.15) and vals[6] == pytest.approx(-120.0)
    _portable_library_matches_native(tmp_path, cbackend)
    for bad in ("abc", "-1", "0", "nan", "1e999"):  # a usage line and status 64, no run
        out = subprocess.run(["./heli_sim", bad, "x.csv"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert out.returncode == 64 and "usage" in out.stderr and not (tmp_path / "x.csv").exists(), bad


def _portable_library_matches_native(tmp_path, native):
    """The library of the portable build (its kernels 2 doubles wide, no fused multiply-adds)
    against the one the Python side builds (as wide as this machine's vectors): single steps
    from states with nonzero weights, and a window where the reference moves (the contractions
    formed in the update's pass and by retries)."""
    from _helpers import advance
    from heli_sym import config
    from heli_sym.control.vectors import N_XP
    from heli_sym.sim.c_backend import CBackend
    from heli_sym.sim.backend import Log
    from heli_sym.sim.run import initial_full_state

    subprocess.run(["make", "-s", "libheli.so"], cwd=tmp_path, check=True, capture_output=True, timeout=300)
    portable = CBackend(path=tmp_path / "libheli.so")
    cfg = config.load_config()
    sim, inp, atol = cfg.simulation, cfg.packed, cfg.tolerances
    x0 = initial_full_state(cfg)
    x0[0], x0[1] = -0.2, 0.02
    x0[N_XP:] = 1e-3 * np.random.default_rng(2).uniform(-1, 1, x0.size - N_XP)
    for t, h in ((0.0, 1e-3), (7.0, 2e-3), (42.5, 5e-4)):
        (xa, ea, ya), (xb, eb, yb) = (be.step(t, h, x0, inp, atol, sim.rtol) for be in (native, portable))
        np.testing.assert_allclose(xb, xa, rtol=1e-11, atol=1e-16)
        np.testing.assert_allclose(yb, ya, rtol=1e-11)
        assert eb == pytest.approx(ea, rel=1e-6)
    res = []
    for be in (native, portable):
        x, stats = x0.copy(), np.zeros(6)
        st, _ = advance(be, cfg, 7.0, 7.1, x, 1e-3, Log(), stats)
        res.append((st, stats, x))
    (sa, sta, xa), (sb, stb, xb) = res
    assert sa == sb == 0 and sta[0] > 20 and sta[1] > 0 and np.array_equal(sta[:2], stb[:2])
    # the step sizes follow error estimates that differ by rounding: the states part by a small
    # fraction of the error control's scale atol + rtol |x| (measured 0.005 of it, in the yaw
    # rate; 1e-7 relative: a fixed relative bound of 1e-7 was too tight for atol_dq = 1e-6),
    # far below what a wrong contraction leaves
    scale = atol[:N_XP] + sim.rtol * np.abs(xa[:N_XP])
    assert np.all(np.abs(xb[:N_XP] - xa[:N_XP]) <= 0.05 * scale), np.abs(xb[:N_XP] - xa[:N_XP]) / scale
    np.testing.assert_allclose(xb[N_XP:], xa[N_XP:], rtol=0, atol=1e-6 * np.max(np.abs(xa[N_XP:])))


def _seed_cache(cache: Path) -> Path:
    """A cache holding the session's build of the default library (as if compiled there
    before): the tests below need a cached library, not another compile."""
    lib, _ = codegen.build_library()
    cache.mkdir(parents=True, exist_ok=True)
    for f in (lib, lib.with_suffix(".json")):
        shutil.copy2(f, cache / f.name)
    return cache / lib.name


def test_second_build_is_cached_and_corruption_is_rebuilt(tmp_path, monkeypatch):
    seeded = _seed_cache(tmp_path)
    monkeypatch.setenv("HELI_SYM_CACHE", str(tmp_path))
    lib, info = codegen.build_library()
    assert info["cached"] and lib == seeded
    lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 2])  # truncate
    lib3, info3 = codegen.build_library()
    assert not info3["cached"] and info3["compile_s"] > 0 and lib3.stat().st_size > 0
    assert codegen.build_library()[1]["cached"]   # the rebuilt one is cached in turn
    meta = json.loads(lib3.with_suffix(".json").read_text())
    assert meta["sha256"] == _sha256_file(lib3)


def test_missing_compiler_is_a_clear_error(tmp_path):
    env = dict(os.environ, PATH=str(tmp_path), CC="", HELI_SYM_CACHE=str(tmp_path / "c"))
    out = subprocess.run([sys.executable, "-m", "heli_sym.cli", "simulate", "--t-final", "0.01", "--out",
                          str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, env=env)
    assert out.returncode == 5
    assert "no C compiler" in out.stderr and "--backend numpy" in out.stderr
    assert "Traceback" not in out.stderr


def test_cached_library_is_used_without_a_compiler(tmp_path):
    """Compiled once and cached: a machine that has lost its compiler still runs from the cache."""
    cache = tmp_path / "c"
    _seed_cache(cache)
    run = ["simulate", "--t-final", "0.01", "--quiet"]
    env = dict(os.environ, HELI_SYM_CACHE=str(cache), PATH=str(tmp_path), CC="")
    out = subprocess.run([sys.executable, "-m", "heli_sym.cli", *run, "--out", str(tmp_path / "b")],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "b" / "summary.json").exists() and len(list(cache.glob("*.so"))) == 1


def test_failing_compiler_is_named_with_its_status(tmp_path):
    """A compiler that fails without a word: the message names it and its exit status."""
    fake = tmp_path / "fakecc"
    fake.write_text("#!/bin/sh\n[ \"$1\" = --version ] && echo fakecc 1.0 && exit 0\nexit 7\n")
    fake.chmod(0o755)
    env = dict(os.environ, CC=str(fake), HELI_SYM_CACHE=str(tmp_path / "c"))
    out = subprocess.run([sys.executable, "-m", "heli_sym.cli", "simulate", "--t-final", "0.01", "--out",
                          str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, env=env)
    assert out.returncode == 5 and "Traceback" not in out.stderr
    assert str(fake) in out.stderr and "exit status 7" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_concurrent_builds_share_one_cache(tmp_path):
    env = dict(os.environ, HELI_SYM_CACHE=str(tmp_path / "cache"))
    code = "from heli_sym.codegen import build_library; import json; print(json.dumps(build_library()[1]))"
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env, text=True) for _ in range(2)]
    infos = [json.loads(p.communicate(timeout=300)[0]) for p in procs]
    assert sorted(i["cached"] for i in infos) == [False, True]  # one compiled, the other waited and reused
    assert len(list((tmp_path / "cache").glob("*.so"))) == 1


def test_shared_reciprocals_keep_the_values_and_remove_divisions(rng):
    """The step's SX with shared denominators' reciprocals formed once (codegen's rewrite of the
    instructions) against the original functions at random inputs: the 7 x 7 inverse (98
    divisions by 7 norms) and the frozen-network Jacobian of the symbolic closed loop."""
    def divisions(f):
        return sum(f.instruction_id(k) == ca.OP_DIV for k in range(f.n_instructions()))

    K = rng.normal(size=(7, 7)) + 5 * np.eye(7)
    inv, inv_r = codegen.inverse_7(), codegen.shared_reciprocals(codegen.inverse_7())
    assert divisions(inv_r) == 7 < divisions(inv)
    np.testing.assert_allclose(np.array(inv_r(K)), np.linalg.inv(K), rtol=1e-12, atol=1e-14)
    jac = closed_loop(config.load_config().networks).staged("jac")
    jac_r = codegen.shared_reciprocals(jac)
    assert divisions(jac_r) < divisions(jac) / 2
    args = [rng.uniform(0.5, 1.5, jac.sparsity_in(i).shape) for i in range(jac.n_in())]
    for a, b in zip(jac(*args), jac_r(*args)):
        np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-12, atol=1e-12 * np.max(np.abs(np.array(a))))


def test_lane_kernel_exp_and_tanh_against_numpy(tmp_path):
    """codegen.lanes_kernel's own exp and tanh (an SX function of them, generated as a lane
    kernel, compiled here) against NumPy over their whole range: relative error a few ulp, for
    tanh near 0 too (where 1 - e^-2x would cancel), saturation, underflow, inf and NaN."""
    import ctypes

    x, c = ca.SX.sym("x"), ca.SX.sym("c")
    k = codegen.lanes_kernel(ca.Function("f", [x, c], [ca.vertcat(ca.tanh(x), ca.exp(x), c * x)]), 4, 4, "lanes_t")
    cg = ca.CodeGenerator("lanes.c", {"with_header": False})
    cg.add(k)
    cg.generate(str(tmp_path) + os.sep)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    subprocess.run([cc, "-O2", "-std=c99", "-fPIC", "-shared", "lanes.c", "-o", "lanes.so", "-lm"], cwd=tmp_path,
                   check=True, capture_output=True, timeout=120)
    lib = ctypes.CDLL(str(tmp_path / "lanes.so"))
    P = ctypes.POINTER(ctypes.c_double)
    xs = np.r_[np.geomspace(1e-300, 800, 2000), -np.geomspace(1e-300, 800, 2000), 0.0, -0.0]
    xs = np.r_[xs, np.inf, -np.inf, np.nan, 1.5, 709.5, 709.78, 709.8]
    xs = np.r_[xs, np.full(-len(xs) % 4, 0.5)]
    out = np.zeros((len(xs), 3))
    for i in range(0, len(xs), 4):
        lane = np.ascontiguousarray(xs[i:i + 4], dtype=float)
        res = np.zeros(12)
        arg = (P * 2)(lane.ctypes.data_as(P), np.array([2.0]).ctypes.data_as(P))
        ret = (P * 1)(res.ctypes.data_as(P))
        assert lib.lanes_t(arg, ret, None, None, 0) == 0
        out[i:i + 4] = res.reshape(4, 3)
    with np.errstate(over="ignore"):
        expect = np.c_[np.tanh(xs), np.exp(xs), 2 * xs]
    fin = np.isfinite(expect)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(expect))
    np.testing.assert_array_equal(np.signbit(out[:, 0]), np.signbit(expect[:, 0]))  # tanh(-0) = -0
    np.testing.assert_array_equal(out[~fin & ~np.isnan(expect)], expect[~fin & ~np.isnan(expect)])
    tiny = np.abs(expect) < 2.3e-308  # exp's flushed range below -708
    rel = np.abs(out[fin & ~tiny] - expect[fin & ~tiny]) / np.abs(expect[fin & ~tiny])
    assert np.max(rel) < 5e-16
    assert np.all(np.abs(out[tiny & fin]) <= 2.3e-308)
