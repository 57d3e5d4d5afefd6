"""The sample rate the controller needs: the lowest rate at which the sampled-data loop stays
stable, and the lowest at which its tracking is within 10 % of the continuous-time loop's, for
the gains k = k1 = k2 from the paper's 1 down to 1e-3, adaptive and learned.

    python studies/study_sample_rate.py [--quick] [--workers 2]

Setup as the paper reproduction's gain study (heli_sym/reports/paper.py: ON_REF, 42 s: the
6 s hold and one period of q2d, started on the reference at hover, the smoothed reference):
for each gain the continuous-time adaptive run (heli-sym's integrator) gives the yardstick and,
averaged over [6, 42] s, the W_bar of the learned controller. Then the sampled-data loop
(heli_sym.embedded.sampled: the exported controller, its inputs held on the plant between
samples) is bisected over the rate, on a log scale, between a rate that fails and one that
passes (starting around the estimate lambda / 2 of heli_sym.embedded.rate, lambda the fastest
mode), to 5 % in rate:

- *stable*: the run reaches 42 s with every state within its bounds (simulation.max_abs_*);
- *tracking*: RMS e1 and e2 over t >= 10 s at most 1.1x the continuous loop's.

Writes studies/results/sample_rate/{summary.json, README.md, sample_rate.png}.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(1, str(Path(__file__).resolve().parent.parent))

OUT = Path(__file__).resolve().parent / "results" / "sample_rate"
GAINS = (1.0, 0.1, 0.01, 0.001)
TF = 42.0
TOL = 1.05   # bisection ends when the bracket's rates are within 5 %
LOOSE = 1.10  # tracking: RMS at most 1.1x the continuous loop's


def _cfg(k: float, kind: str = "adaptive"):
    from heli_sym import config
    from heli_sym.reports.paper import ON_REF

    sets = ON_REF + [f"controller.k1={k!r}", f"controller.k2={k!r}", "controller.remark3_strict=false",
                     f'controller.kind="{kind}"', f"simulation.t_final={TF!r}"]
    return config.load_config("default", sets=sets)


def _rms(res) -> tuple[float, float]:
    m = res.summary["metrics"]
    return m["e1"]["rms"], m["e2"]["rms"]


def task(k: float, quick: bool) -> dict:
    """One gain: the continuous yardstick, then the stability and tracking limits of both kinds."""
    from heli_sym import simulate
    from heli_sym.embedded.rate import lowest_passing_rate, minimum_rate
    from heli_sym.embedded.sampled import run_sampled
    from heli_sym.knowledge import Knowledge, window_mean

    t0 = time.perf_counter()
    cfg = _cfg(k)
    tf = 14.0 if quick else TF
    cont = simulate(cfg, t_final=tf)
    e_ref = _rms(cont)
    W1 = window_mean(cont.w_t, cont.W1, 6.0, tf)
    W2 = window_mean(cont.w_t, cont.W2, 6.0, tf)
    learned_cfg = _cfg(k, "learned")
    kn = Knowledge(W1, W2, cfg, [(6.0, tf), (6.0, tf)])
    cont_l = simulate(learned_cfg, t_final=tf, knowledge=kn)
    f_est, lam = minimum_rate(cfg)
    out = {"k": k, "lambda": lam, "estimate_hz": f_est, "continuous": {}}
    for kind, c, kw, yard in (("adaptive", cfg, {}, e_ref), ("learned", learned_cfg, {"knowledge": kn}, _rms(cont_l))):
        out["continuous"][kind] = {"e1_rms": yard[0], "e2_rms": yard[1]}

        def stable(rate, c=c, kw=kw):
            return run_sampled(c, rate, t_final=tf, **kw).status == "ok"

        def tracks(rate, c=c, kw=kw, yard=yard):
            r = run_sampled(c, rate, t_final=tf, **kw)
            if r.status != "ok":
                return False
            e = _rms(r)
            return all(e[i] is not None and e[i] <= LOOSE * yard[i] for i in (0, 1))

        s_lo, s_hi, s_tr = lowest_passing_rate(stable, f_est / 2, f_est * 2, TOL)
        t_lo, t_hi, t_tr = lowest_passing_rate(tracks, s_hi, s_hi * 4, TOL)
        out[kind] = {"stable_hz": s_hi, "unstable_hz": s_lo, "tracking_hz": t_hi, "not_tracking_hz": t_lo,
                     "trials": {"stable": s_tr, "tracking": t_tr}}
    out["wall_s"] = time.perf_counter() - t0
    return out


def allowed_gain(rows: list[dict], kind: str, rate: float, what: str) -> float:
    """The largest gain whose limit ``what`` ('stable_hz', 'tracking_hz') is at most ``rate``,
    interpolated log-log between the grid's gains (the limits grow with k)."""
    pts = sorted((r["k"], r[kind][what]) for r in rows)
    best = 0.0
    for (k0, f0), (k1, f1) in zip(pts, pts[1:]):
        if f0 <= rate <= f1 and f1 > f0:
            best = max(best, math.exp(math.log(k0) + (math.log(rate) - math.log(f0)) / (math.log(f1) - math.log(f0))
                                      * (math.log(k1) - math.log(k0))))
        elif f1 <= rate:
            best = max(best, k1)
    if pts and pts[0][1] <= rate:
        best = max(best, pts[0][0])
    return best


def report(rows: list[dict], quick: bool) -> str:
    lines = ["# The sample rate the controller needs", "",
             f"`python studies/study_sample_rate.py{' --quick' if quick else ''}`: the sampled-data loop "
             "(heli-sym's exported controller, its inputs held on the plant between samples) against the "
             f"continuous-time loop, {14 if quick else TF:g} s on the paper's gain-study setup (started on the "
             "reference at hover, smoothed reference), k = k1 = k2. Rates bisected to 5 %.", "",
             "| k | fastest mode (1/s) | estimate lambda/2 (Hz) | adaptive: stable from (Hz) | adaptive: within 10 % "
             "from (Hz) | learned: stable from (Hz) | learned: within 10 % from (Hz) |", "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: -r["k"]):
        lines.append(f"| {r['k']:g} | {r['lambda']:.0f} | {r['estimate_hz']:.0f} | {r['adaptive']['stable_hz']:.0f} | "
                     f"{r['adaptive']['tracking_hz']:.0f} | {r['learned']['stable_hz']:.0f} | "
                     f"{r['learned']['tracking_hz']:.0f} |")
    lines += ["", "What that means on real hardware:", ""]
    k1 = rows and max(rows, key=lambda r: r["k"])
    if k1:
        lines.append(f"- The paper's gains (k = {k1['k']:g}) need at least {k1['adaptive']['stable_hz']:.0f} Hz to stay "
                     f"stable and {k1['adaptive']['tracking_hz']:.0f} Hz to track within 10 % of the continuous loop "
                     f"(adaptive; learned: {k1['learned']['stable_hz']:.0f} and {k1['learned']['tracking_hz']:.0f} Hz).")
    for rate in (1000.0, 250.0):
        ks = {kind: (allowed_gain(rows, kind, rate, "stable_hz"), allowed_gain(rows, kind, rate, "tracking_hz"))
              for kind in ("adaptive", "learned")}
        txt = {kind: [f"k up to about {v:.2g}" if v > 0 else "no gain of the grid (down to 1e-3)" for v in ks[kind]]
               for kind in ks}
        lines.append(f"- A {rate:g} Hz computer: stable with {txt['adaptive'][0]}, tracking within 10 % with "
                     f"{txt['adaptive'][1]} (adaptive); learned: stable with {txt['learned'][0]}, within 10 % with "
                     f"{txt['learned'][1]} (log-log interpolation between the gains of the grid).")
    lines += ["", "Why the adaptive loop needs tens of kHz to track within 10 % at every gain, where the learned one "
              "needs little more than it needs to be stable at low gains: the sampled weight update is exact for "
              "the held regressor, but the regressor moves within a period (the rotor phase and the yaw rate ripple "
              "at 1030 rad/s), so the sampled weights follow the continuous ones only to first order in T, and "
              "near its floor the adaptive loop's small tracking error moves with them; the learned controller's "
              "weights are constant. The criterion is relative to the continuous loop's RMS errors, which on this "
              "setup are of the order of 1e-8 m and 1e-6 rad.", "", "The estimate lambda/2 (the limit of a sampled proportional feedback on the fastest mode, what "
              "`heli-sym export controller` and `simulate --rate` check against) is within a factor "
              f"{max(max(r['adaptive']['stable_hz'], r['estimate_hz']) / min(r['adaptive']['stable_hz'], r['estimate_hz']) for r in rows):.2g} "
              "of the measured stability limit over the grid.", "", "![sample rate](sample_rate.png)", ""]
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from heli_sym.reports.figures import savefig_atomic

    ks = [r["k"] for r in sorted(rows, key=lambda r: r["k"])]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind, style in (("adaptive", "-"), ("learned", "--")):
        rs = sorted(rows, key=lambda r: r["k"])
        ax.loglog(ks, [r[kind]["stable_hz"] for r in rs], "o" + style, label=f"{kind}: stable")
        ax.loglog(ks, [r[kind]["tracking_hz"] for r in rs], "s" + style, label=f"{kind}: within 10 %")
    ax.loglog(ks, [r["estimate_hz"] for r in sorted(rows, key=lambda r: r["k"])], ":", color="gray",
              label="estimate lambda/2")
    for rate in (1000.0, 250.0):
        ax.axhline(rate, color="black", lw=0.6)
        ax.annotate(f"{rate:g} Hz", (ks[0], rate), textcoords="offset points", xytext=(2, 3), fontsize=8)
    ax.set_xlabel("gain k = k1 = k2 (1)")
    ax.set_ylabel("lowest sample rate (Hz)")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    savefig_atomic(fig, path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="14 s runs, two gains: a smoke check")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true", help="redraw README.md and the figure from summary.json")
    a = ap.parse_args()
    from heli_sym.io import atomic_write_text

    if a.report_only:
        doc = json.loads((OUT / "summary.json").read_text())
        atomic_write_text(OUT / "README.md", report(doc["rows"], doc["quick"]))
        figure(doc["rows"], OUT / "sample_rate.png")
        print((OUT / "README.md").read_text())
        return 0

    gains = (1.0, 0.01) if a.quick else GAINS
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.workers) as pool:
        rows = list(pool.map(task, gains, [a.quick] * len(gains)))
    OUT.mkdir(parents=True, exist_ok=True)
    doc = {"gains": list(gains), "t_final": 14.0 if a.quick else TF, "quick": a.quick, "rows": rows,
           "allowed_k": {f"{rate:g}": {kind: {w: allowed_gain(rows, kind, rate, w) for w in ("stable_hz", "tracking_hz")}
                                       for kind in ("adaptive", "learned")} for rate in (1000.0, 250.0)},
           "wall_s": time.perf_counter() - t0}
    atomic_write_text(OUT / "summary.json", json.dumps(doc, indent=1, default=float) + "\n")
    atomic_write_text(OUT / "README.md", report(rows, a.quick))
    figure(rows, OUT / "sample_rate.png")
    print((OUT / "README.md").read_text())
    print(f"({doc['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
