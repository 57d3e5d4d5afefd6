"""Speed of network specifications: the default's library before and after the networks became a
specification (side by side in one process), and other specifications against the default.

    python benchmarks/bench_spec.py [--repeats 5] [--t-final 78] [--old COMMIT] [--quick]

1. ``old/new``: the default 78 s scenario by the library generated at ``--old`` (default 971945a,
   the last commit with hard-wired networks; its committed generated/ sources, compiled here with
   heli-sym's flags, driven through its positional ``heli_advance``) and by the current one,
   interleaved ``--repeats`` times; median integration times and their ratio (target <= 1.10).
2. ``sincos`` (network 2 with cos and sin of the rotor phase, 59,049 nodes) against the default,
   interleaved likewise (target <= 3x).
3. a lattice of 5 centres on network 1's 7 inputs (78,125 weights): its time.

Needs git (for the old sources) and a C compiler. Every run integrates the whole scenario in one
``advance`` call from the same initial state (breakpoints, tolerances and step control as
``heli-sym simulate``), so only the integration is timed, not logging or file output.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import config  # noqa: E402
from heli_sym.codegen.build import CFLAGS, compiler_command  # noqa: E402
from heli_sym.control.vectors import CTRL, N_XP  # noqa: E402
from heli_sym.sim import backend as sim_backend  # noqa: E402
from heli_sym.sim.c_backend import CBackend  # noqa: E402
from heli_sym.sim.run import initial_full_state  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_D = ctypes.POINTER(ctypes.c_double)


class OldLibrary:
    """The library of the hard-wired networks (one positional heli_advance, static state)."""

    def __init__(self, commit: str, tmp: Path):
        src = tmp / "old"
        src.mkdir()
        for name in ("closed_loop.c", "closed_loop.h", "driver.c", "driver.h"):
            text = subprocess.run(["git", "show", f"{commit}:generated/{name}"], cwd=ROOT, capture_output=True,
                                  check=True).stdout
            (src / name).write_bytes(text)
        lib = src / "libold.so"
        subprocess.run([*compiler_command(), *CFLAGS, "-o", str(lib), str(src / "closed_loop.c"),
                        str(src / "driver.c"), "-lm"], check=True, capture_output=True, timeout=600)
        self.lib = ctypes.CDLL(str(lib))
        self.lib.heli_advance.restype = ctypes.c_int
        self.lib.heli_advance.argtypes = [ctypes.c_double, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D, _D,
                                          ctypes.c_double, ctypes.c_double, ctypes.c_double, _D, ctypes.c_int,
                                          _D, ctypes.c_longlong, ctypes.c_double, _D, ctypes.c_int,
                                          ctypes.POINTER(ctypes.c_int), _D, _D, _D, _D]

    def advance(self, t0, t1, x, h, inp, atol, rtol, h_max, h_restart, breaks, bounds, max_steps, log_dt, log,
                stats):
        # its controller vector had the q3 blend flag before d_printed (1: the phase, as now)
        pc = np.insert(np.asarray(inp["pc"], dtype=float), CTRL.index("d_printed"), 1.0)
        arrs = [np.ascontiguousarray(a, dtype=float) for a in
                (inp["pp"], pc, inp["lat1"].T.ravel(), inp["lat2"].T.ravel(), inp["pm"])]
        cap = 4
        lt, lx, ly = np.zeros(cap), np.zeros((cap, N_XP)), np.zeros((cap, 2))
        n, last, hh = ctypes.c_int(0), np.array([log.last]), np.array([h])
        br = np.ascontiguousarray(breaks, dtype=float)
        p = lambda a: a.ctypes.data_as(_D)  # noqa: E731
        status = self.lib.heli_advance(t0, t1, p(x), p(hh), *map(p, arrs), p(np.ascontiguousarray(atol)), rtol,
                                       h_max, h_restart, p(br), len(breaks), p(np.asarray(bounds, dtype=float)),
                                       int(max_steps), log_dt, p(last), cap, ctypes.byref(n), p(lt), p(lx), p(ly),
                                       p(stats))
        return status, float(hh[0])


def integrate(be, cfg, t_final: float) -> tuple[float, float, np.ndarray]:
    """(seconds, attempts, final state) of one advance over [0, t_final]."""
    sim = cfg.simulation
    x, stats, log = initial_full_state(cfg), np.zeros(6), sim_backend.Log()
    bounds = [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]
    t0 = time.perf_counter()
    status, _ = be.advance(0.0, t_final, x, sim.h0, cfg.packed, cfg.tolerances, sim.rtol, sim.h_max, sim.h0,
                           cfg.breakpoints(t_final), bounds, 10**9, 1e9, log, stats)
    dt = time.perf_counter() - t0
    if status != 0:
        raise RuntimeError(f"run failed with status {status} at t = {stats[4]}")
    return dt, stats[0] + stats[1], x


def interleave(runs: dict, repeats: int, t_final: float) -> dict:
    """Median seconds, attempts and final state per entry (name -> (backend, cfg))."""
    times = {k: [] for k in runs}
    out = {}
    for _ in range(repeats):
        for name, (be, cfg) in runs.items():
            dt, att, x = integrate(be, cfg, t_final)
            times[name].append(dt)
            out[name] = (att, x)
    return {k: (statistics.median(v), min(v), *out[k]) for k, v in times.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=78.0)
    ap.add_argument("--old", default="971945a", help="commit of the hard-wired library (default %(default)s)")
    ap.add_argument("--quick", action="store_true", help="3 repeats of 10 s")
    a = ap.parse_args()
    if a.quick:
        a.repeats, a.t_final = 3, 10.0
    if shutil.which("git") is None:
        print("bench_spec: needs git for the old sources", file=sys.stderr)
        return 2
    default = config.load_config("default")
    sincos = config.load_config("sincos")
    big = default.replace({"network.centres1": 5})
    with tempfile.TemporaryDirectory(prefix="bench-spec-") as tmp:
        t = time.perf_counter()
        old = OldLibrary(a.old, Path(tmp))
        new = CBackend(default.networks)
        print(f"built old and new default libraries in {time.perf_counter() - t:.1f} s")
        res = interleave({"old": (old, default), "new": (new, default)}, a.repeats, a.t_final)
        (mo, lo, ao, xo), (mn, ln, an, xn) = res["old"], res["new"]
        print(f"\n1. default {a.t_final:g} s run, old ({a.old}) and new library, {a.repeats} interleaved runs each")
        print(f"   old: median {mo:.3f} s (min {lo:.3f}), {ao:.0f} attempts")
        print(f"   new: median {mn:.3f} s (min {ln:.3f}), {an:.0f} attempts")
        print(f"   new/old: {mn / mo:.3f} (medians), {ln / lo:.3f} (minima); target <= 1.10")
        print(f"   final states: largest difference {np.max(np.abs(xn - xo)):.3g} (same arithmetic: 0)")
        t = time.perf_counter()
        sc = CBackend(sincos.networks)
        print(f"\n2. sincos ({sincos.networks[1].describe()} in network 2): built in {time.perf_counter() - t:.1f} s")
        res = interleave({"default": (new, default), "sincos": (sc, sincos)}, a.repeats, a.t_final)
        (md, _, ad, _), (ms, _, as_, _) = res["default"], res["sincos"]
        print(f"   default: median {md:.3f} s, {ad:.0f} attempts; sincos: median {ms:.3f} s, {as_:.0f} attempts")
        print(f"   sincos/default: {ms / md:.2f} (target <= 3); per attempt {ms / as_ / (md / ad):.2f}")
        t = time.perf_counter()
        bb = CBackend(big.networks)
        print(f"\n3. 5 centres on network 1 ({big.networks[0].describe()}): built in {time.perf_counter() - t:.1f} s")
        res = interleave({"default": (new, default), "5 centres": (bb, big)}, max(1, a.repeats // 2), a.t_final)
        (md, _, ad, _), (mb, _, ab, _) = res["default"], res["5 centres"]
        print(f"   default: median {md:.3f} s; 5 centres: median {mb:.3f} s, {ab:.0f} attempts "
              f"({mb / md:.2f}x the default)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
