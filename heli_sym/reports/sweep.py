"""The report of a sweep (``heli-sym sweep``): ``DIR/report.md`` and its figures
``by_controller.png``, ``convergence.png`` and ``steady_errors.png``, from the run files."""

from __future__ import annotations

import math
from pathlib import Path

from ..io import atomic_write_text
from ..sweep.planning import PlannedRun, describe_inputs
from ..sweep.spec import Param, Sweep
from ..sweep.store import converged, float_or_nan
from .figures import savefig_atomic

KIND_ORDER = ("adaptive", "learned", "model-based")


def _fmt(v, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.3g}{(' ' + unit) if unit else ''}"


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _badness(d: dict, thr: dict) -> tuple:
    """Sort key, worst first: failed, diverged (earliest), then steady error over threshold."""
    if d["status"] == "failed":
        return (0, 0.0)
    if d["status"] == "diverged":
        return (1, float_or_nan((d.get("summary") or {}).get("t_reached")))
    st = d.get("steady") or {}
    r1 = float_or_nan((st.get("e1") or {}).get("max_abs_steady")) / thr["e1"]
    r2 = float_or_nan((st.get("e2") or {}).get("max_abs_steady")) / thr["e2"]
    worst = max((x for x in (r1, r2) if math.isfinite(x)), default=float("inf"))
    return (2, -worst)


def _param_text(p: Param) -> str:
    if p.values is not None:
        return "values " + ", ".join(map(str, p.values)) + (" (crossed)" if p.cross else "")
    rng = f"{100 * p.lo:+g} % to {100 * p.hi:+g} %" if p.relative else f"{p.lo:g} to {p.hi:g}"
    how = f", {p.num} points" if p.num else f", {p.distribution}"
    if p.scaled:
        how += ", scaled by a size uniform in [0, 1]"
    many = f", {len(p.targets)} fields" if len(p.targets) > 1 else ""
    return f"{'relative ' if p.relative else ''}{rng}{how}{many}"


def _rows(runs: list[PlannedRun], docs: dict[str, dict], thr: dict) -> list[dict]:
    """One row per run with a result: its doc, controller kind, status and steady errors."""
    rows = []
    for r in runs:
        d = docs.get(r.key)
        if d is None:
            continue
        st = d.get("steady") or {}
        e1, e2 = st.get("e1") or {}, st.get("e2") or {}
        rows.append({"run": r, "doc": d, "kind": r.cfg.controller.kind, "status": d["status"],
                     "conv": converged(d, thr), "perr": r.plant_error,
                     "merr": abs(r.cfg.controller.model_error),
                     "e1": float_or_nan(e1.get("max_abs_steady")), "e2": float_or_nan(e2.get("max_abs_steady")),
                     "e1rms": float_or_nan(e1.get("rms")), "e2rms": float_or_nan(e2.get("rms")),
                     "from": st.get("from"), "wall": float_or_nan(d.get("run_wall_s"))})
    return rows


# --- the sections of report.md -----------------------------------------------------------
def _header(sweep: Sweep, runs: list[PlannedRun], rows: list[dict]) -> list[str]:
    thr = sweep.converged
    steady_from = sorted({x["from"] for x in rows if x["from"] is not None})
    sf = ", ".join(f"{v:g}" for v in steady_from) or f"{sweep.steady_from:g}"
    L = [f"# Sweep '{sweep.name}'", ""]
    if sweep.description:
        L += [sweep.description, ""]
    L += [f"Sweep file `{sweep.path}`, base configuration `{sweep.config}`"
          + (f" with `--set {' '.join(sweep.sets)}`" if sweep.sets else "") + f", mode {sweep.mode}"
          + (f" (seed {sweep.seed}, {sweep.samples} samples)" if sweep.mode == "monte-carlo" else "")
          + f", t_final {sweep.t_final:g} s.",
          f"{len(rows)} of {len(runs)} planned runs have a result; the runs: `runs/<key>.json`, "
          "one row per run: `index.csv`.", "",
          f"**Converged** means status ok and, over the steady window t >= {sf} s, max |e1| <= {thr['e1']:g} m "
          f"and max |e2| <= {thr['e2']:g} rad (the sweep file's `[converged]`).", "",
          "Swept: " + ("; ".join(f"`{p.spec}` ({_param_text(p)})" for p in sweep.params) or "nothing") + ".", ""]
    return L


def _kind_row(k: str, xs: list[dict]) -> str:
    import numpy as np

    ok = [x for x in xs if x["status"] == "ok"]

    def finite(key, pool):
        return [x[key] for x in pool if math.isfinite(x[key])]

    def med(key, pool=ok):
        v = finite(key, pool)
        return float(np.median(v)) if v else None

    def worst(key, pool=ok):
        v = finite(key, pool)
        return max(v) if v else None

    n_conv = sum(x["conv"] for x in xs)
    return (f"| {k} | {len(xs)} | {len(ok)} | {sum(x['status'] == 'diverged' for x in xs)} | "
            f"{sum(x['status'] == 'failed' for x in xs)} | {n_conv} ({100 * n_conv / len(xs):.0f} %) | "
            f"{_fmt(med('e1'))} | {_fmt(worst('e1'))} | {_fmt(med('e2'))} | {_fmt(worst('e2'))} | "
            f"{_fmt(med('e2rms'))} | {_fmt(med('wall', xs))} |")


def _kinds_section(out: Path, rows: list[dict], kinds: list[str], thr: dict) -> list[str]:
    L = ["## Controller kinds compared", "",
         "| controller | runs | ok | diverged | failed | converged | median max\\|e1\\| (m) | worst max\\|e1\\| (m) "
         "| median max\\|e2\\| (rad) | worst max\\|e2\\| (rad) | median rms e2 (rad) | median run wall (s) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    L += [_kind_row(k, [x for x in rows if x["kind"] == k]) for k in kinds]
    L.append("")
    if rows:
        _plot_kinds(out / "by_controller.png", rows, kinds, thr)
        L += ["![steady-state errors by controller kind](by_controller.png)", ""]
    return L


def _convergence_section(out: Path, rows: list[dict], kinds: list[str]) -> list[str]:
    L = ["## Converged share against the parameter error", ""]
    perr = [x["perr"] for x in rows]
    merr = [x["merr"] for x in rows if x["kind"] == "model-based"]
    if not (rows and max(perr) > 0):
        return L + ["The sweep does not change the plant constants (every run has parameter error 0).", ""]
    bins = _plot_convergence(out / "convergence.png", rows, kinds)
    L += ["The parameter error of a run is the largest relative deviation of a plant constant from the base "
          "configuration, max_k |p_k / p_k,base - 1|. The model-based controller's own model is the "
          "true (perturbed) plant with `controller.model_error` applied"
          + (" (its share against |model_error| is the right panel)" if merr and max(merr) > 0 else "") + ".", "",
          "![converged share against parameter error](convergence.png)", "",
          "| parameter error | " + " | ".join(f"{k}: converged / runs" for k in kinds) + " |",
          "|---|" + "---|" * len(kinds)]
    for (lo, hi), cells in bins:
        L.append(f"| {100 * lo:.1f} - {100 * hi:.1f} % | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _steady_section(out: Path, rows: list[dict], kinds: list[str], thr: dict) -> list[str]:
    import numpy as np

    L = ["## Distribution of the steady-state errors", ""]
    ok_rows = [x for x in rows if x["status"] == "ok"]
    if not (ok_rows and any(math.isfinite(x["e1"]) for x in ok_rows)):
        return L + ["No run ended ok with a steady window, so there is no distribution to show.", ""]
    _plot_steady(out / "steady_errors.png", ok_rows, kinds, thr)

    def q(key):
        return " | ".join(_fmt(float(v)) for v in np.nanpercentile([x[key] for x in ok_rows], [0, 50, 90, 100]))

    L += [f"Max |e| and rms e over the steady window of the {len(ok_rows)} runs that ended ok "
          "(dashed: the converged thresholds). With the paper's reference (jumps at 12, 30, 48, 66 s) "
          "max |e2| is set by the jumps; the rms shows the tracking between them.", "",
          "![distribution of steady-state errors](steady_errors.png)", "",
          "| error | min | median | 90 % | max |", "|---|---|---|---|---|",
          f"| max\\|e1\\| (m) | {q('e1')} |",
          f"| max\\|e2\\| (rad) | {q('e2')} |",
          f"| rms e1 (m) | {q('e1rms')} |",
          f"| rms e2 (rad) | {q('e2rms')} |", ""]
    return L


def _worst_section(rows: list[dict], sweep: Sweep) -> list[str]:
    L = ["## Worst cases", "",
         "Failed first, then diverged (earliest first), then the largest steady error relative to its threshold. "
         "The full effective configuration of each is in `runs/<key>.json` (field `config`).", "",
         "| # | run | controller | status | max\\|e1\\| (m) | max\\|e2\\| (rad) | t reached (s) | configuration "
         "(swept fields) | reason |", "|---|---|---|---|---|---|---|---|---|"]
    for x in sorted(rows, key=lambda x: _badness(x["doc"], sweep.converged))[:10]:
        d = x["doc"]
        L.append(f"| {x['run'].index} | [`{d['key'][:12]}`](runs/{d['key']}.json) | {x['kind']} | {d['status']} | "
                 f"{_fmt(x['e1'])} | {_fmt(x['e2'])} | {_fmt((d.get('summary') or {}).get('t_reached'))} | "
                 f"{_md_escape(describe_inputs(d.get('inputs') or {}, d.get('relative') or {}, sweep.params))} | "
                 f"{_md_escape(d.get('reason') or '')} |")
    L.append("")
    return L


def write_report(out: Path, sweep: Sweep, runs: list[PlannedRun], docs: dict[str, dict]) -> Path:
    """DIR/report.md with its PNG figures (converged share against parameter error, steady
    error distributions, controller kinds compared, the worst cases); ``docs`` are the run
    files by key."""
    import matplotlib

    matplotlib.use("Agg", force=False)

    out = Path(out)
    rows = _rows(runs, docs, sweep.converged)
    kinds = [k for k in KIND_ORDER if any(x["kind"] == k for x in rows)]
    L = (_header(sweep, runs, rows) + _kinds_section(out, rows, kinds, sweep.converged)
         + _convergence_section(out, rows, kinds) + _steady_section(out, rows, kinds, sweep.converged)
         + _worst_section(rows, sweep))
    return atomic_write_text(out / "report.md", "\n".join(L))


# --- the figures -------------------------------------------------------------------------
def _scale_axis(ax, which: str, values) -> bool:
    """Log scale when the values span a decade or more, else linear; plain-text tick labels
    (1e-05), since mathtext labels cost most of the report's time. True if logarithmic."""
    from matplotlib.ticker import LogFormatter

    v = [x for x in values if x > 0 and math.isfinite(x)]
    log = bool(v) and max(v) >= 10 * min(v)
    axis = ax.xaxis if which == "x" else ax.yaxis
    if log:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        axis.set_major_formatter(LogFormatter())
        axis.set_minor_formatter(LogFormatter())   # labels some minor ticks when little of a decade shows
    else:
        axis.get_major_formatter().set_powerlimits((-2, 3))
    return log


def _colors(kinds):
    return {k: f"C{i}" for i, k in enumerate(kinds)}


def _in_bin(v: float, edges, b: int) -> bool:
    """``v`` in bin ``b`` of ``edges``: half-open, the last bin closed."""
    return edges[b] <= v <= edges[b + 1] if b == len(edges) - 2 else edges[b] <= v < edges[b + 1]


def _share_bars(ax, pos, rows: list[dict], key: str, edges, **bar) -> None:
    """Bars of the converged share (%) of ``rows`` per bin of ``x[key]``, labelled with their runs."""
    import numpy as np

    share, n = [], []
    for b in range(len(edges) - 1):
        xs = [x for x in rows if _in_bin(x[key], edges, b)]
        share.append(100 * sum(x["conv"] for x in xs) / len(xs) if xs else np.nan)
        n.append(len(xs))
    ax.bar(pos, share, **bar)
    for p_, s_, n_ in zip(pos, share, n):
        if n_:
            ax.text(p_, (0 if np.isnan(s_) else s_) + 1.5, str(n_), ha="center", fontsize=7)


def _convergence_table(rows: list[dict], kinds: list[str], edges) -> list:
    """Per parameter-error bin: its (lo, hi) and a "converged / runs" cell per kind."""
    table = []
    for b in range(len(edges) - 1):
        inb = [x for x in rows if _in_bin(x["perr"], edges, b)]
        cells = []
        for k in kinds:
            xs = [x for x in inb if x["kind"] == k]
            cells.append(f"{sum(x['conv'] for x in xs)} / {len(xs)}")
        table.append(((edges[b], edges[b + 1]), cells))
    return table


def _plot_convergence(path: Path, rows: list[dict], kinds: list[str]):
    """convergence.png; the table of converged / runs per parameter-error bin and kind."""
    import matplotlib.pyplot as plt
    import numpy as np

    col = _colors(kinds)
    merr = [x["merr"] for x in rows if x["kind"] == "model-based"]
    two = bool(merr) and max(merr) > 0
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(11 if two else 6.5, 4.2), squeeze=False)
    hi = max(x["perr"] for x in rows)
    nb = max(1, min(6, len(rows) // max(4 * len(kinds), 1)))
    edges = np.linspace(0, hi, nb + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w = (edges[1] - edges[0]) / (len(kinds) + 1) if nb else 0.1
    ax = axes[0, 0]
    for j, k in enumerate(kinds):
        pos = 100 * (centres + (j - (len(kinds) - 1) / 2) * w)
        _share_bars(ax, pos, [x for x in rows if x["kind"] == k], "perr", edges,
                    width=100 * w * 0.9, color=col[k], label=k)
    ax.set_xlabel("parameter error max_k |p_k/p_k,base - 1| (%)")
    ax.set_ylabel("converged runs (%)")
    ax.set_ylim(0, 110)
    ax.set_title("Converged share (bar labels: runs per bin)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    if two:
        ax = axes[0, 1]
        e = np.linspace(0, max(merr), nb + 1)
        _share_bars(ax, 100 * 0.5 * (e[:-1] + e[1:]), [x for x in rows if x["kind"] == "model-based"], "merr", e,
                    width=100 * (e[1] - e[0]) * 0.8, color=col["model-based"])
        ax.set_xlabel("model-based: |controller.model_error| (%)")
        ax.set_ylim(0, 110)
        ax.set_title("Model-based controller against its model error")
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    savefig_atomic(fig, path)
    return _convergence_table(rows, kinds, edges)


def _plot_steady(path: Path, rows: list[dict], kinds: list[str], thr: dict):
    """steady_errors.png: histograms of max |e| and rms e per controller kind."""
    import matplotlib.pyplot as plt
    import numpy as np

    col = _colors(kinds)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.0))
    panels = ((axes[0, 0], "e1", "max |e1|", "m", thr["e1"]), (axes[0, 1], "e2", "max |e2|", "rad", thr["e2"]),
              (axes[1, 0], "e1rms", "rms e1", "m", None), (axes[1, 1], "e2rms", "rms e2", "rad", None))
    for ax, key, what, unit, line in panels:
        allv = np.array([x[key] for x in rows if math.isfinite(x[key]) and x[key] > 0])
        if allv.size == 0:
            ax.set_visible(False)
            continue
        ends = [allv.min(), max(allv.max(), line or 0)]
        if _scale_axis(ax, "x", ends):
            bins = np.logspace(np.log10(ends[0]), np.log10(ends[1]), 25)
        else:
            pad = 0.05 * (ends[1] - ends[0]) or 0.05 * ends[1]
            bins = np.linspace(ends[0] - pad, ends[1] + pad, 25)
        for k in kinds:
            v = [x[key] for x in rows if x["kind"] == k and math.isfinite(x[key]) and x[key] > 0]
            if v:
                ax.hist(v, bins=bins, alpha=0.55, color=col[k], label=f"{k} ({len(v)})")
        if line:
            ax.axvline(line, color="k", ls="--", lw=1, label="converged threshold")
        ax.set_xlabel(f"{what} over the steady window ({unit})")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("Steady-state tracking errors (runs that ended ok)")
    fig.tight_layout()
    savefig_atomic(fig, path)


def _plot_outcomes(ax, rows: list[dict], kinds: list[str]) -> None:
    """Stacked bars of ok / diverged / failed per kind, with the converged count marked."""
    bottom = [0] * len(kinds)
    for st, c in (("ok", "C2"), ("diverged", "C3"), ("failed", "0.4")):
        n = [sum(1 for x in rows if x["kind"] == k and x["status"] == st) for k in kinds]
        ax.bar(kinds, n, bottom=bottom, color=c, label=st)
        bottom = [a + b for a, b in zip(bottom, n)]
    n_conv = [sum(1 for x in rows if x["kind"] == k and x["conv"]) for k in kinds]
    ax.plot(kinds, n_conv, "k_", ms=40, mew=2.5, label="converged")
    ax.set_ylim(0, 1.3 * max(bottom + [1]))
    ax.set_ylabel("runs")
    ax.set_title("Outcome by controller kind")
    ax.legend(fontsize=8, ncol=2, loc="upper center", markerscale=0.3)


def _plot_kinds(path: Path, rows: list[dict], kinds: list[str], thr: dict):
    """by_controller.png: outcomes, then box plots of the steady errors, per controller kind."""
    import matplotlib.pyplot as plt

    col = _colors(kinds)
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.0))
    _plot_outcomes(axes[0], rows, kinds)
    for ax, key, what, unit, line in ((axes[1], "e1", "max |e1|", "m", thr["e1"]),
                                      (axes[2], "e2", "max |e2|", "rad", thr["e2"]),
                                      (axes[3], "e2rms", "rms e2", "rad", None)):
        data = [[x[key] for x in rows
                 if x["kind"] == k and x["status"] == "ok" and math.isfinite(x[key]) and x[key] > 0] for k in kinds]
        if not any(data):
            ax.set_visible(False)
            continue
        pos = [i for i, d in enumerate(data) if d]
        bp = ax.boxplot([data[i] for i in pos], positions=pos, widths=0.5, patch_artist=True)
        for patch, i in zip(bp["boxes"], pos):
            patch.set_facecolor(col[kinds[i]])
            patch.set_alpha(0.6)
        ax.set_xticks(range(len(kinds)), kinds)
        if line:
            ax.axhline(line, color="k", ls="--", lw=1)
        _scale_axis(ax, "y", [v for d in data for v in d] + ([line] if line else []))
        ax.set_ylabel(f"{what}, steady window ({unit})")
        ax.set_title(f"{what} by controller kind")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    savefig_atomic(fig, path)
