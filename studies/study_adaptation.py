"""Study: adaptation gains Gamma1 = Gamma2 and sigma-modification sigma1 = sigma2.

The paper gives neither. Grid: Gamma in {0.1, 0.3, 1, 3, 10} at sigma = 1e-3, sigma in
{0, 1e-4, 1e-3, 1e-2, 1e-1} at Gamma = 1, and three corners; the default 78 s scenario, W(0) = 0. Both networks
get the same value (the two channels are nearly decoupled: each metric below belongs to the
network of its channel). Measured per run: tracking (module _common), the network's share of
tau, weight convergence (||W(t) - W_bar|| / ||W_bar||; change of W_bar from [6, 42] to
[42, 78] s), and how well W_bar^T S reproduces the true f_i along the orbit over [42, 78] s.

    python studies/study_adaptation.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

NAME = "adaptation"
GAMMAS = (0.1, 0.3, 1.0, 3.0, 10.0)           # at sigma = 1e-3
SIGMAS = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)         # at Gamma = 1
CORNERS = ((0.1, 0.0), (0.1, 1e-2), (10.0, 1e-2))  # interaction of the two
DEFAULT = (1.0, 1e-3)
T_FINAL = 78.0
WIN_A, WIN_B = (6.0, 42.0), (42.0, 78.0)


def cases():
    out = sorted({(G, 1e-3) for G in GAMMAS} | {(1.0, s) for s in SIGMAS} | set(CORNERS))
    return sorted(out, key=lambda c: -c[0])  # the slow (large-Gamma) runs first


def work(case):
    G, sig = case
    cfg = C.load_cfg("default", [f"controller.Gamma1={G!r}", f"controller.Gamma2={G!r}",
                                 f"controller.sigma1={sig!r}", f"controller.sigma2={sig!r}"])
    res = C.run(cfg, T_FINAL)
    out = {"Gamma": G, "sigma": sig} | C.tracking(res)
    if res.status != "ok":
        return out
    from heli_sym.knowledge import default_windows

    inp = cfg.packed
    wins = default_windows(T_FINAL)
    Wa, Wb = C.window_mean(res, *WIN_A), C.window_mean(res, *WIN_B)
    Wd = (C.window_mean(res, *wins[0])[0], C.window_mean(res, *wins[1])[1])
    z1, z2 = C.z_inputs(res)
    f1, f2 = C.true_f(res)
    m = C.steady_mask(res.t, WIN_B[0], C.S_CLEAN_S)
    series = {"w_t": res.w_t}
    for i, (Wh, lat, z, f) in enumerate(((res.W1, inp["lat1"], z1, f1), (res.W2, inp["lat2"], z2, f2)), start=1):
        Wbar = Wd[i - 1]
        nb = float(np.linalg.norm(Wbar))
        dist = np.linalg.norm(Wh - Wbar, axis=1) / nb if nb > 0 else np.full(len(Wh), np.nan)
        yb = C.net_output(Wbar, lat, z[m], cfg.networks[i - 1].centres)
        fm, yo = f[m], res.sig(f"y{i}")[m]
        tm = res.t[m]
        if i == 2 and C.azimuth_input(cfg) == "phase":
            # f2 = even + odd part in sin(2 m22_k q3): a function of cos(2 m22_k q3) (the
            # network's phase input) can only represent the even part
            xq = res.xp.copy()
            xq[:, 2] = -xq[:, 2]
            f2m = C.true_f(res, xp=xq)[1][m]
            even, odd = (fm + f2m) / 2, (fm - f2m) / 2
            out |= {"f2_odd_rms": C.rms(odd, tm), "f2_even_rms": C.rms(even, tm),
                    "approx2_rel_even": C.rms(yb - even, tm) / C.rms(even, tm),
                    "online2_rel_even": C.rms(yo - even, tm) / C.rms(even, tm)}
        out |= {f"W{i}bar_norm": nb, f"W{i}_max_abs": float(np.max(np.abs(Wh))),
                f"W{i}bar_change": C.rel(Wa[i - 1], Wb[i - 1]),
                f"W{i}_dist_t42": float(np.interp(42.0, res.w_t, dist)),
                f"W{i}_dist_last_mean": float(np.mean(dist[res.w_t >= WIN_B[0]])),
                f"f{i}_rms": C.rms(fm, tm), f"f{i}_std": float(np.std(fm)),
                f"approx{i}_rel_rms": C.rms(yb - fm, tm) / C.rms(fm, tm),
                f"approx{i}_rel_std": C.rms(yb - fm, tm) / float(np.std(fm)),
                f"online{i}_rel_rms": C.rms(yo - fm, tm) / C.rms(fm, tm)}
        series[f"dist{i}"] = dist
        if i == 1:
            out |= {"wbar1_first": float(yb[0]), "wbar1_last": float(yb[-1])}
        if (G, sig) == DEFAULT:
            tt, ff, bb, oo = C.thin(tm, fm, yb, yo, n=2500)
            series[f"orbit{i}"] = {"t": tt, "f": ff, "wbar_s": bb, "online": oo}
    out["series"] = series
    return out


def plots(rows, d):
    by = {(r["Gamma"], r["sigma"]): r for r in rows}
    # 1. convergence of the weights, sigma = 1e-3, every Gamma
    fig, ax = C.figure(1, 2, figsize=(11, 4))
    for G in GAMMAS:
        r = by.get((G, 1e-3))
        if r and "series" in r:
            for i in (1, 2):
                ax[i - 1].semilogy(r["series"]["w_t"], r["series"][f"dist{i}"], label=f"Gamma = {G:g}")
    for i in (1, 2):
        ax[i - 1].set(xlabel="t (s)", ylabel=f"||W{i}(t) - W{i}_bar|| / ||W{i}_bar||",
                      title=f"network {i}, sigma = 1e-3")
        ax[i - 1].axvspan(42, 78, color="0.9") if i == 2 else ax[i - 1].axvspan(15.17, 78, color="0.9")
        ax[i - 1].legend(fontsize=8)
    C.savefig(fig, d / "convergence.png")
    # 2. metrics against Gamma, one line per sigma
    keys = [("e1_rms", "e1 RMS t>=10 (m)"), ("s2_rms_clean", "s2 RMS clean (rad/s)"),
            ("W1bar_change", "W1_bar change [6,42]->[42,78]"), ("W2bar_change", "W2_bar change [6,42]->[42,78]"),
            ("approx1_rel_rms", "RMS(W1_bar S - f1) / RMS(f1)"), ("approx2_rel_rms", "RMS(W2_bar S - f2) / RMS(f2)")]
    fig, axs = C.figure(2, 3, figsize=(14, 7))
    for (k, lab), ax in zip(keys, axs.ravel()):
        for s in sorted({kk[1] for kk in by}):
            xs = sorted(G for (G, ss) in by if ss == s and k in by[(G, ss)])
            ax.loglog(xs, [max(by[(G, s)][k], 1e-16) for G in xs], "o-" if len(xs) > 1 else "x",
                      ms=6 if len(xs) > 1 else 9, label=f"sigma = {s:g}")
        ax.set(xlabel="Gamma", title=lab)
        ax.grid(True, which="both", alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    C.savefig(fig, d / "metrics_vs_gamma.png")
    # 3. what was learned along the orbit (default)
    r = by.get(DEFAULT)
    if r and "orbit1" in r.get("series", {}):
        fig, ax = C.figure(2, 1, figsize=(11, 6), sharex=True)
        for i in (1, 2):
            o = r["series"][f"orbit{i}"]
            ax[i - 1].plot(o["t"], o["f"], ".", ms=2, label=f"true f{i}")
            ax[i - 1].plot(o["t"], o["wbar_s"], ".", ms=2, label=f"W{i}_bar^T S{i} (stored knowledge)")
            ax[i - 1].plot(o["t"], o["online"], ".", ms=1, alpha=0.5, label=f"W{i}(t)^T S{i} (adapting)")
            ax[i - 1].set(ylabel=f"f{i}")
            ax[i - 1].legend(fontsize=8, markerscale=4)
        ax[1].set(xlabel="t (s)")
        ax[0].set(title="Gamma = 1, sigma = 1e-3: W_bar^T S(z) against the true f along the orbit (samples)")
        C.savefig(fig, d / "learned_vs_true.png")


def readme(rows, wall, d):
    by = {(r["Gamma"], r["sigma"]): r for r in rows}
    hdr = ["Gamma", "sigma", "status", "steps", "e1 RMS", "e2 RMS", "e2 RMS clean", "s1 RMS", "s2 RMS",
           "net share 1", "fb share 1", "W1_bar chg", "W2_bar chg", "W1 dist@42", "W2 dist@42",
           "approx1", "online1", "approx2", "approx2 even", "online2"]
    tab = []
    for r in sorted(rows, key=lambda r: (r["sigma"], r["Gamma"])):
        tab.append([r["Gamma"], r["sigma"], r["status"], r["steps"], r.get("e1_rms"), r.get("e2_rms"),
                    r.get("e2_rms_clean"), r.get("s1_rms_clean"), r.get("s2_rms_clean"), r.get("share_net1"),
                    r.get("share_fb1"), r.get("W1bar_change"), r.get("W2bar_change"), r.get("W1_dist_t42"),
                    r.get("W2_dist_t42"), r.get("approx1_rel_rms"), r.get("online1_rel_rms"),
                    r.get("approx2_rel_rms"), r.get("approx2_rel_even"), r.get("online2_rel_rms")])
    text = f"""# Study: adaptation gains Gamma_i and sigma-modification sigma_i

Rerun: `python studies/study_adaptation.py` (about {wall:.0f} s on 2 cores).

**What was varied.** `controller.Gamma1 = Gamma2` in {{{", ".join(f"{G:g}" for G in GAMMAS)}}} at
sigma = 1e-3; `controller.sigma1 = sigma2` in {{{", ".join(f"{s:g}" for s in SIGMAS)}}} at Gamma = 1;
and the corners {", ".join(f"(Gamma {G:g}, sigma {s:g})" for G, s in CORNERS)}. Everything else is the default
configuration; the paper's 78 s scenario from its initial state, W(0) = 0. The channels are
nearly decoupled, so each network's metric answers for its own Gamma_i, sigma_i.

**Measured.** Over t >= 10 s: e_i RMS (e1 RMS cannot fall below {C.g(by[DEFAULT].get('e1_floor'))} m, what the initial
error of 0.05 m leaves as it decays with gamma1 = 1/s; see `studies/_common.py`); `e2 RMS clean` and
`s_i RMS` leave out the stretches
after the reference's jumps at 12, 30, 48, 66 s (8 s for e, 0.2 s for s): the q2d jump of
0.0032 rad decays with gamma2 = 1/s whatever the network does and alone gives e2 RMS of about
5.5e-4 rad. `net share i` = RMS(v_i W_i^T S_i) / RMS(tau_i) (the rest is the feedback
k_i s_i; `fb share 1` = RMS(k1 s1) / RMS(tau1)). `W_bar chg` = ||W_bar[6,42] - W_bar[42,78]|| /
||W_bar[42,78]||. `W dist@42` = ||W(42) - W_bar|| / ||W_bar|| with W_bar over the default
knowledge windows (W1: [15.2, 78], W2: [42, 78] s). Along the orbit [42, 78] s (0.2 s after the
reference jumps left out), against the true f_i of the symbolic model (`ClosedLoop.truth_fn`):
`approx i` = RMS(W_i_bar^T S_i - f_i) / RMS(f_i), the stored knowledge; `online i` the same for
the adapting W_i(t)^T S_i. `approx2 even`: f2 = f2_even + f2_odd, split by q3 -> -q3 into the
parts even and odd in sin(2 m22_k q3); the network sees q3 only through cos(2 m22_k q3), so it can
represent f2_even at best; this column is RMS(W2_bar^T S2 - f2_even) / RMS(f2_even).

{C.table(hdr, tab)}

Figures: `convergence.png` (||W(t) - W_bar|| / ||W_bar|| for every Gamma at sigma = 1e-3),
`metrics_vs_gamma.png` (the main metrics against Gamma, one line per sigma),
`learned_vs_true.png` (W_bar^T S against the true f_i along the orbit, the default).

*Reproducibility.* The W2 metrics depend on how the 164 Hz rotor-azimuth ripple is integrated
(docs/deviations.md row 18): while this study was written, a change of the generated C that only
reordered a dot product moved them by up to 25 % (Gamma = 0.1, sigma = 1e-3: approx2 from 1.17 to
1.46, 37.4k to 40.5k steps), while tracking and the W1 metrics changed by less than 1 %. Read the
W2 columns for their order of magnitude and trend.

## Conclusion

{conclusion(by)}
"""
    C.write_text(d / "README.md", text)


def conclusion(by) -> str:
    """Written from the measured numbers (see the table)."""
    g = C.g
    D = by[DEFAULT]
    row = lambda G, s=1e-3: by.get((G, s), {})  # noqa: E731
    low = [by[k] for k in by if k[1] <= 1e-3 and "W1_dist_t42" in by[k]]

    def rng(key, rs=low):
        a, b = g(min(r[key] for r in rs)), g(max(r[key] for r in rs))
        return a if a == b else f"{a} to {b}"
    sig = {s: by.get((1.0, s), {}) for s in sorted({k[1] for k in by if k[0] == 1.0})}
    gam = [row(G) for G in GAMMAS if row(G)]
    most = max(low, key=lambda r: r["W1bar_change"])
    odd_share = D["f2_odd_rms"] / D["f2_rms"]
    floor = D["e1_floor"]
    at_floor = [G for G in GAMMAS if row(G) and row(G)["e1_rms"] < 1.05 * floor]
    e1_list = ", ".join(g(r["e1_rms"]) + " m" for r in gam)
    s1_list = ", ".join(g(r["s1_rms_clean"]) for r in gam)
    g_list = ", ".join(f"{G:g}" for G in GAMMAS)
    s2_list = ", ".join(g(r["s2_rms_clean"]) for r in gam)
    G3, G03, G10 = row(3.0), row(0.3), row(10.0)
    lines = [
        f"- **Gamma sets how much of the hover collective the network takes from the feedback.** At sigma = 1e-3, "
        f"s1 RMS is {s1_list} rad/s for Gamma = {g_list}; the feedback's share of tau1 falls from "
        f"{g(100 * row(GAMMAS[0])['share_fb1'])} % to {g(100 * D['share_fb1'])} % (Gamma = 1) and "
        f"{g(100 * row(GAMMAS[-1])['share_fb1'])} %. e1 RMS is {e1_list}: "
        + (f"from Gamma = {at_floor[0]:g} on it is within 5 % of the floor of {g(floor)} m that the initial error leaves, "
           "so larger gains no longer show in e1. " if at_floor else f"above the floor of {g(floor)} m. ")
        + f"In the yaw channel e2 RMS clean stays at {rng('e2_rms_clean', gam)} rad and s2 RMS is {s2_list} rad/s. "
        f"The price is integration work: {', '.join(g(r['steps']) for r in gam)} steps for the 78 s run.",
        f"- **W1 settles within the paper's 78 s, W2 does not.** Over the whole grid with "
        f"sigma <= 1e-3, ||W1(42) - W1_bar|| / ||W1_bar|| = {rng('W1_dist_t42')} and W1_bar changes by "
        f"{rng('W1bar_change')} from [6, 42] to [42, 78] s ({g(D['W1bar_change'])} at the default, the most at "
        f"Gamma = {most['Gamma']:g}, sigma = {most['sigma']:g}); "
        f"for W2 {rng('W2_dist_t42')} and {rng('W2bar_change')}. For W2 the gain does not change this: the orbit "
        "revisits its points only once or twice in 78 s (q1d has a 62.8 s period, q2d repeats once), and that, not "
        "the gain, limits the partial persistent excitation. **What changed:** with the earlier, 4x narrower "
        "`ranges1`, W1 did not converge either (W1 dist@42 0.17 to 0.21, W1_bar change 0.31 to 0.37).",
        f"- **What W_bar reproduces along the orbit.** The adapting network tracks f1 closely (online error "
        f"{g(100 * D['online1_rel_rms'])} % of RMS f1 at the default) and the stored mean W1_bar reproduces it to "
        f"{g(100 * D['approx1_rel_rms'])} % ({g(100 * min(r['approx1_rel_rms'] for r in low))} to "
        f"{g(100 * max(r['approx1_rel_rms'] for r in low))} % over the grid with sigma <= 1e-3; "
        f"`learned_vs_true.png`: along [42, 78] s W1_bar^T S1 runs from {g(D['wbar1_first'])} to {g(D['wbar1_last'])} "
        f"while f1 stays at {g(D['f1_rms'])}). **What changed:** with the earlier `ranges1` W1_bar missed f1 by 26 % "
        "(18 to 27 % over the grid) and ran from 3.3e-5 to 6.8e-5; the wider lattice varies less along the orbit, so "
        "the time mean is now nearly a fixed map (study `ranges`). "
        f"W2_bar^T S2 is still no better than zero: "
        f"{g(D['approx2_rel_rms'])} of RMS f2 at the default, worse with larger Gamma ({g(G10['approx2_rel_rms'])} "
        f"at Gamma = 10). {g(100 * odd_share)} % of the RMS of f2 along the orbit (its part odd in sin(2 m22_k q3), "
        "from the yaw damping dm22/dq3 q3' q2') cannot be represented by a network that sees the rotor angle only "
        f"through cos(2 m22_k q3); against the representable even part W2_bar still errs by "
        f"{g(D['approx2_rel_even'])} of its RMS. This is a limit of the lattice (docs/deviations.md row 4), "
        "not of the gains; adding sin(2 m22_k q3) as an input would be the remedy (3^10 nodes).",
        f"- **sigma:** up to 1e-3 it is indistinguishable from none (Gamma = 1: s1 RMS {g(sig[0.0]['s1_rms_clean'])} "
        f"rad/s at 0, {g(sig[1e-4]['s1_rms_clean'])} at 1e-4, {g(D['s1_rms_clean'])} at 1e-3; e1 RMS "
        f"{g(sig[0.0]['e1_rms'])} / {g(D['e1_rms'])} m; W1 dist@42 {g(sig[0.0]['W1_dist_t42'])} / "
        f"{g(D['W1_dist_t42'])}); 1e-2 costs some tracking (e1 RMS {g(sig[1e-2]['e1_rms'])} m, "
        f"{g(sig[1e-2]['e1_rms'] / D['e1_rms'])}x; s1 RMS {g(sig[1e-2]['s1_rms_clean'] / D['s1_rms_clean'])}x) and shrinks "
        f"the stored knowledge (||W1_bar|| {g(sig[1e-2]['W1bar_norm'])} against {g(D['W1bar_norm'])}); "
        f"0.1 leaks visibly: e1 RMS {g(sig[0.1]['e1_rms'])} m, W1 dist@42 {g(sig[0.1]['W1_dist_t42'])}, "
        f"W2 dist@42 {g(sig[0.1]['W2_dist_t42'])} (the weights forget within the window).",
        f"- **Chosen: Gamma_i = 1, sigma_i = 1e-3 (the defaults).** Gamma = 1 gets e1 RMS within "
        f"{g(D['e1_rms'] / G10['e1_rms'])}x of Gamma = 10 at {g(D['steps'] / G10['steps'] * 100)} % of its "
        f"integration steps and lets the network carry {g(100 * D['share_net1'])} % of tau1. Gamma = 3 lowers s1 RMS "
        f"to {g(G3['s1_rms_clean'])} rad/s ({g(G3['s1_rms_clean'] / D['s1_rms_clean'])}x) but not e1 RMS "
        f"({g(G3['e1_rms'])} m), for {g(G3['steps'] / D['steps'])}x the steps and {g(G3['approx2_rel_rms'] / D['approx2_rel_rms'])}x "
        f"the error of W2_bar ({g(G3['approx2_rel_rms'])}). Gamma = 0.3 saves {g(100 * (1 - G03['steps'] / D['steps']))} % "
        f"of the steps for {g(G03['e1_rms'] / D['e1_rms'])}x the e1 RMS and {g(G03['s1_rms_clean'] / D['s1_rms_clean'])}x "
        "the s1 RMS. sigma = 1e-3 gives the leakage the boundedness proof needs (eqs. 28-33) with a forgetting time "
        "1 / (Gamma sigma) = 1000 s, far beyond the run, and costs nothing measurable. No value in this grid fixes "
        "the remaining findings (W2 does not converge within 78 s; W2_bar does not reproduce f2 along the orbit).",
    ]
    return "\n".join(lines)


def main():
    C.run_study(NAME, work, cases(), plots, readme,
                {"varied": {"Gamma1=Gamma2 at sigma=1e-3": GAMMAS, "sigma1=sigma2 at Gamma=1": SIGMAS,
                            "corners (Gamma, sigma)": CORNERS},
                 "default": {"Gamma": DEFAULT[0], "sigma": DEFAULT[1]}, "t_final": T_FINAL})


if __name__ == "__main__":
    main()
