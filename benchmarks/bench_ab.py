"""A/B comparison of built closed-loop libraries, in one process (how each optimisation of the
generated step was measured, docs/integration.md).

    python benchmarks/bench_ab.py [--window 5 7] [--repeats 9] LIB_A.so LIB_B.so [...]

Each LIB is a library of the cache (``~/.cache/heli-sym/libheli-<hash>.so``, written by every
build; the newest is the current source) or a path. All must have the current driver interface
(the reentrant driver.h) and the default configuration's networks: each is loaded as a
``CBackend`` of its own (its own workspace), so one process holds them all. The state at the
window's start comes from a run of the current build; each library then
integrates the window ``--repeats`` times, interleaved with the others so that a noisy machine
affects all alike. Prints per library the median and minimum time per step attempt (us) and the
attempts (they differ slightly between builds whose rounding differs).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import config  # noqa: E402
from heli_sym.codegen import cache_dir  # noqa: E402
from heli_sym.errors import DataError  # noqa: E402
from heli_sym.sim import c_backend  # noqa: E402
from heli_sym.sim import backend as sim_backend  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("libs", nargs="+", help="library file names in the cache, or paths")
    ap.add_argument("--window", nargs=2, type=float, default=(5.0, 7.0), metavar=("T0", "T1"),
                    help="simulated interval (s) of the default scenario")
    ap.add_argument("--repeats", type=int, default=9)
    a = ap.parse_args()
    paths = [Path(n) if Path(n).exists() else cache_dir() / n for n in a.libs]
    for name, path in zip(a.libs, paths):
        if not path.exists():
            print(f"bench_ab: no library {name} (neither a path nor in {cache_dir()})", file=sys.stderr)
            return 2
    cfg = config.load_config("default")
    spec = cfg.networks
    x0 = sim_run.run(cfg, backend=c_backend.CBackend(spec), t_final=a.window[0]).x_final.copy()
    inp, sim, atol = cfg.packed, cfg.simulation, cfg.tolerances
    libs = {}
    for name, path in zip(a.libs, paths):
        try:
            libs[path.name] = c_backend.CBackend(spec, path=path)  # each with its own heli_work
        except (DataError, AttributeError, OSError) as exc:
            # DataError: other networks; AttributeError: a symbol of the current driver.h missing
            print(f"bench_ab: {name}: not a library of the current interface and networks ({exc})", file=sys.stderr)
            return 2
    times = {k: [] for k in libs}
    attempts = {}
    for _ in range(a.repeats):
        for name, be in libs.items():
            x, stats, log = x0.copy(), np.zeros(6), sim_backend.Log()
            t0 = time.perf_counter()
            be.advance(a.window[0], a.window[1], x, 1e-3, inp, atol, sim.rtol, sim.h_max, sim.h0, [],
                       [1e9, 1e9, 1e9], 10**7, 1.0, log, stats)
            times[name].append(time.perf_counter() - t0)
            attempts[name] = stats[0] + stats[1]
    for name in libs:
        n = attempts[name]
        print(f"{name}: median {1e6 * statistics.median(times[name]) / n:.2f} us per attempt, "
              f"min {1e6 * min(times[name]) / n:.2f}, {n:.0f} attempts")
    return 0


if __name__ == "__main__":
    sys.exit(main())
