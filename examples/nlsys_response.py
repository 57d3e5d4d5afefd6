"""The open-loop plant in python-control: hover, then a small step of the tail collective.

Plant.nlsys() is a control.NonlinearIOSystem, so python-control's simulation works on it. The
script holds the hover collectives of derive(plant).equilibrium(), adds a step of tau2 and
shows the yaw response, the rotor speed (the yaw torque reacts on the rotor through M23) and
the altitude (the rotor speed sets the thrust), against the hover linearization. The rotor
turns at 125 rad/s and M22 varies with its azimuth at 1030 rad/s: a short horizon, a fine
t_eval and an adaptive solver with tight tolerances (LSODA) keep this cheap and accurate.

Run:   python examples/nlsys_response.py [--step 2e-5] [--t-final 2] [--out DIR] [--quick]
Writes DIR/nlsys_response.png (default examples/out/); --quick simulates 0.5 s.
"""

import argparse
from pathlib import Path

import control
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import heli_sym  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--step", type=float, default=2e-5, help="tau2 step (dimensionless collective)")
ap.add_argument("--t-final", type=float, default=2.0, help="s")
ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
ap.add_argument("--quick", action="store_true", help="0.5 s")
args = ap.parse_args()

plant = heli_sym.Plant()
eq = heli_sym.derive(plant).equilibrium()
T = 0.5 if args.quick else args.t_final
t = np.linspace(0.0, T, int(T * 400) + 1)  # 2.5 ms samples: the input is interpolated linearly between them
t_step = 0.1 * T
u0 = np.array([eq["tau1"], eq["tau2"]])
U = u0[:, None] + np.outer([0.0, args.step], t >= t_step)
x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, eq["dq3"]])

nl = control.input_output_response(plant.nlsys(), t, U, x0, solve_ivp_method="LSODA",
                                   solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})
lin = control.forced_response(heli_sym.linearize(plant, eq), t, U - u0[:, None])  # deviations from hover
q1, q2, dq3 = nl.states[0], nl.states[1], nl.states[5]
print(f"hover: q3' = {eq['dq3']:.3f} rad/s, tau1 = {eq['tau1']:.6g}; tau2 step {args.step:g} at t = {t_step:g} s")
print(f"at t = {T:g} s: yaw q2 = {q2[-1]:.5f} rad (linear {lin.states[1, -1]:.5f}), "
      f"rotor q3' = {dq3[-1]:.4f} rad/s, altitude q1 = {1e3 * q1[-1]:.4f} mm")
print(f"max |nonlinear - linear| yaw: {np.max(np.abs(q2 - lin.states[1])):.2e} rad")

fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7.5, 7), constrained_layout=True)
panels = [(q2, lin.states[1], "yaw $q_2$ (rad)"),
          (dq3, lin.states[5] + eq["dq3"], "rotor speed $\\dot q_3$ (rad/s)"),
          (1e3 * q1, 1e3 * lin.states[0], "altitude $q_1$ (mm)")]
for ax, (y_nl, y_lin, label) in zip(axes, panels):
    ax.plot(t, y_nl, lw=2, label="nonlinear (nlsys, LSODA)")
    ax.plot(t, y_lin, "--", lw=1.2, label="hover linearization")
    ax.axvline(t_step, color="grey", ls=":", lw=1)
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
axes[0].legend(loc="lower left", fontsize=9)
axes[0].set_title(f"Open loop from hover: step of {args.step:g} in the tail collective $\\tau_2$ at t = {t_step:g} s")
axes[-1].set_xlabel("time t (s)")
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "nlsys_response.png", dpi=120)
print(f"wrote {args.out / 'nlsys_response.png'}")
