"""Closed-loop benchmark (issue 3): generated C against the NumPy peer, in one process.

    python benchmarks/bench_closed_loop.py [--t-final 78] [--peer-window 1.0] [--repeats 3]

Prints: one-time generate+compile, cached start, 78 s integration wall time, C/NumPy speed
ratio per simulated second at equal accuracy (same scheme, same tolerances, same window),
the ratio against a hand-written fixed-step RK4 NumPy script, peak resident memory of a
`heli-sym simulate` run, and the accuracy against a 10x finer tolerance. Machines are shared
and noisy: ratios are measured in the same run, times are medians of repeats.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import config  # noqa: E402
from heli_sym.control.vectors import AUX  # noqa: E402
from heli_sym.sim import c_backend  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402


def fresh_build() -> dict:
    """Generate + compile into an empty cache (subprocess, so nothing is warm)."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, HELI_SYM_CACHE=d)
        code = ("import time, json; t = time.perf_counter(); from heli_sym.codegen import build_library; "
                "lib, info = build_library(); info['total_s'] = time.perf_counter() - t; print(json.dumps(info))")
        first = json.loads(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout)
        code2 = ("import time, json; t = time.perf_counter(); from heli_sym.sim.c_backend import CBackend; "
                 "b = CBackend(); print(json.dumps({'cached': b.info['cached'], 'start_s': time.perf_counter() - t}))")
        starts = [json.loads(subprocess.run([sys.executable, "-c", code2], env=env, capture_output=True, text=True,
                                            check=True).stdout) for _ in range(3)]
        imp = [float(subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); import heli_sym.sim.run; "
                                     "print(time.perf_counter() - t)"], env=env, capture_output=True, text=True).stdout)
               for _ in range(3)]
    return {"compile_s": first["compile_s"], "generate_s": first["generate_s"], "first_total_s": first["total_s"],
            "cached": all(s["cached"] for s in starts), "cached_start_s": statistics.median(s["start_s"] for s in starts),
            "import_s": statistics.median(imp)}


def rk4_numpy_per_step(cfg, backend, h=2e-4, n=60) -> float:
    """A hand-written script: fixed-step classical RK4 on the NumPy right-hand side.
    The -7100 1/s mode bounds h by 2.8 / 7100 = 3.9e-4 s; RK4 blew up at 3.9e-4 s within 15 ms and
    ran at 3e-4 s (docs/integration.md). h = 2e-4 s keeps the margin a hand-written script would."""
    inp = cfg.packed
    x = sim_run.initial_full_state(cfg)
    t = 0.0
    t0 = time.perf_counter()
    for _ in range(n):
        k1 = backend.rhs(t, x, inp)[0]
        k2 = backend.rhs(t + h / 2, x + h / 2 * k1, inp)[0]
        k3 = backend.rhs(t + h / 2, x + h / 2 * k2, inp)[0]
        k4 = backend.rhs(t + h, x + h * k3, inp)[0]
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return (time.perf_counter() - t0) / n


def peak_rss_mb(t_final: float) -> float:
    with tempfile.TemporaryDirectory() as d:
        code = ("import resource, sys; from heli_sym.cli import main; rc = main(['simulate', '--t-final', sys.argv[1], "
                "'--out', sys.argv[2], '--quiet']); print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)")
        out = subprocess.run([sys.executable, "-c", code, str(t_final), d], capture_output=True, text=True)
        return float(out.stdout.strip().splitlines()[-1])


def at_sync(r, tf):
    idx = [int(np.argmin(np.abs(r.t - k))) for k in range(int(tf) + 1)]
    return r.aux[idx], r.xp[idx]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=78.0)
    ap.add_argument("--peer-window", type=float, default=1.0, help="simulated seconds for the NumPy peer")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the figures as JSON")
    a = ap.parse_args()

    print("== one-time build")
    b = fresh_build()
    print(f"generate {b['generate_s']:.2f} s, compile {b['compile_s']:.2f} s (first start {b['first_total_s']:.2f} s); "
          f"cached start {b['cached_start_s']:.2f} s (of which import {b['import_s']:.2f} s), recompiled: {not b['cached']}")

    cfg = config.load_config()
    cb = c_backend.CBackend()
    print(f"== {a.t_final:g} s default scenario, C backend")
    runs = [sim_run.run(cfg, cb, t_final=a.t_final, sync_dt=1.0) for _ in range(a.repeats)]
    wall = statistics.median(r.wall_s for r in runs)
    r = runs[0]
    print(f"integration wall {wall:.2f} s (median of {a.repeats}; runs {', '.join(f'{x.wall_s:.2f}' for x in runs)}), "
          f"{r.steps} steps + {r.rejected} rejected, {a.t_final / wall:.1f}x faster than real time, "
          f"{1e3 * wall / (r.steps + r.rejected):.3f} ms per step attempt")

    print(f"== NumPy peer over [0, {a.peer_window:g}] s, same scheme and tolerances")
    from heli_sym.sim.numpy_backend import NumpyBackend
    nb = NumpyBackend()
    # both sides repeated, interleaved (a noisy spell slows both), and their medians compared
    rn, rc = [], []
    for _ in range(a.repeats):
        rn.append(sim_run.run(cfg, nb, t_final=a.peer_window, sync_dt=a.peer_window))
        rc.append(sim_run.run(cfg, cb, t_final=a.peer_window, sync_dt=a.peer_window))
    wn, wc = statistics.median(x.wall_s for x in rn), statistics.median(x.wall_s for x in rc)
    agree = float(np.max(np.abs(rn[0].x_final - rc[0].x_final)))
    ratio = wn / wc
    print(f"NumPy {wn:.2f} s (median of {a.repeats}; runs {', '.join(f'{x.wall_s:.2f}' for x in rn)}; "
          f"{rn[0].steps} steps), C {wc:.4f} s ({rc[0].steps} steps): C/NumPy speed ratio {ratio:.0f}x per "
          f"simulated second; final states agree to {agree:.1e}")

    print("== hand-written script: NumPy fixed-step RK4 at h = 2e-4 s (the stability bound 3.9e-4 s with a margin)")
    per = rk4_numpy_per_step(cfg, nb)
    est = per * a.t_final / 2e-4
    print(f"{1e3 * per:.2f} ms per step, {a.t_final / 2e-4:.0f} steps -> {est / 60:.1f} min for {a.t_final:g} s; "
          f"C is {est / wall:.0f}x faster")

    print("== peak resident memory of `heli-sym simulate --t-final %g`" % a.t_final)
    rss = peak_rss_mb(a.t_final)
    print(f"{rss:.0f} MB")

    print("== accuracy: default against 10x finer tolerances")
    s = cfg.simulation
    fine = config.load_config(sets=[f"simulation.{k}={getattr(s, k) / 10!r}" for k in ("rtol", "atol", "atol_dq", "atol_w")])
    rf = sim_run.run(fine, cb, t_final=a.t_final, sync_dt=1.0)
    aa, xa = at_sync(r, a.t_final)
    af, xf = at_sync(rf, a.t_final)
    acc = {n: float(np.max(np.abs(aa[:, AUX.index(n)] - af[:, AUX.index(n)]))) for n in ("e1", "e2")}
    acc["dq3_rel"] = float(np.max(np.abs(xa[:, 5] - xf[:, 5])) / np.max(np.abs(xf[:, 5])))
    stats = {n: float(abs(np.max(np.abs(r.sig(n))) - np.max(np.abs(rf.sig(n))))) for n in ("e1", "e2")}
    stats["dq3_rel"] = float(abs(np.max(np.abs(r.xp[:, 5])) - np.max(np.abs(rf.xp[:, 5]))) / np.max(np.abs(rf.xp[:, 5])))
    w2 = float(np.max(np.abs(r.W2 - rf.W2)) / max(np.max(np.abs(rf.W2)), 1e-300))
    print(f"trajectories at every whole second: |de1| {acc['e1']:.2e} m, |de2| {acc['e2']:.2e} rad, |dq3'| rel {acc['dq3_rel']:.2e}")
    print(f"max statistics: |d max|e1|| {stats['e1']:.2e}, |d max|e2|| {stats['e2']:.2e}, |d max|q3'|| rel {stats['dq3_rel']:.2e}")
    print(f"weights W2 relative difference {w2:.2e}; fine run {rf.steps} steps in {rf.wall_s:.1f} s")

    out = {"build": b, "c_wall_s": wall, "steps": r.steps, "rejected": r.rejected, "numpy_ratio": ratio,
           "numpy_peer_s": wn, "c_peer_s": wc,
           "rk4_script_ratio": est / wall, "peak_rss_mb": rss, "accuracy_sync": acc, "accuracy_max_stats": stats,
           "w2_rel": w2, "numpy_agreement": agree}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)
    print("== targets (issue 3): wall <= 1.5 s, build <= 30 s, cached start <= 1 s, ratio >= 200, RSS <= 400 MB, accuracy <= 1e-6")


if __name__ == "__main__":
    main()
