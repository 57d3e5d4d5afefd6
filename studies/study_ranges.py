"""Study: the lattice ranges network.ranges1 / ranges2 (coverage diagnostic).

For the default and the printed configuration (and the default ranges narrowed to half and
widened to twice their width about their centres; the phase input cos(2 m22_k q3) keeps its
full range [-1, 1]; and the earlier default, ranges1 at a quarter of the current width, which
the first run of this study widened x4), run the paper's 78 s scenario and measure, for every input z_j of both
networks, the share of time it spends inside its range [lo, hi] (= |x_j| <= 1 half-width
from the range centre, where the network has full authority with r_i1 = 1) and inside the
blend |x_j| < r_i2, over the whole run and over t >= 10 s; together with the switching
functions, tracking, and how well W_bar^T S reproduces the true f_i along [42, 78] s.

    python studies/study_ranges.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

NAME = "ranges"
T_FINAL = 78.0
# The first run (2026-12-13, narrower ranges1) had x0.5, x2, x4 of both ranges; its x4 of ranges1 is
# now the default, so x4 (16x the earlier ranges1) is replaced by the earlier default itself.
VARIANTS = ("default", "printed", "default x0.5", "default x2", "ranges1 x0.25")
EARLIER = "ranges1 x0.25"          # the earlier default: ranges1 a quarter as wide, ranges2 unchanged


def scaled_sets(scale: float, keys=("ranges1", "ranges2")) -> list[str]:
    cfg = C.load_cfg("default")
    out = []
    for key in keys:
        rr = []
        inputs = getattr(cfg.network, "inputs" + key[-1])
        for j, (lo, hi) in enumerate(getattr(cfg.network, key)):
            if inputs[j] in C.PHASE_SIGNALS:   # the phase keeps its full range [-1, 1]
                rr.append([lo, hi])
                continue
            c, h = (lo + hi) / 2, (hi - lo) / 2 * scale
            rr.append([c - h, c + h])
        out.append(f"network.{key}=[" + ", ".join(f"[{a!r}, {b!r}]" for a, b in rr) + "]")
    return out


def load_variant(name: str) -> dict:
    if name == "printed":
        return C.load_cfg("printed")
    if name == "default":
        return C.load_cfg("default")
    keys = ("ranges1",) if name.startswith("ranges1") else ("ranges1", "ranges2")
    return C.load_cfg("default", scaled_sets(float(name.split("x")[1]), keys))


def work(name):
    cfg = load_variant(name)
    res = C.run(cfg, T_FINAL)
    out = {"variant": name, "q3_input": C.azimuth_input(cfg), "width_units": cfg.network.width_units,
           "ranges1": cfg.network.ranges1, "ranges2": cfg.network.ranges2} | C.tracking(res)
    if res.t.size < 3:
        return out
    t = res.t
    z1, z2 = C.z_inputs(res)
    steady = t >= C.T_STEADY
    cov = {}
    for net, z, names, key, r2 in ((1, z1, cfg.networks[0].inputs, "ranges1", cfg.controller.r12),
                                   (2, z2, cfg.networks[1].inputs, "ranges2", cfg.controller.r22)):
        for j, nm in enumerate(names):
            lo, hi = getattr(cfg.network, key)[j]
            c, h = (lo + hi) / 2, (hi - lo) / 2
            x = np.abs(z[:, j] - c) / h
            label = {"cos_psi": "cos(2 m22_k q3)", "sin_psi": "sin(2 m22_k q3)"}.get(nm, nm)
            cov[f"z{net}.{nm}"] = {"input": label, "range": [lo, hi], "inside": C.share(x <= 1, t),
                                   "inside_steady": C.share(x <= 1, t, steady), "within_r2": C.share(x < r2, t),
                                   "within_r2_steady": C.share(x < r2, t, steady),
                                   "min": float(np.min(z[:, j])), "max": float(np.max(z[:, j])),
                                   "min_steady": float(np.min(z[steady, j])), "max_steady": float(np.max(z[steady, j]))}
    out["coverage"] = cov
    for i in (1, 2):
        v = res.sig(f"v{i}")
        out |= {f"v{i}_one_share": C.share(v >= 1 - 1e-12, t), f"v{i}_one_share_steady": C.share(v >= 1 - 1e-12, t, steady),
                f"v{i}_zero_share_steady": C.share(v <= 1e-12, t, steady)}
    # what the networks learned (W_bar over the default windows) against the true f_i on [42, 78]
    from heli_sym.knowledge import default_windows

    inp = cfg.packed
    wins = default_windows(T_FINAL)
    Wb = (C.window_mean(res, *wins[0])[0], C.window_mean(res, *wins[1])[1])
    f1, f2 = C.true_f(res)
    m = C.steady_mask(t, 42.0, C.S_CLEAN_S)
    for i, (W, lat, z, f) in enumerate(((Wb[0], inp["lat1"], z1, f1), (Wb[1], inp["lat2"], z2, f2)), start=1):
        yb = C.net_output(W, lat, z[m], cfg.networks[i - 1].centres)
        out[f"approx{i}_rel_rms"] = C.rms(yb - f[m], t[m]) / C.rms(f[m], t[m])
        out[f"online{i}_rel_rms"] = C.rms(res.sig(f"y{i}")[m] - f[m], t[m]) / C.rms(f[m], t[m])
    return out


def plots(rows, d):
    by = {r["variant"]: r for r in rows}
    fig, axs = C.figure(1, 2, figsize=(13, 4.5))
    w = 0.8 / len(VARIANTS)
    azimuth = ("q3", *C.PHASE_SIGNALS)
    for ax, zn in zip(axs, ("z1", "z2")):
        nms = []   # the inputs by position (the variants' azimuth inputs differ: q3 or its phase)
        for k, v in enumerate(VARIANTS):
            r = by.get(v)
            if not r or "coverage" not in r:
                continue
            keys = [key.split(".", 1)[1] for key in r["coverage"] if key.startswith(zn + ".")]
            nms = nms or keys
            vals = [r["coverage"][f"{zn}.{nm}"]["inside_steady"] for nm in keys]
            ax.bar(np.arange(len(vals)) + (k - (len(VARIANTS) - 1) / 2) * w, vals, w, label=v)
        ax.set_xticks(np.arange(len(nms)))
        ax.set_xticklabels([("q3 or cos(..q3)" if nm in azimuth and zn == "z2" else nm) for nm in nms], rotation=45)
        ax.set(ylim=(0, 1.05), ylabel="share of t >= 10 s inside the range", title=f"coverage of {zn}")
    axs[0].legend(fontsize=8, loc="lower left", framealpha=0.9)
    C.savefig(fig, d / "coverage.png")


def readme(rows, wall, d):
    by = {r["variant"]: r for r in rows}
    sections = []
    for v in ("default", "printed"):
        r = by.get(v)
        if not r or "coverage" not in r:
            sections.append(f"### {v}\n\nrun {r and r.get('status')}\n")
            continue
        tab = C.table(["net", "input", "range [lo, hi]", "observed [min, max] (t >= 10)", "observed [min, max] (all)",
                       "inside (all)", "inside (t >= 10)", "within r2 (all)"],
                      [[k.split(".")[0], c["input"], f"[{C.g(c['range'][0])}, {C.g(c['range'][1])}]",
                        f"[{C.g(c['min_steady'])}, {C.g(c['max_steady'])}]", f"[{C.g(c['min'])}, {C.g(c['max'])}]",
                        C.pct(c["inside"]), C.pct(c["inside_steady"]), C.pct(c["within_r2"])]
                       for k, c in r["coverage"].items()])
        sections.append(f"### {v} (q3 input: {r['q3_input']}, widths in {r['width_units']} units)\n\n{tab}\n")
    summ = C.table(["variant", "status", "steps", "v1 = 1 (all)", "v1 = 1 (t >= 10)", "v2 = 1 (all)", "v2 = 1 (t >= 10)",
                    "v2 = 0 (t >= 10)", "e1 RMS", "e2 RMS clean", "s1 RMS", "s2 RMS", "net share 1", "net share 2",
                    "W1_bar S - f1 / RMS f1", "W2_bar S - f2 / RMS f2", "online W2 S - f2 / RMS f2"],
                   [[r["variant"], r["status"], r["steps"], C.pct(r.get("v1_one_share")),
                     C.pct(r.get("v1_one_share_steady")), C.pct(r.get("v2_one_share")),
                     C.pct(r.get("v2_one_share_steady")), C.pct(r.get("v2_zero_share_steady")),
                     r.get("e1_rms"), r.get("e2_rms_clean"), r.get("s1_rms_clean"), r.get("s2_rms_clean"),
                     r.get("share_net1"), r.get("share_net2"), r.get("approx1_rel_rms"), r.get("approx2_rel_rms"),
                     r.get("online2_rel_rms")] for r in (by[v] for v in VARIANTS if v in by)])
    nl = "\n"
    text = f"""# Study: lattice ranges (coverage diagnostic)

Rerun: `python studies/study_ranges.py` (about {wall:.0f} s on 2 cores).

**What was varied.** The lattice ranges: the default configuration's, the paper's as
printed (`--config printed`: printed order, raw q3, raw Gaussian widths), the default
ranges narrowed to x0.5 and widened to x2 their width about their centres (the phase input
keeps [-1, 1], all cos can take), and `ranges1 x0.25`: the earlier default, ranges1 at a quarter
of the current width, ranges2 unchanged. The paper's 78 s run for each. The first run of this
study (2026-12-13) had x0.5, x2 and x4 of the earlier ranges; its x4 of ranges1 became the
default, so x4 (now 16x the earlier ranges1) was replaced by the earlier default itself.

**Measured.** For every network input: its range, the interval it actually visits, and the
time share inside the range (|x| <= 1 half-width from the centre, full network authority
with r_i1 = 1) and inside the blend (|x| < r_i2 = 2); the switching functions; tracking
(`studies/_common.py`); and, as in the adaptation study, RMS(W_bar^T S - f_i) / RMS(f_i) along
[42, 78] s with W_bar over the default knowledge windows.

## Coverage per input

{nl.join(sections)}
## Switching functions, tracking, learning

{summ}

Figure: `coverage.png` (share of t >= 10 s inside the range, every input, every variant).

## Conclusion

{conclusion(by)}
"""
    C.write_text(d / "README.md", text)


def conclusion(by) -> str:
    g, pct = C.g, C.pct
    D, P = by["default"], by["printed"]
    N, W2, E = by.get("default x0.5", {}), by.get("default x2", {}), by.get(EARLIER, {})
    cd, cp = D["coverage"], P["coverage"]
    worst_all = min(cd.values(), key=lambda c: c["inside"])
    full_steady = all(c["inside_steady"] == 1 for c in cd.values())
    missed = {k: c for k, c in cp.items() if c["inside_steady"] < 0.99}
    margins = {c["input"]: min(c["min_steady"] - c["range"][0], c["range"][1] - c["max_steady"]) /
               (c["range"][1] - c["range"][0]) for c in cd.values() if not c["input"].startswith("cos")}
    margin_in = min(margins, key=margins.get)
    margin = margins[margin_in]
    dd = {k.split(".")[0]: c["inside"] for k, c in cd.items() if k.endswith(".ddq3")}
    dd_txt = ", ".join(f"{z} {g((1 - x) * T_FINAL * 1e3)} ms" for z, x in dd.items())
    e_scale = float(EARLIER.split("x")[1])
    n_lost = [k.split(".")[1] for k, c in N.get("coverage", {}).items() if k.startswith("z2") and c["inside_steady"] < 0.99]
    r = lambda a, b, k: a.get(k, float("nan")) / b[k]  # noqa: E731
    lines = [
        f"- **Default: the orbit is covered.** After the initial transient every one of the 16 inputs stays inside "
        f"its range ({'100 % of t >= 10 s for all' if full_steady else 'not all at 100 %'}); over the whole run the "
        f"least covered is {worst_all['input']} ({pct(worst_all['inside'])}, during the initial yaw transient from "
        f"q2 = -pi); q3'' leaves its range only in the initial kick (outside for {dd_txt} in all). v1 = 1 for {pct(D['v1_one_share_steady'])} and v2 = 1 for {pct(D['v2_one_share_steady'])} of "
        f"t >= 10 s; the network supplies {pct(D['share_net1'])} of tau1 (RMS).",
        f"- **Widening ranges1 x4 was right (the earlier default, `{EARLIER}`, against the current one).** Same full "
        f"coverage; e1 RMS {g(E.get('e1_rms'))} -> {g(D['e1_rms'])} m ({g(r(E, D, 'e1_rms'))}x lower), s1 RMS "
        f"{g(E.get('s1_rms_clean'))} -> {g(D['s1_rms_clean'])} rad/s, and the error of the stored W1_bar^T S1 against "
        f"f1 along [42, 78] s {g(100 * E.get('approx1_rel_rms', float('nan')))} % -> {g(100 * D['approx1_rel_rms'])} %. "
        "The reason: f1 is almost the constant hover collective along the orbit; with three centres per input a wider "
        "lattice makes S1 vary less along the orbit, so what is learned at one point holds at the next.",
        f"- **Printed: the networks never act.** {len(missed)} inputs spend less than 99 % of t >= 10 s inside their "
        "printed ranges: " + "; ".join(f"{k.split('.')[0]} {c['input']} {pct(c['inside_steady'])} (range [{g(c['range'][0])}, "
        f"{g(c['range'][1])}], visits [{g(c['min_steady'])}, {g(c['max_steady'])}])" for k, c in missed.items()) +
        f". Hence v1 = 1 for {pct(P['v1_one_share_steady'])} and v2 = 0 for {pct(P['v2_zero_share_steady'])} of t >= 10 s: "
        f"the loop is feedback plus robust term, which supplies {pct(P.get('share_rob1'))} of tau1; e1 RMS "
        f"{g(P['e1_rms'])} m ({g(P['e1_rms'] / D['e1_rms'])}x the default). **What changed:** with the earlier, inert "
        "robust term the feedback alone carried the hover collective and e1 RMS was 4.42e-5 m (99x the default then). "
        f"In yaw the robust term does better than network 2: s2 RMS {g(P['s2_rms_clean'])} rad/s against "
        f"{g(D['s2_rms_clean'])} with the default ranges, while e2 RMS clean stays {g(P['e2_rms_clean'])} rad.",
        f"- **Narrower costs network 2 its domain:** at x0.5 (ranges1 still {g(0.5 / e_scale)}x the earlier default) v1 = 1 for "
        f"{pct(N.get('v1_one_share_steady'))} of t >= 10 s, but {len(n_lost)} inputs of z2 ({', '.join(n_lost)}) leave their "
        f"ranges and v2 = 1 only for {pct(N.get('v2_one_share_steady'))}. e1 RMS {g(N.get('e1_rms'))} m "
        f"({g(r(N, D, 'e1_rms'))}x the default), W1_bar error {g(100 * N.get('approx1_rel_rms', float('nan')))} %, "
        f"{g(r(N, D, 'steps'))}x the steps; s2 RMS {g(N.get('s2_rms_clean'))} rad/s ({g(r(N, D, 's2_rms_clean'))}x), "
        "lower for the same reason as in the printed run (the robust term replaces network 2 part of the time). "
        "**What changed:** with the earlier ranges1, x0.5 also cut v1 (v1 = 1 for 5.52 %) and gave e1 10x.",
        f"- **Wider (x2) gains little more in tracking:** full coverage, e1 RMS {g(W2.get('e1_rms'))} m "
        f"({g(r(W2, D, 'e1_rms'))}x the default; both are near the floor of {g(D['e1_floor'])} m that the initial error "
        f"leaves), s1 RMS {g(W2.get('s1_rms_clean'))} ({g(r(W2, D, 's1_rms_clean'))}x); the "
        f"stored W1_bar reproduces f1 to {g(100 * W2.get('approx1_rel_rms', float('nan')))} % instead of "
        f"{g(100 * D['approx1_rel_rms'])} %. Network 2 gains nothing from wider ranges (s2 RMS {g(D['s2_rms_clean'])}, "
        f"{g(W2.get('s2_rms_clean'))} rad/s; W2_bar reproduces f2 no better than zero in every variant, "
        f"{g(min(x.get('approx2_rel_rms', 9) for x in (D, W2, E)))} to {g(max(x.get('approx2_rel_rms', 0) for x in (D, W2, E)))} "
        "of RMS f2, see the adaptation study).",
        "- **Chosen: the current default ranges** (they satisfy the coverage requirement of docs/controller.md#lattices; after 10 s the orbit "
        f"keeps at least {g(100 * margin)} % of a range's width from either edge, {margin_in}). Widening further buys "
        f"{g(100 * (1 - r(W2, D, 'e1_rms')))} % of e1 RMS and a better stored W1_bar; that would change the knowledge files "
        "again and is left to the maintainer.",
    ]
    return "\n".join(lines)


def main():
    C.run_study(NAME, work, VARIANTS, plots, readme, {"variants": VARIANTS, "t_final": T_FINAL})


if __name__ == "__main__":
    main()
