"""Study: the robust term f_iU tanh(s_i f_iU / omega_i) that acts outside the networks' domain.

The paper gives neither the bounds f1U, f2U nor the smoothing omega1, omega2. The term is
weighted by (1 - v_i): it matters only where the switching function has handed control
away from the network. Three scenarios, 20 s each:

- ``off``: the networks switched off along the whole run (the q3' range of both lattices
  moved to [-235, -215] rad/s, ten half-widths from the hover speed, so v1 = v2 = 0); tau is
  feedback plus robust term only, which is how the controller runs wherever the state
  leaves the domain. Started on the reference at hover (q = [-0.2, 0, -pi], q' = [0, 0,
  -124.711]) so that no initial transient hides the steady error; 15 s, metrics over
  t >= 3 s. Grid: (f1U, f2U) = scale x the current defaults (2e-3, 1e-3), scale in
  {0.01, 0.1, 1, 10}, times omega1 = omega2 in {1e-9, 1e-8, 1e-7, 1e-6, 1e-5}. These are the
  same absolute points as in the first run of this study, whose scales were relative to the
  earlier defaults (2e-4, 1e-4, omega 1e-6; here scale 0.1 at omega 1e-6).
- ``far``: initial states far outside the domain (q2(0) = +-3 pi, q1(0) = +-1), default
  lattices, for six (scale, omega) pairs: bounded?, when the networks take over for good,
  peak errors.
- ``nominal``: the paper's initial state, same six pairs: does the term change normal runs?

The true f_i along the runs (symbolic model) say which bound the theory needs (f_iU >= |f_i|
where v_i < 1).

    python studies/study_robust.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

NAME = "robust"
T_FINAL = 20.0
_CTRL = C.load_cfg("default").controller
F1U, F2U = _CTRL.f1U, _CTRL.f2U     # the current defaults (scale 1): 2e-3, 1e-3
SCALES = (0.01, 0.1, 1.0, 10.0)
OMEGAS = (1e-9, 1e-8, 1e-7, 1e-6, 1e-5)
DEFAULT = (1.0, _CTRL.omega1)          # (scale, omega) of the current default: (1, 1e-7)
EARLIER = (0.1, 1e-6)                     # the earlier default (2e-4, 1e-4, 1e-6), inert
PAIRS = (DEFAULT, EARLIER, (0.01, 1e-6), (10.0, 1e-6), (0.1, 1e-9))
T_OFF, T_OFF_FROM = 15.0, 3.0
ON_REFERENCE = ["initial.q=[-0.2, 0.0, -3.141592653589793]", "initial.dq=[0.0, 0.0, -124.711]"]
# step budgets (simulation.max_steps_per_s: by time t, ceil(rate t) + 1000 steps)
MAX_STEPS_PER_S = 19_950         # 400,000 by 20 s: 25 x a nominal 20 s run: a stiffer loop is reported as such
MAX_STEPS_PER_S_OFF = 6_600      # 100,000 by 15 s with the networks off: 5.5 x the current default's steps, 57 x the earlier's
MAX_STEPS_OFF = MAX_STEPS_PER_S_OFF * 15 + 1000
OFF_RANGE = "[-235.0, -215.0]"


def _sets(scale, om):
    return [f"controller.f1U={F1U * scale!r}", f"controller.f2U={F2U * scale!r}",
            f"controller.omega1={om!r}", f"controller.omega2={om!r}"]


def off_sets():
    cfg = C.load_cfg("default")
    r1 = [list(p) for p in cfg.network.ranges1]
    r2 = [list(p) for p in cfg.network.ranges2]
    r1[2] = r2[7] = [-235.0, -215.0]
    fmt = lambda rr: "[" + ", ".join(f"[{a!r}, {b!r}]" for a, b in rr) + "]"  # noqa: E731
    return [f"network.ranges1={fmt(r1)}", f"network.ranges2={fmt(r2)}"]


def cases():
    out = [("off", s, om, "paper") for s in SCALES for om in OMEGAS]
    out += [("far", s, om, name) for (s, om) in PAIRS for name in C.FAR_STARTS]
    out += [("nominal", s, om, "paper") for (s, om) in PAIRS]
    return out


def work(case):
    kind, scale, om, start = case
    sets = _sets(scale, om) + [f"simulation.max_steps_per_s={MAX_STEPS_PER_S_OFF if kind == 'off' else MAX_STEPS_PER_S}"]
    if kind == "off":
        sets += off_sets() + ON_REFERENCE
    if start != "paper":
        sets.append(C.q_set(C.FAR_STARTS[start]))
    cfg = C.load_cfg("default", sets)
    tf, t_from = (T_OFF, T_OFF_FROM) if kind == "off" else (T_FINAL, C.T_STEADY)
    res = C.run(cfg, tf)
    out = {"kind": kind, "scale": scale, "f1U": F1U * scale, "f2U": F2U * scale, "omega": om, "start": start,
           "reason": res.reason}
    out |= C.tracking(res, t_from) | {f"far_{k}": v for k, v in C.far_metrics(res, t_from).items()}
    out["robust_gain1"] = (F1U * scale) ** 2 / om   # slope of the robust term at s = 0
    out["robust_gain2"] = (F2U * scale) ** 2 / om
    if (scale, om) == DEFAULT and res.t.size > 2:
        f1, f2 = C.true_f(res)
        ok = np.isfinite(f1) & np.isfinite(f2)
        for i, f in ((1, f1), (2, f2)):
            out_dom = (res.sig(f"v{i}") < 1 - 1e-12) & ok
            steady = C.steady_mask(res.t, t_from, C.S_CLEAN_S) & ok
            out |= {f"f{i}_max_outside": float(np.max(np.abs(f[out_dom]))) if out_dom.any() else None,
                    f"f{i}_p95_outside": float(np.percentile(np.abs(f[out_dom]), 95)) if out_dom.any() else None,
                    f"f{i}_max_steady": float(np.max(np.abs(f[steady]))) if steady.any() else None}
        if kind == "far":
            tt, v1, v2, e1, e2 = C.thin(res.t, res.sig("v1"), res.sig("v2"), res.sig("e1"), res.sig("e2"))
            out["series"] = {"t": tt, "v1": v1, "v2": v2, "e1": e1, "e2": e2}
    return out


def plots(rows, d):
    off = {(r["scale"], r["omega"]): r for r in rows if r["kind"] == "off"}
    fig, ax = C.figure(1, 2, figsize=(11, 4))
    for sc in SCALES:
        for i, key in enumerate(("e1_rms", "s2_rms_clean")):
            xs = [om for om in OMEGAS if key in off.get((sc, om), {})]
            ax[i].loglog(xs, [off[(sc, om)][key] for om in xs], "o-", label=f"f_iU = {sc:g} x default")
    ax[0].set(xlabel="omega", ylabel="e1 RMS t>=3 (m)", title="networks off, start on the reference: e1")
    ax[1].set(xlabel="omega", ylabel="s2 RMS t>=3, clean (rad/s)", title="networks off: s2")
    for a in ax:
        a.axvline(DEFAULT[1], color="0.6", ls=":")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    C.savefig(fig, d / "off_domain_errors.png")
    far = [r for r in rows if r["kind"] == "far" and "series" in r]
    if far:
        fig, ax = C.figure(2, 2, figsize=(12, 7), sharex=True)
        for r in far:
            s = r["series"]
            ax[0, 0].plot(s["t"], s["v1"], label=r["start"])
            ax[0, 1].plot(s["t"], s["v2"], label=r["start"])
            ax[1, 0].semilogy(s["t"], np.maximum(np.abs(s["e1"]), 1e-12), label=r["start"])
            ax[1, 1].semilogy(s["t"], np.maximum(np.abs(s["e2"]), 1e-12), label=r["start"])
        ax[0, 0].set(ylabel="v1", title="far initial states, default f_iU, omega_i")
        ax[0, 1].set(ylabel="v2")
        ax[1, 0].set(ylabel="|e1| (m)", xlabel="t (s)")
        ax[1, 1].set(ylabel="|e2| (rad)", xlabel="t (s)")
        for a in ax.ravel():
            a.legend(fontsize=8)
        C.savefig(fig, d / "far_starts.png")


def readme(rows, wall, d):
    off = {(r["scale"], r["omega"]): r for r in rows if r["kind"] == "off"}
    far = {(r["scale"], r["omega"], r["start"]): r for r in rows if r["kind"] == "far"}
    nom = {(r["scale"], r["omega"]): r for r in rows if r["kind"] == "nominal"}
    t_off = C.table(["f_iU scale", "f1U", "f2U", "omega", "gain1 = f1U^2/omega", "status", "steps", "e1 RMS",
                     "e2 RMS clean", "s1 RMS", "s2 RMS", "robust share 1", "robust share 2", "note"],
                    [[r["scale"], r["f1U"], r["f2U"], r["omega"], r["robust_gain1"], r["status"], r["steps"],
                      r.get("e1_rms"), r.get("e2_rms_clean"), r.get("s1_rms_clean"), r.get("s2_rms_clean"),
                      r.get("share_rob1"), r.get("share_rob2"),
                      "" if r["status"] == "ok" else f"step budget {MAX_STEPS_OFF:,} exhausted (stiff)"]
                     for r in (off[k] for k in sorted(off))])
    t_far = C.table(["f_iU scale", "omega", "start", "bounded", "steps", "t_in1 (s)", "t_in2 (s)", "max|e1|",
                     "max|e2|", "e1 RMS [10,20]", "e2 RMS [10,20]", "q3' range (rad/s)", "note"],
                    [[r["scale"], r["omega"], r["start"], r["far_bounded"], r["steps"], r.get("far_t_in1"),
                      r.get("far_t_in2"), r.get("far_e1_max"), r.get("far_e2_max"), r.get("far_e1_rms_late"),
                      r.get("far_e2_rms_late"), f"[{r['far_dq3_range'][0]:.1f}, {r['far_dq3_range'][1]:.1f}]", r.get("reason") or ""]
                     for r in (far[k] for k in sorted(far))])
    t_nom = C.table(["f_iU scale", "omega", "status", "steps", "e1 RMS", "e2 RMS clean", "s1 RMS", "s2 RMS"],
                    [[r["scale"], r["omega"], r["status"], r["steps"], r.get("e1_rms"), r.get("e2_rms_clean"),
                      r.get("s1_rms_clean"), r.get("s2_rms_clean")] for r in (nom[k] for k in sorted(nom))])
    fmax = []
    for r in rows:
        if (r["scale"], r["omega"]) == DEFAULT and "f1_max_outside" in r:
            fmax.append([r["kind"], r["start"], r.get("f1_max_outside"), r.get("f1_p95_outside"),
                         r.get("f1_max_steady"), r.get("f2_max_outside"), r.get("f2_p95_outside"),
                         r.get("f2_max_steady")])
    t_f = C.table(["scenario", "start", "max|f1| (v1<1)", "p95 |f1| (v1<1)", "max|f1| t>=10", "max|f2| (v2<1)",
                   "p95 |f2| (v2<1)", "max|f2| t>=10"], fmax)
    g = C.g
    text = f"""# Study: robust term bounds f_iU and smoothing omega_i

Rerun: `python studies/study_robust.py` (about {wall:.0f} s on 2 cores).

**What was varied.** (f1U, f2U) = scale x ({g(F1U)}, {g(F2U)}), the current defaults (scale 1,
omega = {g(DEFAULT[1])}), and omega1 = omega2. The grid holds the same absolute points as the first
run of this study (2026-12-13, before the defaults changed), whose scale 1 was the earlier
default (2e-4, 1e-4) at omega = 1e-6; that point is scale {g(EARLIER[0])}, omega {g(EARLIER[1])} here. The
earlier run's recommendation (2e-3, 1e-3, 1e-7) is the current default.
The term `(1 - v_i) f_iU tanh(s_i f_iU / omega_i)` only acts where the switching
function v_i < 1; near s = 0 it is a gain f_iU^2 / omega_i added to k_i = 1, beyond
|s_i| ~ omega_i / f_iU it saturates at f_iU. Each run lasts {T_FINAL:g} s.
Metrics as in `studies/_common.py` (t >= 10 s; `clean` leaves out the reference jumps);
`robust share i` = RMS of the robust term over RMS(tau_i); `t_in i` = time after which
v_i = 1 for good.

## 1. Networks off: feedback plus robust term only (the controller outside the domain)

Started on the reference at hover, {T_OFF:g} s, metrics over t >= {T_OFF_FROM:g} s. Without any
robust term the feedback alone leaves s1 = f1 / k1, i.e. e1 = 4.59e-5 m (the hover collective).

{t_off}

## 2. Far initial states (default lattices)

{t_far}

## 3. The paper's initial state (does the term touch a normal run?)

{t_nom}

## 4. The true unknown functions along these runs (default f_iU, omega_i)

The theory (eqs. 16-17) needs f_iU >= |f_i| wherever v_i < 1.

{t_f}

Figures: `off_domain_errors.png` (networks off: e1 and s2 against omega for each bound),
`far_starts.png` (v_i and |e_i| from the four far initial states, default values).

## Conclusion

{conclusion(off, far, nom, rows)}
"""
    C.write_text(d / "README.md", text)


def conclusion(off, far, nom, rows) -> str:
    g = C.g
    D, E = off[DEFAULT], off[EARLIER]
    lo = [off[(SCALES[0], om)] for om in OMEGAS if "e1_rms" in off.get((SCALES[0], om), {})]
    none = off.get((SCALES[0], OMEGAS[-1]), {})      # slope 4e-5: as good as no robust term
    stiff = [r for r in off.values() if r["status"] != "ok"]
    steep = off.get((1.0, 1e-8), {})
    fars = list(far.values())
    fr = [far[k] for k in far if (k[0], k[1]) == DEFAULT]
    t1 = max(r["far_t_in1"] for r in fr if r["start"].startswith("q1"))
    t2 = max(r["far_t_in2"] for r in fr if r["start"].startswith("q2"))
    ok_fars = [r for r in fars if r["far_bounded"]]

    def spread(key):
        """Largest relative spread of a metric between pairs, for the same start."""
        out = 0.0
        for st in C.FAR_STARTS:
            v = [r[key] for r in ok_fars if r["start"] == st and r.get(key) not in (None, 0.0)]
            if len(v) > 1 and np.all(np.isfinite(v)):
                out = max(out, (max(v) - min(v)) / min(v))
        return out
    nom_e1 = [r.get("e1_rms") for r in nom.values()]
    fm = [r for r in rows if (r["scale"], r["omega"]) == DEFAULT and r["kind"] == "far" and r.get("f2_p95_outside")]
    on = [r for r in rows if (r["scale"], r["omega"]) == DEFAULT and r["kind"] != "off" and r.get("f1_max_steady")]
    f1s, f2s = max(r["f1_max_steady"] for r in on), max(r["f2_max_steady"] for r in on)
    slope40 = [r for r in off.values() if abs(r["robust_gain1"] - 40) < 1e-6 and r["status"] == "ok"]
    cheap = min(slope40, key=lambda r: r["steps"])
    pair_steps = [(nom[DEFAULT]["steps"] / nom[EARLIER]["steps"])] + [
        far[(*DEFAULT, st)]["steps"] / far[(*EARLIER, st)]["steps"] for st in C.FAR_STARTS]
    return f"""- **Far initial states: the robust term does not decide stability.** {len(ok_fars)} of the
  {len(fars)} far-start runs stay bounded; with the default values the networks take
  over for good after at most {g(t1)} s (network 1, q1 starts) and {g(t2)} s (network 2, q2 starts). For
  the same start, the {len(PAIRS)} (f_iU, omega) pairs differ by at most {g(100 * spread('far_t_in1'))} % /
  {g(100 * spread('far_t_in2'))} % in the takeover times of network 1 / 2, {g(100 * spread('far_e1_max'))} % /
  {g(100 * spread('far_e2_max'))} % in the peak errors and {g(100 * spread('far_e1_rms_late'))} % /
  {g(100 * spread('far_s2_rms_late'))} % in e1 / s2 RMS over [10, 20] s: far from the reference |s2| starts
  at up to {g(max(r['far_e2_max'] for r in fars))} and the feedback k_i s_i dominates a term bounded by
  f_iU <= {g(F1U * max(s for s, _ in PAIRS))}. In the paper's run the term is equally irrelevant (e1 RMS
  {g(min(nom_e1))} to {g(max(nom_e1))} m over the pairs, at the floor of {g(nom[DEFAULT]['e1_floor'])} m that the
  initial error leaves over [10, 20] s).
- **Where it does matter, outside the domain near the reference, the current default acts.**
  With the networks off, the default (f1U, f2U, omega) = ({g(F1U)}, {g(F2U)}, {g(DEFAULT[1])}) has
  a slope f_iU^2 / omega of {g(D['robust_gain1'])} and {g(D['robust_gain2'])} at s = 0. It supplies
  {g(100 * D['share_rob1'])} % and {g(100 * D['share_rob2'])} % of tau and leaves e1 RMS = {g(D['e1_rms'])} m and
  s2 RMS = {g(D['s2_rms_clean'])} rad/s, for {g(D['steps'])} steps in {T_OFF:g} s.
- **What changed: the earlier default was inert.** ({g(F1U * EARLIER[0])}, {g(F2U * EARLIER[0])},
  {g(EARLIER[1])}) has slopes {g(E['robust_gain1'])} and {g(E['robust_gain2'])}, far below k_i = 1. It
  supplied {g(100 * E['share_rob1'])} % of tau1 and left e1 RMS = {g(E['e1_rms'])} m, hardly better than the
  {g(none.get('e1_rms'))} m of an absent term (the hover collective f1 = 4.59e-5 divided by k1). The current
  default cuts e1 RMS {g(E['e1_rms'] / D['e1_rms'])}x and s2 RMS {g(E['s2_rms_clean'] / D['s2_rms_clean'])}x
  against it, for {g(D['steps'] / E['steps'])}x the integration steps while the networks are off
  ({g(D['steps'])} against {g(E['steps'])} in {T_OFF:g} s). In the far-start and paper runs it costs
  nothing (steps {g(min(pair_steps))} to {g(max(pair_steps))}x the earlier default's, same errors).
- The bound must exceed |f_i| there: at scale {g(SCALES[0])} (f1U = {g(F1U * SCALES[0])} < |f1| = 4.6e-5) the
  term saturates below the hover collective and e1 RMS cannot drop below {g(min(r['e1_rms'] for r in lo))} m at
  any omega. Above it the slope sets the residual: e1 RMS is close to |f1| / (k1 + f1U^2 / omega),
  e.g. {', '.join(g(r['e1_rms']) for r in slope40)} m for the {len(slope40)} settings with slope 40
  (4.6e-5 / 41 = 1.1e-6).
- **Steeper settings buy little more at a high price:** omega = 1e-8 with the same bounds reaches
  e1 RMS {g(steep.get('e1_rms'))} m with {g(steep.get('steps'))} steps ({g(steep.get('steps', float('nan')) / D['steps'])}x
  the default's); {len(stiff)} of the steepest settings
  ({', '.join(f'scale {r["scale"]:g} / omega {r["omega"]:g}' for r in stiff) or 'none'}) exhaust the
  budget of {MAX_STEPS_OFF:,} steps in {T_OFF:g} s (a stiff relay, not an instability of the loop).
  At the default's slope, larger bounds with a larger omega are cheaper: scale {g(cheap['scale'])}, omega
  {g(cheap['omega'])} reaches e1 RMS {g(cheap['e1_rms'])} m with {g(cheap['steps'])} steps
  ({g(cheap['steps'] / D['steps'])}x the default's), presumably because its tanh stays linear over a wider band of s
  (omega / f1U = {g(cheap['omega'] / cheap['f1U'])} against {g(DEFAULT[1] / F1U)}). That setting was not run from
  the far starts; it is a possible refinement, not a measured need.
- The theory's condition f_iU >= |f_i| wherever v_i < 1 cannot be met by any practical bound:
  along the far starts the true f2 reaches {g(max(r['f2_max_outside'] for r in fm))} momentarily (95th
  percentile up to {g(max(r['f2_p95_outside'] for r in fm))}), because f_i contains the s_i-dependent terms of
  eqs. 20 and 39; stability there comes from the feedback, as measured. The default bounds cover the
  |f1| <= {g(f1s)} and |f2| <= {g(f2s)} of t >= 10 s (paper and far-start runs) by factors of about
  {F1U / f1s:.0f} and {F2U / f2s:.0f}.
"""


def main():
    C.run_study(NAME, work, cases(), plots, readme,
                {"t_final": T_FINAL,
                 "varied": {f"scale of (f1U, f2U) = ({F1U!r}, {F2U!r})": SCALES, "omega1=omega2": OMEGAS,
                            "pairs for far/nominal": PAIRS},
                 "default": {"f1U": F1U, "f2U": F2U, "omega": DEFAULT[1]},
                 "earlier_default": {"f1U": F1U * EARLIER[0], "f2U": F2U * EARLIER[0], "omega": EARLIER[1]},
                 "off_domain_ranges": OFF_RANGE, "far_starts": C.FAR_STARTS})


if __name__ == "__main__":
    main()
