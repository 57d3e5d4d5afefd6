"""The figure helpers every report shares: a matplotlib figure saved as PNG atomically, the
house style (constrained layout, legends outside the data, units in the axis labels) and
:func:`layout_problems`, the automatic check of a figure's layout the tests apply to every
figure of the reports."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..io import atomic_path

# a label of a physical quantity ends its unit in parentheses: "t (s)", "e1 RMS (m)", "tau1 (1)"
UNIT_RE = re.compile(r"\([^()]+\)")


def savefig_atomic(fig, path: Path | str, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_path(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"))
    finally:
        plt.close(fig)


def new_figure(nrows: int = 1, ncols: int = 1, figsize=(7.5, 3.8), **kw):
    """``plt.subplots`` with constrained layout (titles, labels and outside legends get their room)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=figsize, layout="constrained", **kw)


def legend_above(ax, ncol: int | None = None, fontsize: float = 8, **kw):
    """The legend of ``ax`` in a row above the axes, clear of the data."""
    h, lab = ax.get_legend_handles_labels()
    return ax.legend(h, lab, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=ncol or min(len(h), 3),
                     fontsize=fontsize, frameon=False, borderaxespad=0.0, **kw)


def figure_legend(fig, ax, ncol: int | None = None, fontsize: float = 8, **kw):
    """One legend for the whole figure (the handles of ``ax``) below all panels."""
    h, lab = ax.get_legend_handles_labels()
    return fig.legend(h, lab, loc="outside lower center", ncol=ncol or min(len(h), 3), fontsize=fontsize,
                      frameon=False, **kw)


def unit_scale(values, unit: str = "1") -> tuple[float, str]:
    """(k, unit text) such that ``k * values`` has its largest magnitude in [1, 1000) and the
    axis needs no offset text: e.g. (1e6, "µm") for micrometres, (1e6, "x1e-6") for a
    dimensionless quantity of order 1e-5 (shown as tens). ``unit`` "1" is dimensionless."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    top = float(np.max(np.abs(v))) if v.size else 0.0
    p = int(3 * np.floor(np.log10(top) / 3)) if top > 0 else 0
    if p == 0:
        return 1.0, unit
    prefixes = {-3: "m", -6: "µ", -9: "n"}
    if unit in ("m", "rad") and p in prefixes:
        return 10.0 ** -p, prefixes[p] + unit
    return 10.0 ** -p, f"x1e{p}" if unit == "1" else f"1e{p} {unit}"


# --- the layout check -------------------------------------------------------------------------
def _visible_text(t) -> bool:
    return t.get_visible() and bool(t.get_text().strip()) and t.get_alpha() != 0


def _drawn_ticklabels(axis):
    """The visible tick labels matplotlib draws (ticks inside the view interval)."""
    ticks = axis._update_ticks()
    return [lab for tick in ticks for lab in (tick.label1, tick.label2) if _visible_text(lab)]


def _axes_texts(ax, renderer):
    """(description, bbox) of the visible texts that belong to ``ax`` (not its legend's)."""
    out = []
    for name, t in (("title", ax.title), ("left title", ax._left_title), ("right title", ax._right_title),
                    ("x label", ax.xaxis.label), ("y label", ax.yaxis.label),
                    ("x offset text", ax.xaxis.offsetText), ("y offset text", ax.yaxis.offsetText)):
        if _visible_text(t):
            out.append((f"{name} {t.get_text()!r}", t.get_window_extent(renderer)))
    for axis, nm in ((ax.xaxis, "x"), (ax.yaxis, "y")):
        for lab in _drawn_ticklabels(axis):
            out.append((f"{nm} tick label {lab.get_text()!r}", lab.get_window_extent(renderer)))
    for t in ax.texts:
        if _visible_text(t):
            out.append((f"text {t.get_text()!r}", t.get_window_extent(renderer)))
    return out


def _overlap(a, b, tol: float = 1.0) -> bool:
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def _inside(inner, outer, tol: float = 1.0) -> bool:
    return (inner.x0 >= outer.x0 - tol and inner.y0 >= outer.y0 - tol and inner.x1 <= outer.x1 + tol
            and inner.y1 <= outer.y1 + tol)


def _data_points(ax, renderer):
    """Display coordinates of the data an axes draws: line vertices (densified along each
    segment), scatter offsets and bar rectangles' corners and centres."""
    from matplotlib.patches import Rectangle

    pts = []
    for ln in ax.lines:
        if not ln.get_visible() or ln.get_transform() != ax.transData:
            continue  # axhline/axvline and other blended reference lines are not data
        xy = np.asarray(ln.get_xydata(), dtype=float)
        if xy.ndim != 2 or len(xy) == 0:
            continue
        d = ln.get_transform().transform(xy)
        d = d[np.isfinite(d).all(axis=1)]
        if len(d) > 1 and len(d) < 2000:
            s = np.linspace(0, 1, max(2, 4000 // len(d)))[:, None, None]
            d = (d[:-1][None] * (1 - s) + d[1:][None] * s).reshape(-1, 2)
        pts.append(d)
    for coll in ax.collections:
        off = coll.get_offsets()
        if coll.get_visible() and len(off):
            pts.append(coll.get_offset_transform().transform(off))
    for p in ax.patches:
        if isinstance(p, Rectangle) and p.get_visible() and p.get_transform() == ax.transData:
            bb = p.get_window_extent(renderer)
            if bb.width > 0 and bb.height > 0:
                xs, ys = np.linspace(bb.x0, bb.x1, 9), np.linspace(bb.y0, bb.y1, 9)
                pts.append(np.array([(x, y) for x in xs for y in ys]))
    if not pts:
        return np.empty((0, 2))
    d = np.vstack(pts)
    ab = ax.get_window_extent(renderer)  # what lies outside the axes is clipped, not drawn
    return d[(d[:, 0] >= ab.x0) & (d[:, 0] <= ab.x1) & (d[:, 1] >= ab.y0) & (d[:, 1] <= ab.y1)]


def layout_problems(fig, dimensionless=()) -> list[str]:
    """What is wrong with the layout of ``fig``, checked before any ``bbox_inches="tight"``
    cropping: every axes has x and y labels (an upper panel sharing its x axis with a labelled
    one, its tick labels hidden, may omit its x label); every label names its unit in
    parentheses unless it is in ``dimensionless``; titles, labels, tick labels and legends lie
    inside the figure canvas; no two texts overlap (titles, labels, tick labels, offset texts,
    annotations, legends), no text of one axes runs into another axes; no legend covers data
    of its axes. Returns an empty list for a clean figure."""
    from matplotlib.legend import Legend

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    probs: list[str] = []
    canvas = fig.bbox
    allowed = set(dimensionless)
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    items: list[tuple[int, str, object]] = []  # (owner, description, bbox); owner -1 is the figure
    for i, ax in enumerate(axes):
        tag = f"axes {i}" + (f" ({ax.get_title() or ax.get_ylabel()!s})" if ax.get_title() or ax.get_ylabel() else "")
        xl, yl = ax.get_xlabel().strip(), ax.get_ylabel().strip()
        if not yl:
            probs.append(f"{tag}: no y label")
        if not xl:
            sib = [o for o in ax.get_shared_x_axes().get_siblings(ax) if o is not ax and o.get_xlabel().strip()]
            if not (sib and not _drawn_ticklabels(ax.xaxis)):
                probs.append(f"{tag}: no x label")
        for lab in (xl, yl):
            if lab and lab not in allowed and not UNIT_RE.search(lab):
                probs.append(f"{tag}: label {lab!r} names no unit in parentheses (and is not listed dimensionless)")
        for d, b in _axes_texts(ax, renderer):
            items.append((i, f"{tag} {d}", b))
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            lb = leg.get_window_extent(renderer)
            items.append((i, f"{tag} legend", lb))
            pts = _data_points(ax, renderer)
            if len(pts):
                inside = ((pts[:, 0] > lb.x0) & (pts[:, 0] < lb.x1) & (pts[:, 1] > lb.y0) & (pts[:, 1] < lb.y1))
                if inside.any():
                    probs.append(f"{tag}: the legend covers data ({int(inside.sum())} points)")
    subs = [getattr(fig, n, None) for n in ("_suptitle", "_supxlabel", "_supylabel")]
    for t in fig.texts:
        if _visible_text(t) and not any(t is u for u in subs):
            items.append((-1, f"figure text {t.get_text()!r}", t.get_window_extent(renderer)))
    for sub in subs:
        if sub is not None and _visible_text(sub):
            items.append((-1, f"figure title {sub.get_text()!r}", sub.get_window_extent(renderer)))
    for leg in fig.legends:
        if isinstance(leg, Legend) and leg.get_visible():
            lb = leg.get_window_extent(renderer)
            items.append((-1, "figure legend", lb))
            for i, ax in enumerate(axes):
                pts = _data_points(ax, renderer)
                if len(pts) and (((pts[:, 0] > lb.x0) & (pts[:, 0] < lb.x1) & (pts[:, 1] > lb.y0) & (pts[:, 1] < lb.y1)).any()):
                    probs.append(f"the figure legend covers data of axes {i}")
    # inside the canvas
    for _, d, b in items:
        if not _inside(b, canvas):
            probs.append(f"{d} runs outside the figure canvas")
    tb = fig.get_tightbbox(renderer)  # inches
    if not _inside(tb, fig.bbox_inches, tol=1.0 / fig.dpi):
        probs.append(f"the figure's artists extend outside its canvas ({tb.bounds} vs {fig.bbox_inches.bounds} in)")
    # no overlaps between texts/legends
    for a in range(len(items)):
        for b in range(a + 1, len(items)):
            if _overlap(items[a][2], items[b][2]):
                probs.append(f"{items[a][1]} overlaps {items[b][1]}")
    # no text of one axes inside another axes
    for j, ax in enumerate(axes):
        ab = ax.get_window_extent(renderer)
        for owner, d, b in items:
            if owner not in (j, -1) and _overlap(b, ab, tol=2.0):
                probs.append(f"{d} runs into axes {j}")
            if owner == -1 and _overlap(b, ab, tol=2.0):
                probs.append(f"{d} runs into axes {j}")
    return probs
