"""Study: switching radii r_i1 < r_i2 of the switching function v_i (eq. 13).

u(x) = 1 for |x| <= r1, the printed blend for r1 < |x| < r2, 0 beyond; x is an input's
distance from the centre of its lattice range in half-widths, so |x| = 1 is the outer
centre (the range's edge). The same pair is used for both networks. Grid of (r1, r2):
(0.5, 1), (0.75, 1.5), (1, 1.5), (1, 2) [default], (1, 3), (1.5, 2.5), (2, 3).

Scenarios: the paper's 78 s run (tracking, time with v_i < 1) and the four far initial
states (q2(0) = +-3 pi, q1(0) = +-1; 20 s): bounded?, when the networks take over for good.

    python studies/study_radii.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

NAME = "radii"
PAIRS = ((0.5, 1.0), (0.75, 1.5), (1.0, 1.5), (1.0, 2.0), (1.0, 3.0), (1.5, 2.5), (2.0, 3.0))
DEFAULT = (1.0, 2.0)
T_NOMINAL, T_FAR = 78.0, 20.0


def cases():
    out = [("nominal", p, "paper") for p in PAIRS]
    out += [("far", p, s) for p in PAIRS for s in C.FAR_STARTS]
    return out


def work(case):
    kind, (r1, r2), start = case
    sets = [f"controller.r11={r1!r}", f"controller.r12={r2!r}", f"controller.r21={r1!r}", f"controller.r22={r2!r}"]
    if start != "paper":
        sets.append(C.q_set(C.FAR_STARTS[start]))
    cfg = C.load_cfg("default", sets)
    res = C.run(cfg, T_NOMINAL if kind == "nominal" else T_FAR)
    out = {"kind": kind, "r1": r1, "r2": r2, "start": start} | C.tracking(res)
    out |= {f"far_{k}": v for k, v in C.far_metrics(res).items()}
    if res.t.size > 2:
        m = res.t >= C.T_STEADY
        for i in (1, 2):
            v = res.sig(f"v{i}")
            out[f"v{i}_min_steady"] = float(np.min(v[m])) if m.any() else None
            out[f"v{i}_zero_share"] = C.share(v <= 1e-12, res.t)
        if kind == "nominal":
            out["series"] = dict(zip(("t", "v1", "v2"), C.thin(res.t, res.sig("v1"), res.sig("v2"))))
            # how far the orbit goes from the range centres (half-widths), t >= 10 s, per network
            z1, z2 = C.z_inputs(res)
            for net, z, names in ((1, z1, cfg.networks[0].inputs), (2, z2, cfg.networks[1].inputs)):
                key = f"ranges{net}"
                xs = {}
                for j, nm in enumerate(names):
                    if nm in C.PHASE_SIGNALS:
                        continue                     # cos(2 m22_k q3) sweeps its whole range
                    lo, hi = getattr(cfg.network, key)[j]
                    xs[nm] = float(np.max(np.abs(z[m, j] - (lo + hi) / 2)) / ((hi - lo) / 2))
                top = max(xs, key=xs.get)
                out[f"x{net}_max_steady"], out[f"x{net}_max_input"] = xs[top], top
    return out


def plots(rows, d):
    nom = {(r["r1"], r["r2"]): r for r in rows if r["kind"] == "nominal"}
    fig, ax = C.figure(2, 1, figsize=(11, 6), sharex=True)
    for p in PAIRS:
        r = nom.get(p)
        if r and "series" in r:
            for i in (1, 2):
                ax[i - 1].plot(r["series"]["t"], r["series"][f"v{i}"], label=f"r1 = {p[0]:g}, r2 = {p[1]:g}", lw=1)
    ax[0].set(ylabel="v1", title="switching functions along the paper's run")
    ax[1].set(ylabel="v2", xlabel="t (s)")
    ax[0].legend(fontsize=7, ncol=2)
    C.savefig(fig, d / "v_nominal.png")
    # u(x) for each pair
    from heli_sym.sim.numpy_backend import switching
    x = np.linspace(0, 3.5, 701)
    fig, ax = C.figure(figsize=(6, 3.5))
    for r1, r2 in PAIRS:
        lat = np.array([[-1.0, 1.0, 1.0]])   # 3 centres: centre 0, half-width 1, so x = z
        ax.plot(x, [switching(np.array([xx]), lat, (3,), r1, r2) for xx in x], label=f"({r1:g}, {r2:g})")
    ax.set(xlabel="|x| (half-widths from the range centre)", ylabel="u(x)", title="eq. 13 with r1 < r2")
    ax.legend(fontsize=7)
    C.savefig(fig, d / "u_of_x.png")


def readme(rows, wall, d):
    nom = {(r["r1"], r["r2"]): r for r in rows if r["kind"] == "nominal"}
    far = [r for r in rows if r["kind"] == "far"]
    t_nom = C.table(["r1", "r2", "status", "steps", "e1 RMS", "e2 RMS", "e2 RMS clean", "s1 RMS", "s2 RMS",
                     "v1<1 (t>=10)", "v2<1 (t>=10)", "min v1 (t>=10)", "min v2 (t>=10)", "net share 1",
                     "net share 2"],
                    [[r["r1"], r["r2"], r["status"], r["steps"], r.get("e1_rms"), r.get("e2_rms"),
                      r.get("e2_rms_clean"), r.get("s1_rms_clean"), r.get("s2_rms_clean"),
                      r.get("v1_below1_steady"), r.get("v2_below1_steady"), r.get("v1_min_steady"),
                      r.get("v2_min_steady"), r.get("share_net1"), r.get("share_net2")]
                     for r in (nom[p] for p in PAIRS if p in nom)])
    t_far = C.table(["r1", "r2", "start", "bounded", "steps", "t_in1 (s)", "t_in2 (s)", "max|e1|", "max|e2|",
                     "e1 RMS [10,20]", "e2 RMS [10,20]", "s2 RMS [10,20] clean"],
                    [[r["r1"], r["r2"], r["start"], r["far_bounded"], r["steps"], r.get("far_t_in1"),
                      r.get("far_t_in2"), r.get("far_e1_max"), r.get("far_e2_max"), r.get("far_e1_rms_late"),
                      r.get("far_e2_rms_late"), r.get("far_s2_rms_late")]
                     for r in sorted(far, key=lambda r: (PAIRS.index((r["r1"], r["r2"])), r["start"]))])
    text = f"""# Study: switching radii r_i1, r_i2

Rerun: `python studies/study_radii.py` (about {wall:.0f} s on 2 cores).

**What was varied.** (r_i1, r_i2) for both networks (`controller.r11 = r21`, `r12 = r22`):
{", ".join(f"({a:g}, {b:g})" for a, b in PAIRS)}; the default is (1, 2). x is measured from a
range's centre in half-widths, so |x| = 1 is the range's edge and its outer Gaussian centre;
with r1 = 1 the network has full authority exactly on its lattice range, and blends out to
the robust term by |x| = r2. `u_of_x.png` draws u(x) for every pair.

**Measured.** The paper's 78 s run: tracking (t >= 10 s; `clean` leaves out the reference
jumps, see `studies/_common.py`), the share of time with v_i < 1 and the smallest v_i after
10 s, the network's share of tau. The four far initial states (20 s): bounded?, `t_in i` =
time after which v_i = 1 for good, peak and late errors.

## The paper's run

{t_nom}

## Far initial states

{t_far}

Figures: `v_nominal.png` (v1, v2 along the paper's run for every pair), `u_of_x.png`.

## Conclusion

{conclusion(nom, far)}
"""
    C.write_text(d / "README.md", text)


def conclusion(nom, far) -> str:
    g = C.g
    D = nom[DEFAULT]
    inner = [p for p in PAIRS if p[0] < 1.0]
    outer = [p for p in PAIRS if p[0] >= 1.0]
    fd = {(r["r1"], r["r2"]): [] for r in far}
    for r in far:
        fd[(r["r1"], r["r2"])].append(r)
    bounded = all(r["far_bounded"] for r in far)

    def tin(p, i, starts):
        v = [r[f"far_t_in{i}"] for r in fd[p] if r["start"] in starts]
        return max(v) if v else float("nan")

    q1s, q2s = ("q1=+1", "q1=-1"), ("q2=+3pi", "q2=-3pi")
    e1s = [nom[p]["e1_rms"] for p in outer]
    s2s = [nom[p]["s2_rms_clean"] for p in outer]
    n_ok = sum(r["far_bounded"] for r in far)
    lines = [f"- **{'Every pair keeps every far start bounded' if bounded else 'NOT every far start stays bounded'}** "
             f"({n_ok} of {len(far)} runs); the peak "
             "errors and the RMS of e1 and e2 over [10, 20] s do not depend on the radii (the feedback dominates "
             "far from the reference)."]
    fsteps = {p: np.mean([r["steps"] for r in fd[p]]) for p in fd}
    ctrl = C.load_cfg("default").controller
    slope2 = ctrl.f2U ** 2 / ctrl.omega2
    for p in inner:
        r = nom[p]
        why = []
        if r["v1_below1_steady"] > 0.01:
            why.append(f"v1 < 1 for {g(100 * r['v1_below1_steady'])} % of t >= 10 s (smallest v1 {g(r['v1_min_steady'])}): "
                       f"the orbit reaches {g(r['x1_max_steady'])} half-widths from the centre in {r['x1_max_input']}")
        else:
            why.append(f"network 1 keeps full authority (v1 = 1 throughout t >= 10 s: the orbit stays within "
                       f"{g(r['x1_max_steady'])} half-widths of the centres of z1, in {r['x1_max_input']})")
        if r["v2_below1_steady"] > 0.01:
            why.append(f"but v2 < 1 for {g(100 * r['v2_below1_steady'])} % of t >= 10 s (smallest v2 {g(r['v2_min_steady'])}): "
                       "the phase input cos(2 m22_k q3) sweeps its whole range [-1, 1] at 164 Hz, so with any r1 < 1 "
                       f"v2 dips twice per ripple period (`v_nominal.png`), and {r['x2_max_input']} reaches "
                       f"{g(r['x2_max_steady'])} half-widths")
        fin1 = any(np.isfinite(rr["far_t_in1"]) for rr in fd[p] if rr.get("far_t_in1") is not None)
        fin2 = any(np.isfinite(rr["far_t_in2"]) for rr in fd[p] if rr.get("far_t_in2") is not None)
        e_same = abs(r["e1_rms"] / D["e1_rms"] - 1) < 0.05
        lines.append(
            f"- **(r1, r2) = ({p[0]:g}, {p[1]:g}), r1 < 1, is a bad choice:** " + "; ".join(why) + ". "
            f"e1 RMS {g(r['e1_rms'])} m ({g(r['e1_rms'] / D['e1_rms'])}x the default"
            + (", at the floor the initial error leaves" if r["e1_rms"] < 1.05 * D["e1_floor"] else "") + "), "
            f"s2 RMS {g(r['s2_rms_clean'])} rad/s ({g(r['s2_rms_clean'] / D['s2_rms_clean'])}x)"
            + ("; tracking is not the cost. " if e_same else ". ")
            + f"The cost is integration work: {g(r['steps'])} steps for the paper's run ({g(r['steps'] / D['steps'])}x the "
            f"default) and {g(fsteps[p] / fsteps[DEFAULT])}x on average from the far starts, presumably because the steep "
            f"robust term (slope f2U^2 / omega2 = {g(slope2)}) takes yaw over and hands it back at 164 Hz; and from the "
            f"far starts network 1 "
            f"{'takes over' if fin1 else 'never takes over'} for good and network 2 "
            f"{'takes over for good' if fin2 else 'never does'}.")
    lines.append(
        f"- **Every r1 >= 1 gives the same paper run**: v1 = v2 = 1 throughout t >= 10 s, e1 RMS "
        f"{g(min(e1s)) if g(min(e1s)) == g(max(e1s)) else g(min(e1s)) + ' to ' + g(max(e1s))} m (the floor the initial "
        f"error leaves is {g(D['e1_floor'])} m), s2 RMS {g(min(s2s))} to {g(max(s2s))} rad/s for "
        f"{', '.join(f'({a:g}, {b:g})' for a, b in outer)}. The radii only move the hand-over from the far "
        f"starts: the networks take over for good after {g(tin(DEFAULT, 1, q1s))} s (q1 starts, network 1) and "
        f"{g(tin(DEFAULT, 2, q2s))} s (q2 starts, network 2) with the default, {g(tin((2.0, 3.0), 1, q1s))} s and "
        f"{g(tin((2.0, 3.0), 2, q2s))} s with (2, 3), {g(tin((1.0, 1.5), 1, q1s))} s and {g(tin((1.0, 1.5), 2, q2s))} s "
        "with (1, 1.5), with no measurable effect on the errors.")
    lines.append(
        "- **Chosen: r_i1 = 1, r_i2 = 2 (the default).** r1 = 1 gives the network full authority exactly on its "
        "lattice range (|x| <= 1 is the span of its Gaussian centres, where it is trained) and no further: a larger "
        "r1 would let it act at full weight on extrapolated, untrained outputs with no benefit measured here; "
        "r2 = 2 fades it out over one centre spacing beyond the outer centre, where its outermost Gaussian has "
        "fallen to exp(-1), a smooth hand-over to the robust term. Smaller radii cost network 2 its authority on the "
        "paper's orbit and several times the integration work; larger ones gain nothing we can measure. "
        "**What changed:** with the earlier, 4x narrower `ranges1` the orbit reached about 0.7 half-widths in z1, so "
        "(0.5, 1) also cut v1 (v1 < 1 for 94.5 % of t >= 10 s) and gave 3.2x the e1 RMS; with the earlier, inert "
        "robust term they cost at most 1.15x the steps.")
    return "\n".join(lines)


def main():
    C.run_study(NAME, work, cases(), plots, readme,
                {"varied": {"(r_i1, r_i2)": PAIRS}, "default": DEFAULT, "t_nominal": T_NOMINAL, "t_far": T_FAR,
                 "far_starts": C.FAR_STARTS})


if __name__ == "__main__":
    main()
