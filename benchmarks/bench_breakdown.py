"""Where a step attempt's time goes, timed in situ (the table in docs/integration.md).

    python benchmarks/bench_breakdown.py [--window 5 7] [--repeats 5]

Generates the current sources into a temporary directory, wraps the driver's calls (the
generated step, the passes over W1 and W2, the error bounds, ...) in time-stamp-counter reads,
builds that library with the Python side's flags and integrates the default scenario's window
``--repeats`` times. Prints, for the fastest repeat, each part's microseconds per step attempt:
its share of the counter ticks of the whole `heli_advance` call times the attempt's wall time
(no clock frequency assumed). The timers cost some 0.5 us an attempt, spread over the parts.
x86-64 only (rdtsc).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import codegen, config  # noqa: E402
from heli_sym.codegen.build import compiler_command  # noqa: E402
from heli_sym.sim import c_backend  # noqa: E402
from heli_sym.sim import backend as sim_backend  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402

# (label, the driver's statement, its timed form with T(id, ...)); id 0 is heli_advance's loop
TIMED = [
    ("generated step (heli_step)", "  rc = heli_step(w->arg, w->res, w->iw, w->w, 0);",
     "  T({id}, rc = heli_step(w->arg, w->res, w->iw, w->w, 0));"),
    ("stages' factors (stage_factors)", "  stage_factors(w, 0, &w->w1);\n  stage_factors(w, 1, &w->w2);",
     "  T({id}, stage_factors(w, 0, &w->w1); stage_factors(w, 1, &w->w2));"),
    ("error Gram (gram_from_phi)", "    gram_from_phi(0, p1, w->w1.g);\n    gram_from_phi(1, p2, w->w2.g);",
     "    T({id}, gram_from_phi(0, p1, w->w1.g); gram_from_phi(1, p2, w->w2.g));"),
    ("error bounds W1 (eps_max)", "  *err = weight_error(w, &w->w1, w->wp[0], atmin[0], wmax[0], *err);",
     "  T({id}, *err = weight_error(w, &w->w1, w->wp[0], atmin[0], wmax[0], *err));"),
    ("error bounds W2 (eps_max)", "  *err = weight_error(w, &w->w2, w->wp[1], atmin[1], wmax[1], *err);",
     "  T({id}, *err = weight_error(w, &w->w2, w->wp[1], atmin[1], wmax[1], *err));"),
    ("retries' contraction (prepare)", "  int rc = prepare(w, p, t, h);",
     "  int rc; T({id}, rc = prepare(w, p, t, h));"),
    ("stage factors (heli_stagefac)", "  ok = stage_refs(w, p, t_new, h_next) == 0;",
     "  T({id}, ok = stage_refs(w, p, t_new, h_next) == 0);"),
    ("stage 0, network 1 (heli_fac1)", "  call_fac(w, p, 0, xp, 0.0, A1, B1);",
     "  T({id}, call_fac(w, p, 0, xp, 0.0, A1, B1));"),
    ("pass over W1", "  ws[0] = weight_apply(w, 0, &w->w1, A1, B1, &wmax[0]);",
     "  T({id}, ws[0] = weight_apply(w, 0, &w->w1, A1, B1, &wmax[0]));"),
    ("stage 0, network 2 (heli_fac2)", "  call_fac(w, p, 1, xp, ws[0], A2, B2);",
     "  T({id}, call_fac(w, p, 1, xp, ws[0], A2, B2));"),
    ("pass over W2", "  ws[1] = weight_apply(w, 1, &w->w2, A2, B2, &wmax[1]);",
     "  T({id}, ws[1] = weight_apply(w, 1, &w->w2, A2, B2, &wmax[1]));"),
]
LOOP = ("  while (t < t_end) {", "  heli_tsc[0] -= __rdtsc();\n  while (t < t_end) {")
LOOP_END = ("  stats->t = t;\n  *h_io = h;", "  heli_tsc[0] += __rdtsc();\n  stats->t = t;\n  *h_io = h;")


def instrument(driver: str) -> str:
    """The driver with the timers; SystemExit if a timed statement is no longer there."""
    head = ("#include <x86intrin.h>\nunsigned long long heli_tsc[64];\n"
            "#define T(id, stmt) do { unsigned long long t_ = __rdtsc(); stmt; heli_tsc[id] += __rdtsc() - t_; } "
            "while (0)\n")
    for k, (label, old, new) in enumerate(TIMED, start=1):
        if driver.count(old) != 1:
            raise SystemExit(f"bench_breakdown: the driver no longer has the statement timed as '{label}'")
        driver = driver.replace(old, new.format(id=k))
    for old, new in (LOOP, LOOP_END):
        if driver.count(old) != 1:
            raise SystemExit("bench_breakdown: heli_advance's loop is no longer where it was")
        driver = driver.replace(old, new)
    return head + driver


def build(tmp: Path, spec) -> Path:
    codegen.generate(tmp, spec)
    (tmp / "driver.c").write_text(instrument((tmp / "driver.c").read_text()))
    lib = tmp / "libheli_timed.so"
    subprocess.run([*compiler_command(), *codegen.CFLAGS, "-o", str(lib), "closed_loop.c", "driver.c", "-lm"],
                   cwd=tmp, check=True, timeout=600)
    return lib


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", nargs=2, type=float, default=(5.0, 7.0), metavar=("T0", "T1"),
                    help="simulated interval (s) of the default scenario")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    if platform.machine().lower() not in ("x86_64", "amd64"):
        print("bench_breakdown: needs x86-64 (the time-stamp counter)", file=sys.stderr)
        return 2
    cfg = config.load_config("default")
    spec = cfg.networks
    x0 = sim_run.run(cfg, backend=c_backend.CBackend(spec), t_final=a.window[0]).x_final.copy()
    inp, sim, atol = cfg.packed, cfg.simulation, cfg.tolerances
    with tempfile.TemporaryDirectory() as d:
        be = c_backend.CBackend(spec, path=build(Path(d), spec))  # loaded (and checked) before d goes
    tsc = (ctypes.c_ulonglong * 64).in_dll(be.lib, "heli_tsc")
    best = None
    for _ in range(a.repeats):
        for i in range(64):
            tsc[i] = 0
        x, stats = x0.copy(), np.zeros(6)
        t0 = time.perf_counter()
        be.advance(a.window[0], a.window[1], x, 1e-3, inp, atol, sim.rtol, sim.h_max, sim.h0, [],
                   [1e9, 1e9, 1e9], 10**7, 1.0, sim_backend.Log(), stats)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, [tsc[i] for i in range(len(TIMED) + 1)], stats[0] + stats[1])
    wall, ticks, n = best
    per = 1e6 * wall / n
    print(f"{n:.0f} attempts, {per:.2f} us an attempt with the timers (fastest of {a.repeats})")
    for k, (label, _, _) in enumerate(TIMED, start=1):
        print(f"  {label:34s} {per * ticks[k] / ticks[0]:6.2f} us")
    rest = ticks[0] - sum(ticks[1:])
    print(f"  {'the rest (control, logging, timers)':34s} {per * rest / ticks[0]:6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
