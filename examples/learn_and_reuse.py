"""Deterministic learning: learn on the paper's trajectory, reuse the knowledge on a similar one.

Runs the adaptive controller on the paper's 78 s trajectory and stores the time mean of its
weights (eq. 56, heli_sym.learn), then flies a similar trajectory (q2d scaled, q1d phase
shifted; default the reproduction's 0.8 and pi/4) twice: adaptive again from zero weights,
and the learned controller with the stored constant weights (eq. 60). Both are also run on
the training trajectory itself. The table gives the RMS tracking errors after t = 10 s; for
e2 also between the reference jumps (8 s after each of q2d's jumps at 12, 30, 48, 66 s
left out: that decay is the same for every controller). Nothing is asserted about which
controller wins: the verdict line is computed from the numbers. (The project has measured
that the learned controller tracks worse than continued adaptation on the training
trajectory, about equally on the similar one.)

Run:   python examples/learn_and_reuse.py [--q2d-scale 0.8] [--q1d-phase 0.785] [--out DIR] [--quick]
Writes DIR/knowledge.h5 (default examples/out/); --quick learns and flies 12 s instead of 78 s.
"""

import argparse
from pathlib import Path

import numpy as np

import heli_sym

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--q2d-scale", type=float, default=0.8)
ap.add_argument("--q1d-phase", type=float, default=np.pi / 4, help="rad")
ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
ap.add_argument("--quick", action="store_true", help="12 s runs (the default windows then shrink to 10-12 s)")
args = ap.parse_args()

paper = heli_sym.load_config("default", {"simulation.t_final": 12.0} if args.quick else None)
knowledge = heli_sym.learn(paper)  # windows: the last period of each reference (or 10 s .. t_final)
args.out.mkdir(parents=True, exist_ok=True)
path = knowledge.save(args.out / "knowledge.h5")
print(f"learned W1, W2 over windows {[tuple(round(v, 1) for v in w) for w in knowledge.windows]} s -> {path}")
knowledge = heli_sym.Knowledge.load(path, paper)  # as a later session would: checks hash and lattice

similar = paper.replace({"reference.q2d_scale": args.q2d_scale, "reference.q1d_phase": args.q1d_phase})
jumps = np.array([12.0, 30.0, 48.0, 66.0])  # q2d's jumps (eq. 63)


def errors(cfg, kind):
    cfg = cfg.replace({"controller.kind": kind})
    res = heli_sym.simulate(cfg, knowledge=knowledge if kind == "learned" else None)
    assert res.status == "ok", res.reason
    t, e = res.signals["t"], res.signals["e"]
    late = t >= 10.0
    calm = late & ~np.any((t[:, None] >= jumps) & (t[:, None] < jumps + 8.0), axis=1)
    rms = lambda x, m: float(np.sqrt(np.mean(x[m] ** 2)))  # noqa: E731 (uniform log_dt samples)
    return rms(e[:, 0], late), rms(e[:, 1], late), rms(e[:, 1], calm)


print(f"\n{'trajectory':<32} {'controller':<10} {'RMS e1 (m)':>11} {'RMS e2 (rad)':>13} {'e2 calm (rad)':>14}")
table = {}
for name, cfg in (("paper (training)", paper),
                  (f"similar (x{args.q2d_scale:g}, {args.q1d_phase:+.3g} rad)", similar)):
    for kind in ("adaptive", "learned"):
        table[name, kind] = errors(cfg, kind)
        print(f"{name:<32} {kind:<10} " + " ".join(f"{v:{w}.3e}" for v, w in zip(table[name, kind], (11, 13, 14))))

print("\nlearned / adaptive (below 1: the stored knowledge tracks better than continued adaptation)")
for name in dict.fromkeys(n for n, _ in table):
    r = np.array(table[name, "learned"]) / np.array(table[name, "adaptive"])
    verdict = "better" if np.all(r < 1) else "worse" if np.all(r > 1) else "mixed"
    print(f"  {name:<32} e1 {r[0]:.3g}, e2 {r[1]:.3g}, e2 calm {r[2]:.3g}: learned is {verdict}")
