"""A lead for the integration scheme: a W-method whose second stage reuses the first's point.

    python benchmarks/bench_scheme_lead.py [--window 1 2] [--scales 1 2 4 8] [--rho -0.5]

ROS34PW2 (the generated step's scheme) against a 4-stage W-method of order 3 with
``alpha_2j = 0`` (designed 2026-12-13, docs/integration.md): stage 2 then has the point and time
of stage 1, so a C step would need one network contraction, one stage evaluation and one rank
of the weight update less. Prints the tableau's W-order residuals (``heli_sym.integrator``) and
stability, then integrates the default scenario's window in the NumPy backend with each tableau
at tolerances scaled by each of ``--scales``: attempts and the error at the window's end against
the C backend at 1/100 of the default tolerances. NumPy takes about 2.4 ms an attempt, so the
default window runs in about 20 s. Nothing here is used by the package.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import config  # noqa: E402
from heli_sym.sim.numpy_backend import NumpyBackend  # noqa: E402
from heli_sym.integrator import residuals, stability, transformed  # noqa: E402
from heli_sym.sim import c_backend  # noqa: E402
from heli_sym import integrator  # noqa: E402
from heli_sym.sim import backend as sim_backend  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402

G0 = integrator.ROS_GAMMA  # ROS34PW2's gamma: with R(inf) = 0 it fixes the stability function
LEAD_ALPHA = np.array([[0, 0, 0, 0], [0, 0, 0, 0],
                       [0.15771710120374563, 0.42553749107267214, 0, 0],
                       [-0.15114327194424104, 0.05325064906816467, 0.8461920255933444, 0]])
LEAD_GAMMA = np.array([[G0, 0, 0, 0], [-0.606633650655195, G0, 0, 0],
                       [0.0840928093694747, -0.425537491072674, G0, 0],
                       [0.08754422951176377, 0.22970824027642014, -1.1064803241707042, G0]])
LEAD_B = np.array([0.19778913159491054, 0.04050992247198181, 0.42400825996284475, 0.3376926859702629])


def embedded(al: np.ndarray, G: np.ndarray, rho: float) -> np.ndarray:
    """The embedded weights of W-order 2 with R_hat(inf) = rho (4 linear conditions; rho = 0
    would give b itself)."""
    M = np.array([np.ones(4), al.sum(axis=1), G @ np.ones(4), np.linalg.solve(al + G, np.ones(4))])
    return np.linalg.solve(M, np.array([1.0, 0.5, 0.0, 1.0 - rho]))


def describe(name: str, al, G, b, bh) -> None:
    r3, r4 = residuals(b, al, G, 3), residuals(b, al, G, 4)[8:]
    mr = max(abs(stability(al, G, b, 1j * y)) for y in np.logspace(-3, 5, 400))
    print(f"{name}: W-order-3 residuals max {np.max(np.abs(r3)):.1e}, embedded W-order-2 max "
          f"{np.max(np.abs(residuals(bh, al, G, 2))):.1e}, order-4 residual 2-norm {np.linalg.norm(r4):.3f}; "
          f"R(-inf) {abs(stability(al, G, b, -1e12)):.1e}, max |R(iy)| {mr:.6f}, R(-7) {stability(al, G, b, -7.0).real:.3f}, "
          f"R_hat(-inf) {stability(al, G, bh, -1e12).real:.2f}; stage times {np.round(al.sum(axis=1), 3)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", nargs=2, type=float, default=(1.0, 2.0), metavar=("T0", "T1"),
                    help="simulated interval (s) of the default scenario")
    ap.add_argument("--scales", nargs="+", type=float, default=(1.0, 2.0, 4.0, 8.0),
                    help="factors on all tolerances")
    ap.add_argument("--rho", type=float, default=-0.5, help="R_hat(inf) of the lead's embedded solution")
    a = ap.parse_args()
    t0, t1 = a.window
    lead_bh = embedded(LEAD_ALPHA, LEAD_GAMMA, a.rho)
    describe("ROS34PW2", integrator.ROS_A, integrator.ROS_G, integrator.ROS_B, integrator.ROS_BHAT)
    describe("lead    ", LEAD_ALPHA, LEAD_GAMMA, LEAD_B, lead_bh)

    cfg = config.load_config("default")
    inp, sim, atol = cfg.packed, cfg.simulation, cfg.tolerances
    br = [b for b in cfg.breakpoints(t1) if t0 < b < t1]
    spec = cfg.networks
    cb = c_backend.CBackend(spec)
    x0 = sim_run.run(cfg, backend=cb, t_final=t0).x_final.copy() if t0 > 0 else sim_run.initial_full_state(cfg)

    def integrate(be, scale):
        x, stats, log = x0.copy(), np.zeros(6), sim_backend.Log()
        w = time.perf_counter()
        status, _ = be.advance(t0, t1, x, sim.h0, inp, atol * scale, sim.rtol * scale, sim.h_max, sim.h0,
                               br, [1e9, 1e9, 1e9], 10**7, 1.0, log, stats)
        return x, int(stats[0]), int(stats[1]), time.perf_counter() - w, status

    ref = integrate(cb, 0.01)[0]
    print(f"== window [{t0:g}, {t1:g}] s, NumPy backend; errors at {t1:g} s against C at 1/100 of the tolerances")
    schemes = {"ROS34PW2": NumpyBackend(spec),
               "lead": NumpyBackend(spec, coefficients=transformed(LEAD_ALPHA, LEAD_GAMMA, LEAD_B, lead_bh))}
    for scale in a.scales:
        for name, be in schemes.items():
            x, n, rej, wall, status = integrate(be, scale)
            d = np.abs(x - ref)
            print(f"{name:9s} tolerances x{scale:<4g} {n:6d} steps + {rej:4d} rejected ({wall:5.1f} s)  "
                  f"|dq1| {d[0]:.1e}  |dq2| {d[1]:.1e}  |dq3'| rel {d[5] / abs(ref[5]):.1e}"
                  + ("" if status == 0 else f"  status {status}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
