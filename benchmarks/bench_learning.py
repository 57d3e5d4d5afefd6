"""Learning runs of 20 periods (issue "A fair test of deterministic learning", speed).

    python benchmarks/bench_learning.py [--periods 20] [--configs default sincos designed] [--shape paper]

For each configuration, one learning run (heli_sym.learning.learn_periods, C backend, one
process, one core) of N periods of q1d after the 6 s hold (N = 20: 1,263 s simulated), started on
the reference at hover as the paper reproduction's learning section: its integration wall time,
the steps it took, the time per step, and the steps per simulated second over the whole run and
over a run of the first period alone (which includes the 6 s hold). Targets: default <= 20 s, sincos <= 3x default. The sincos/default ratio is measured
in the same process, back to back, so the machine's load affects both alike.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym.config import load_config  # noqa: E402
from heli_sym.learning import learn_periods, periods_t_final  # noqa: E402
from heli_sym.reports.learning import ON_REF  # noqa: E402
from heli_sym.sim.run import make_backend  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=20)
    ap.add_argument("--configs", nargs="+", default=["default", "sincos", "designed"])
    ap.add_argument("--shape", default="periodic", choices=("paper", "periodic"), help="reference.q2d_shape")
    args = ap.parse_args()
    rows = {}
    for name in args.configs:
        cfg = load_config(name, ON_REF + [f'reference.q2d_shape="{args.shape}"'])
        be = make_backend("c", cfg.networks)   # compiled or loaded before the clock starts
        short = learn_periods(cfg, 1, average=1, backend=be)
        t0 = time.perf_counter()
        pr = learn_periods(cfg, args.periods, average=2, backend=be)
        wall = time.perf_counter() - t0
        rows[name] = (wall, pr.steps, short.steps)
        sim = periods_t_final(args.periods)
        first = short.steps / periods_t_final(1)
        print(f"{name:9s} {sum(cfg.networks.nodes):6d} weights: {wall:7.1f} s for {sim:.0f} s simulated, "
              f"{pr.steps} steps, {1e6 * wall / pr.steps:5.1f} us/step, {pr.steps / sim:6.0f} steps/s(sim) "
              f"(first period: {first:.0f})", flush=True)
    if "default" in rows and "sincos" in rows:
        print(f"sincos / default: {rows['sincos'][0] / rows['default'][0]:.2f}x (target <= 3x); "
              f"default {rows['default'][0]:.1f} s (target <= 20 s)")


if __name__ == "__main__":
    main()
