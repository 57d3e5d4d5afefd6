"""Draw docs/architecture.png: the packages of heli_sym along the data flow.

Run from anywhere: ``python docs/architecture_figure.py`` (needs matplotlib only).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

OUT = Path(__file__).resolve().parent / "architecture.png"

W, H = 2.0, 1.4           # box size of the main row
MAIN_Y = 3.0              # bottom of the main row
API_Y = 6.45              # bottom of the api bar
COLORS = {"flow": "#dbe9f6", "input": "#fde8cf", "top": "#e3f1dc", "base": "#eeeeee"}
INK, INPUT, TOP = "#333333", "#b35900", "#2d7a2d"

# name: (x of the left edge, y of the bottom, width, height, title, contents, colour)
BOXES = {
    "model": (0.2, MAIN_Y, W, H, "model", "plant, derivations,\nreference, signals,\nanalysis", "flow"),
    "control": (2.6, MAIN_Y, W, H, "control", "closed loop,\nvector layouts", "flow"),
    "codegen": (5.0, MAIN_Y, W, H, "codegen", "the generated C:\nkernels, layout,\nstep, build, cache", "flow"),
    "sim": (7.4, MAIN_Y, W, H, "sim", "C and NumPy\nbackends, a run,\nits result, metrics", "flow"),
    "knowledge": (9.8, MAIN_Y, W, H, "knowledge", "W_bar (eq. 56),\nits HDF5 file;\nlearning: PE, eps*", "flow"),
    "reports": (12.2, MAIN_Y, W, H, "reports", "analysis, paper and\nsweep reports,\nfigure helper", "flow"),
    "config": (2.6, 0.9, W, 1.15, "config", "validated Config,\npacked numbers", "input"),
    "integrator": (5.0, 0.9, W, 1.15, "integrator", "ROS34PW2 tableau,\norder conditions", "input"),
    "sweep": (11.6, 5.0, W, 0.95, "sweep", "runs on dask,\none file per run", "flow"),
    "api": (0.2, API_Y, 14.0, 0.7, "api", "the public verbs: load_config, derive, linearize, simulate, learn, "
            "analyze; calls the layers below", "top"),
    "cli": (0.2, 7.5, 14.0, 0.7, "cli", "the heli-sym command: argparse only; calls the api "
            "(and reports.paper, sweep)", "top"),
    "base": (0.2, -0.45, 14.0, 0.6, "errors, io, version", "used by every layer", "base"),
}


def box(ax, name):
    x, y, w, h, title, text, colour = BOXES[name]
    ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.02,rounding_size=0.12",
                                fc=COLORS[colour], ec=INK, lw=1.2))
    if h >= 0.9:
        ax.text(x + w / 2, y + h - 0.26, title, ha="center", va="center", fontsize=11.5, weight="bold")
        ax.text(x + w / 2, y + (h - 0.45) / 2, text, ha="center", va="center", fontsize=8.2, linespacing=1.3)
    else:  # a bar: title and text on one line
        ax.text(x + 0.25, y + h / 2, title, ha="left", va="center", fontsize=11.5, weight="bold")
        ax.text(x + 3.0, y + h / 2, text, ha="left", va="center", fontsize=9.5)


def edge(name, side, frac=0.5):
    """A point on a box's side ('l', 'r', 'b', 't'), ``frac`` along it."""
    x, y, w, h = BOXES[name][:4]
    return {"l": (x, y + frac * h), "r": (x + w, y + frac * h),
            "b": (x + frac * w, y), "t": (x + frac * w, y + h)}[side]


def arrow(ax, points, colour=INK):
    """A polyline through ``points`` with an arrow head at the last one."""
    xs, ys = zip(*points)
    if len(points) > 2:
        ax.plot(xs[:-1], ys[:-1], color=colour, lw=1.4, solid_capstyle="butt")
    ax.annotate("", xy=points[-1], xytext=points[-2],
                arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.4, "mutation_scale": 14,
                            "shrinkA": 0, "shrinkB": 0})


def main() -> Path:
    fig, ax = plt.subplots(figsize=(13, 7.8))
    ax.set_xlim(-0.1, 14.5)
    ax.set_ylim(-0.6, 8.35)
    ax.set_aspect("equal")
    ax.axis("off")
    for name in BOXES:
        box(ax, name)

    # the main data flow
    chain = ["model", "control", "codegen", "sim", "knowledge", "reports"]
    for a, b in zip(chain, chain[1:]):
        arrow(ax, [edge(a, "r"), edge(b, "l")])
    # sim -> sweep -> reports
    sx, sl = edge("sim", "t", 0.85), edge("sweep", "l")
    arrow(ax, [sx, (sx[0], sl[1]), sl])
    sb, rt = edge("sweep", "b", 0.7), edge("reports", "t", 0.4)
    arrow(ax, [sb, (rt[0], sb[1]), rt] if abs(sb[0] - rt[0]) > 1e-9 else [sb, rt])
    # config feeds control and sim (under the integrator)
    arrow(ax, [edge("config", "t"), edge("control", "b")], colour=INPUT)
    cb, s_in = edge("config", "b", 0.7), edge("sim", "b", 0.75)
    arrow(ax, [cb, (cb[0], 0.6), (s_in[0], 0.6), s_in], colour=INPUT)
    # integrator feeds codegen and sim
    arrow(ax, [edge("integrator", "t"), edge("codegen", "b")], colour=INPUT)
    ir, s_in2 = edge("integrator", "r", 0.7), edge("sim", "b", 0.3)
    arrow(ax, [ir, (s_in2[0], ir[1]), s_in2], colour=INPUT)
    # cli and api on top
    arrow(ax, [edge("cli", "b", 0.5), edge("api", "t", 0.5)], colour=TOP)
    for target, frac in (("model", 0.5), ("sim", 0.3), ("reports", 0.92)):
        t = edge(target, "t", frac)
        arrow(ax, [(t[0], API_Y), t], colour=TOP)

    ax.text(0.2, 2.6, "data flow", color=INK, fontsize=9, style="italic")
    ax.text(0.2, 1.45, "inputs:\nconfiguration,\nmethod", color=INPUT, fontsize=9, style="italic",
            linespacing=1.3, va="center")
    fig.savefig(OUT, dpi=150, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return OUT


if __name__ == "__main__":
    print(main())
