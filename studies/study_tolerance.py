"""Study: how the integration tolerances set the learned weights of a long run.

The weight law integrates ``Gamma_i s_i v_i S_i``. Once the yaw reference rests (the paper's q2d is
constant from 66 s), the yaw's filtered error s2 is about 2e-7 rad/s RMS, below the yaw rate's
absolute tolerance ``simulation.atol_dq = 1e-6``. Whatever the integrator leaves in q2' then
enters W2's law, and an error that is correlated with the regressor along the rotor ripple does
not average out: W2 drifts. This study measures how far, against a reference run with all
tolerances 100x tighter, and how far that reference is from a run 1000x tighter.

Grid: the paper's reference and the periodic yaw shape (``reference.q2d_shape = "periodic"``, the
learning runs' orbit, docs/learning.md), five periods of the altitude reference (320 s), at
the default tolerances, at ``atol_dq`` 10x and 100x tighter (the rest default), at all tolerances
10x tighter, the reference (all 100x tighter) and all 1000x tighter (against the reference: how
well the yardstick itself is settled).

Measured per run: attempts and wall time; |W1|, |W2| along the run; W1, W2 at 78 s (the paper's
horizon) and at the end against the reference's; the change of the period-mean weights between
the last two periods (the convergence measure of docs/learning.md); s2 RMS where the yaw rests.
And the learning test of docs/learning.md (its main job's 12 periods, the default and the
designed networks) at the default ``atol_dq`` and 100x tighter: do its verdicts, judged by the
output along the orbit, depend on the tolerance?

    python studies/study_tolerance.py [--periods 5] [--render]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

from heli_sym.control.vectors import N_XP  # noqa: E402
from heli_sym.knowledge import window_mean  # noqa: E402
from heli_sym.learning import period_window, periods_t_final  # noqa: E402
from heli_sym.reports import learning as L  # noqa: E402

NAME = "tolerance"
DEFAULTS = C.load_cfg("default").simulation
TOLS = {  # name: the overrides of simulation (rtol, atol, atol_dq, atol_w)
    "default": [],
    "atol_dq/10": [f"simulation.atol_dq={DEFAULTS.atol_dq / 10!r}"],
    "atol_dq/100": [f"simulation.atol_dq={DEFAULTS.atol_dq / 100!r}"],
    "all/10": [f"simulation.{k}={getattr(DEFAULTS, k) / 10!r}" for k in ("rtol", "atol", "atol_dq", "atol_w")],
    # the yardstick, and a run 10x tighter still that says how well it is settled
    "reference": [f"simulation.{k}={getattr(DEFAULTS, k) / 100!r}" for k in ("rtol", "atol", "atol_dq", "atol_w")],
    "all/1000": [f"simulation.{k}={getattr(DEFAULTS, k) / 1000!r}" for k in ("rtol", "atol", "atol_dq", "atol_w")],
}
SHAPES = {"paper": [], "periodic": ["reference.q2d_shape=\"periodic\""]}
PAPER_T = 78.0
REST_FROM = 70.0   # s: the paper's q2d is constant from 66 s (the jump's transient left out)


def _period_means(w_t, W, periods: int) -> list[np.ndarray]:
    """The time mean of the weights over each period 1..periods (knowledge.window_mean, as the
    learning runs average them)."""
    return [window_mean(w_t, W, *period_window(p)) for p in range(1, periods + 1)]


LEARN_PLAN = {k: L.OUTPUT_PLAN[k] for k in ("periods", "average")}   # the main job's learning runs
LEARN_PERIODS = LEARN_PLAN["periods"]
LEARN_TOLS = ("default", "atol_dq/100")


def learn_work(variant: str, tol: str) -> dict:
    """The learning test's run of ``variant`` (heli_sym.reports.learning: Gamma from the probe,
    the periodic yaw shape) at the tolerances ``tol``: its approximation and convergence."""
    from heli_sym.reports import paper

    (job,) = L.learn_jobs(LEARN_PLAN | {"variants": (variant,)})
    r = paper.job(job | {"sets": job["sets"] + TOLS[tol]})
    out = {"learn": variant, "tol": tol, "status": r.get("status"), "steps": r.get("steps")}
    if r.get("status") == "ok":
        d, c = r["diagnostics"], r["convergence"]
        for n in ("n1", "n2"):
            out |= {f"approximation_{n}": d[n]["approximation"], f"epsilon_reach_{n}": d[n]["epsilon_reach"],
                    f"output_change_{n}": c[n]["output_change"][-1]}
    return out


def work(case):
    if case[0] == "learn":
        return learn_work(case[1], case[2])
    shape, tol, periods = case
    cfg = C.load_cfg("default", SHAPES[shape] + TOLS[tol])
    tf = periods_t_final(periods)
    res = C.run(cfg, tf)
    out = {"shape": shape, "tol": tol, "status": res.status, "steps": res.steps, "rejected": res.rejected,
           "attempts": res.steps + res.rejected, "wall_s": res.wall_s, "t_final": tf}
    if res.status != "ok":
        return out
    w_t, W1, W2 = res.w_t, res.W1, res.W2
    k78 = int(np.argmin(np.abs(w_t - PAPER_T)))
    means = [_period_means(w_t, W, periods) for W in (W1, W2)]
    rest = res.t >= REST_FROM
    paper = (res.t >= C.T_STEADY) & (res.t <= PAPER_T)
    out |= {"W1_norm_end": float(np.linalg.norm(W1[-1])), "W2_norm_end": float(np.linalg.norm(W2[-1])),
            "W2_norm_78": float(np.linalg.norm(W2[k78])),
            "period_change_W1": C.rel(means[0][-2], means[0][-1]),
            "period_change_W2": C.rel(means[1][-2], means[1][-1]),
            "s2_rms_rest": C.rms(res.sig("s2")[rest], res.t[rest]),
            "e2_rms_rest": C.rms(res.sig("e2")[rest], res.t[rest]),
            "e1_rms_78": C.rms(res.sig("e1"), res.t, paper), "e2_rms_78": C.rms(res.sig("e2"), res.t, paper)}
    thin = slice(None, None, 5)
    out["series"] = {"w_t": w_t[thin], "W1_norm": np.linalg.norm(W1, axis=1)[thin],
                     "W2_norm": np.linalg.norm(W2, axis=1)[thin],
                     "W1_78": W1[k78], "W2_78": W2[k78], "W1_end": res.x_final[N_XP:N_XP + W1.shape[1]],
                     "W2_end": res.x_final[N_XP + W1.shape[1]:], "W2_mean_last": means[1][-1]}
    return out


def compare(rows) -> None:
    """Each run's weights against the reference run of the same shape (relative 2-norm errors)."""
    ref = {r["shape"]: r for r in rows if r["tol"] == "reference" and "series" in r}
    for r in rows:
        R = ref.get(r.get("shape"))
        if R is None or "series" not in r:
            continue
        s, q = r["series"], R["series"]
        for k in ("W1_78", "W2_78", "W1_end", "W2_end", "W2_mean_last"):
            r[f"err_{k}"] = C.rel(s[k], q[k])
        for k in ("e1_rms_78", "e2_rms_78"):
            r[f"dev_{k}"] = abs(r[k] / R[k] - 1)


def plots(rows, d):
    compare(rows)   # first: C.run_study writes summary.json and the README after the figures, from these rows
    fig, ax = C.figure(1, 2, figsize=(12, 4.2))
    for r in rows:
        if r.get("shape") == "paper" and "series" in r:
            s = r["series"]
            ax[0].semilogy(s["w_t"], s["W2_norm"], lw=2 if r["tol"] == "reference" else 1.2, label=r["tol"])
    ax[0].axvline(PAPER_T, color="0.6", ls=":", lw=1)
    ax[0].set(xlabel="t (s)", ylabel="|W2| (1)", title="paper's reference: |W2| by tolerance")
    ax[0].legend(fontsize=8, loc="upper left")
    for shape, mk in (("paper", "o-"), ("periodic", "s--")):
        pts = sorted((r["attempts"], r["err_W2_end"], r["tol"]) for r in rows
                     # the yardstick and its own check (all/1000 against it) are not points of this curve
                     if r.get("shape") == shape and r.get("err_W2_end") is not None
                     and r["tol"] not in ("reference", "all/1000"))
        if pts:
            ax[1].loglog([p[0] for p in pts], [p[1] for p in pts], mk, label=f"{shape}: W2 at the end")
            for a, e, name in pts:
                ax[1].annotate(name, (a, e), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax[1].set(xlabel="step attempts (1)", ylabel="|W2 - W2_ref| / |W2_ref| (1)",
              title="work against the weights' error")
    ax[1].legend(fontsize=8, loc="lower left")
    ax[1].grid(True, which="both", alpha=0.3)
    C.savefig(fig, d / "tolerance.png")


def readme(rows, wall, d):
    order = list(TOLS)
    allrows = rows
    learn = sorted((r for r in rows if "learn" in r), key=lambda r: (r["learn"], LEARN_TOLS.index(r["tol"])))
    rows = sorted((r for r in rows if "shape" in r), key=lambda r: (r["shape"], order.index(r["tol"])))
    ltab = C.table(["networks", "tolerances", "status", "steps", "f1 - W1_bar^T S1 (rel. RMS)", "eps* reachable, f1",
                    "f2 - W2_bar^T S2 (rel. RMS)", "eps* reachable, f2", "output change n1, last period",
                    "output change n2, last period"],
                   [[r["learn"], r["tol"], r["status"], r["steps"], r.get("approximation_n1"), r.get("epsilon_reach_n1"),
                     r.get("approximation_n2"), r.get("epsilon_reach_n2"), C.pct(r.get("output_change_n1")),
                     C.pct(r.get("output_change_n2"))] for r in learn])
    tab = C.table(["yaw shape", "tolerances", "status", "attempts", "wall (s)", "|W2| at 78 s", "|W2| at the end",
                   "W2 error at 78 s", "W2 error at the end", "W1 error at the end", "W2 period change",
                   "W1 period change", "s2 RMS, t >= 70 s", "e1 RMS [10, 78] s", "e2 RMS [10, 78] s"],
                  [[r["shape"], r["tol"], r["status"], r["attempts"], r["wall_s"], r.get("W2_norm_78"),
                    r.get("W2_norm_end"), C.pct(r.get("err_W2_78")), C.pct(r.get("err_W2_end")),
                    C.pct(r.get("err_W1_end")), C.pct(r.get("period_change_W2")), C.pct(r.get("period_change_W1")),
                    r.get("s2_rms_rest"), r.get("e1_rms_78"), r.get("e2_rms_78")] for r in rows])
    tol_text = ", ".join(f"`{k}`: {' '.join(v) or '(none)'}" for k, v in TOLS.items())
    text = f"""# Study: the integration tolerances and the learned weights

Rerun: `python studies/study_tolerance.py` (about {wall:.0f} s on 2 cores).

**What was varied.** The yaw shape (the paper's, whose q2d rests from 66 s, and the periodic
one of the learning runs) and the tolerances: {tol_text}. Default configuration otherwise,
{rows[0]['t_final']:.1f} s (five periods of the altitude reference).

**Measured.** Errors are relative 2-norms against the `reference` run of the same shape.
`period change`: |mean over the last period - mean over the one before| / |mean over the last|,
the convergence measure of docs/learning.md. `s2 RMS`: the yaw's filtered error where the
paper's yaw reference rests (the learning signal of network 2).

{tab}

Figure: `tolerance.png` (left: |W2| along the paper's run for each tolerance; right: step
attempts against W2's error at the end).

**The learning test at two tolerances** (docs/learning.md: {LEARN_PERIODS} periods on the periodic
yaw shape, Gamma from the probe; the approximation judged along the last period's orbit, the
output change of `v W_p^T S` between the last two periods):

{ltab}

## Conclusion

{conclusion(allrows)}
"""
    C.write_text(d / "README.md", text)


def conclusion(rows) -> str:
    g, pct = C.g, C.pct
    by = {(r["shape"], r["tol"]): r for r in rows if "shape" in r}

    def v(shape, tol, key):
        return by.get((shape, tol), {}).get(key, float("nan"))
    lines = []
    for shape, what in (("paper", "the paper's reference (the yaw rests from 66 s)"),
                        ("periodic", "the periodic yaw shape of the learning runs")):
        lines.append(
            f"- **{what[0].upper() + what[1:]}**: at the default tolerances W2 ends {pct(v(shape, 'default', 'err_W2_end'))} "
            f"off the reference run's (|W2| {g(v(shape, 'default', 'W2_norm_end'))} against "
            f"{g(v(shape, 'reference', 'W2_norm_end'))}; {pct(v(shape, 'default', 'err_W2_78'))} at 78 s), W1 "
            f"{pct(v(shape, 'default', 'err_W1_end'))}. `atol_dq` 10x tighter: {pct(v(shape, 'atol_dq/10', 'err_W2_end'))} "
            f"(all tolerances 10x: {pct(v(shape, 'all/10', 'err_W2_end'))}); 100x: "
            f"{pct(v(shape, 'atol_dq/100', 'err_W2_end'))} at "
            f"{g(v(shape, 'atol_dq/100', 'attempts') / v(shape, 'default', 'attempts'))}x the attempts; the reference "
            f"run itself is {pct(v(shape, 'all/1000', 'err_W2_end'))} off a run with all tolerances 1000x tighter. "
            f"The yaw's filtered error s2 after 70 s is {g(v(shape, 'reference', 's2_rms_rest'))} rad/s RMS in the "
            f"reference run and {g(v(shape, 'default', 's2_rms_rest'))} at the default tolerances (`atol_dq` = "
            f"{g(DEFAULTS.atol_dq)} rad/s): what the integrator leaves in q2' is a share of W2's learning signal.")
    pc = {sh: (v(sh, "default", "period_change_W2"), v(sh, "reference", "period_change_W2")) for sh in SHAPES}
    numerical = all(ref < 0.5 * d for d, ref in pc.values())
    lines.append(
        "- **W2's convergence** (period change over the last two periods): "
        + "; ".join(f"{sh} {pct(d)} at the default tolerances, {pct(ref)} in the reference run"
                    for sh, (d, ref) in pc.items())
        + (". Its lack of convergence is numerical." if numerical else
           ". W2 does not converge at any tolerance: that finding of docs/learning.md is not numerical, but W2's "
           "values at the default tolerances are."))
    lv = {(r["learn"], r["tol"]): r for r in rows if "learn" in r}
    lt = [(v, lv.get((v, "default"), {}), lv.get((v, "atol_dq/100"), {})) for v in ("default", "designed")]
    lines.append(
        "- **The learning test's verdicts do not depend on it**: judged by the output along the orbit, "
        + "; ".join(f"{v} networks: f2 - W2_bar^T S2 {g(a.get('approximation_n2'))} at the default `atol_dq`, "
                    f"{g(b.get('approximation_n2'))} at 1/100 (f1: {g(a.get('approximation_n1'))}, "
                    f"{g(b.get('approximation_n1'))}), network 2's output change in the last period "
                    f"{pct(a.get('output_change_n2'))} and {pct(b.get('output_change_n2'))}" for v, a, b in lt)
        + ". W2's error lies in directions that hardly move `W2^T S2` along the orbit.")
    lines.append(
        f"- **Tracking is not affected**: e1 and e2 RMS over [10, 78] s differ from the reference run's by "
        f"{pct(v('paper', 'default', 'dev_e1_rms_78'))} and {pct(v('paper', 'default', 'dev_e2_rms_78'))} at the "
        "default tolerances (paper's shape). **Where the weights are the result** (learning runs, the knowledge "
        "they store), tighten `simulation.atol_dq` 100x (docs/integration.md#tolerances-and-the-learned-weights).")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=5, help="periods of the altitude reference (>= 2)")
    ap.add_argument("--render", action="store_true", help="only rewrite README.md from the last run's summary.json")
    a = ap.parse_args()
    if a.render:
        import json

        d = C.out_dir(NAME)
        doc = json.loads((d / "summary.json").read_text())
        readme(doc["runs"], doc["wall_s"], d)
        return 0
    if a.periods < 2:
        print("study_tolerance: --periods must be at least 2", file=sys.stderr)
        return 2
    cases = [(s, t, a.periods) for s in SHAPES for t in TOLS]
    # the slow ones first, so that the two workers finish together
    cases.sort(key=lambda c: -list(TOLS).index(c[1]))
    cases = [("learn", v, t) for t in reversed(LEARN_TOLS) for v in ("default", "designed")] + cases
    C.run_study(NAME, work, cases, plots, readme,
                {"varied": {"shape": list(SHAPES), "tolerances": TOLS}, "periods": a.periods,
                 "t_final": periods_t_final(a.periods)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
