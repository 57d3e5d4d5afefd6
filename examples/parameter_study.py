"""How one plant constant moves the zero dynamics: its eigenvalue against the hover zero.

For a dozen values of a plant constant (default h1, the rotor-speed dependent altitude
friction H1 = h1 q3'), find the hover equilibrium, the zero-dynamics eigenvalue
d phi / d q3' (1/s) and the nonzero transmission zero of the hover linearization. The two
are the same number computed two ways (the zeros of a square linear system are the
eigenvalues of its zero dynamics), so the script checks that they coincide and exits with
status 1 if they do not. Not every constant matters: m23 drops out (with the yaw at rest
the yaw/rotor coupling carries no torque), so try --param m23 for a flat line.

Run:   python examples/parameter_study.py [--param c31_1] [--range 0.2 2] [--n 12] [--out DIR] [--quick]
Writes DIR/parameter_study.png (default examples/out/); --quick uses 4 values instead of --n.
"""

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import heli_sym  # noqa: E402
from heli_sym.model.plant import PARAMETERS  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--param", default="h1", choices=sorted(PARAMETERS))
ap.add_argument("--range", nargs=2, type=float, default=(0.2, 2.0), metavar=("LO", "HI"),
                help="as multiples of the printed value")
ap.add_argument("--n", type=int, default=12)
ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
ap.add_argument("--quick", action="store_true", help="4 values only")
args = ap.parse_args()

default, unit, meaning = PARAMETERS[args.param]
values = default * np.linspace(*args.range, 4 if args.quick else args.n)
rows, dq3 = [], -120.0
print(f"{args.param} ({unit})   hover q3' (rad/s)   eigenvalue (1/s)   transmission zero (1/s)")
for v in values:
    plant = heli_sym.Plant({args.param: float(v)})
    d = heli_sym.derive(plant)
    eq = d.equilibrium(dq3_start=dq3)  # continuation: start from the previous hover speed
    dq3 = eq["dq3"]
    zeros = heli_sym.linearize(plant, eq).zeros()
    zero = zeros[np.abs(zeros) > 1e-6]  # the other zero sits at the origin (yaw is an integrator)
    rows.append((v, dq3, d.eigenvalue(dq3_start=dq3), zero[0].real if zero.size == 1 else np.nan))
    print(f"{v:12.5g}   {rows[-1][1]:17.4f}   {rows[-1][2]:16.6f}   {rows[-1][3]:23.6f}")
v, dq3s, lam, zero = np.array(rows).T

mismatch = np.max(np.abs(lam - zero) / np.maximum(1.0, np.abs(lam)))
print(f"max relative |eigenvalue - zero| = {mismatch:.2e}: "
      f"{'they coincide' if mismatch < 1e-6 else 'MISMATCH'}")

fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6), constrained_layout=True)
ax1.plot(v, lam, "-", lw=2, label="zero-dynamics eigenvalue  d$\\phi$/d$\\dot q_3$")
ax1.plot(v, zero, "o", mfc="none", ms=8, label=f"transmission zero of the hover linearization\n"
                                                 f"(max relative difference {mismatch:.0e})")
ax1.axvline(default, color="grey", ls=":", lw=1)
ax1.set_ylabel("eigenvalue, zero (1/s)")
ax1.set_title(f"Zero dynamics against {args.param} ({meaning})")
ax1.legend(loc="best", fontsize=9)
ax1.grid(alpha=0.3)
ax2.plot(v, dq3s, "-o", ms=4, color="C2")
ax2.axvline(default, color="grey", ls=":", lw=1, label=f"printed value {default:g} {unit}")
ax2.set_ylabel("hover rotor speed $\\dot q_3$ (rad/s)")
ax2.set_xlabel(f"{args.param} ({unit})")
ax2.legend(loc="best", fontsize=9)
ax2.grid(alpha=0.3)
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "parameter_study.png", dpi=120)
print(f"wrote {args.out / 'parameter_study.png'}")
sys.exit(0 if mismatch < 1e-6 else 1)
