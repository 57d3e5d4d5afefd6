"""One closed-loop run from a configuration, and its tracking errors e1 (m) and e2 (rad).

Runs the paper's 78 s scenario (adaptive RBF controller, generated C backend: compiled once,
then cached) and plots |e1| and |e2| on a log scale, where both the initial transient and
the steady tracking (errors of 1e-7 m) are visible. The yaw error jumps at t = 12, 30, 48,
66 s because the printed reference q2d jumps there (docs/deviations.md).

Run:   python examples/closed_loop.py [--config default|printed|FILE.toml] [--set controller.k1=2]
                                      [--out DIR] [--quick]
Writes DIR/closed_loop.png (default examples/out/); --quick stops at t = 2 s.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import heli_sym  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--config", default="default")
ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="e.g. controller.k1=2")
ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
ap.add_argument("--quick", action="store_true", help="a 2 s run")
args = ap.parse_args()

cfg = heli_sym.load_config(args.config, args.set)
res = heli_sym.simulate(cfg, t_final=2.0 if args.quick else None)
t, e = res.signals["t"], res.signals["e"]
print(f"{res.status}: {res.t_reached:g} s simulated in {res.wall_s:.2f} s wall ({res.steps} steps, "
      f"controller {cfg.controller.kind}, config {cfg.hash[:12]})")
m = res.summary["metrics"]
for k, unit in (("e1", "m"), ("e2", "rad")):
    steady = m[k]["rms"]  # t >= 10 s: None for a shorter run
    after = "n/a (run shorter than 10 s)" if steady is None else f"{steady:.3e} {unit}"
    print(f"RMS {k}: whole run {m[k]['rms_all']:.3e} {unit}, after 10 s {after}")

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5), constrained_layout=True)
for ax, col, name, unit in zip(axes, (0, 1), ("altitude error $e_1 = q_1 - q_{1d}$", "yaw error $e_2 = q_2 - q_{2d}$"),
                               ("m", "rad")):
    ax.semilogy(t, np.maximum(np.abs(e[:, col]), 1e-12), lw=0.8)  # floor: log of an exact 0
    ax.set_ylabel(f"|e{col + 1}| ({unit})")
    ax.set_title(name, fontsize=10)
    ax.grid(alpha=0.3, which="both")
axes[-1].set_xlabel("time t (s)")
fig.suptitle(f"Closed loop, {cfg.controller.kind} controller, configuration '{args.config}'"
             + (f" with {', '.join(args.set)}" if args.set else ""))
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "closed_loop.png", dpi=120)
print(f"wrote {args.out / 'closed_loop.png'}")
# res.save(DIR) would write DIR/results.h5 and summary.json; heli_sym.Result.load(DIR) reads them back.
