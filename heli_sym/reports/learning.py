"""The reproduction's section "Deterministic learning, tested as the theory states it"
(docs/learning.md): its plan (learning runs of N periods per variant, then the comparison of
four controllers over a grid of gains), the jobs a worker runs, the ``dl`` block of claims.json,
its figures and its text. ``studies/study_dl.py`` runs the same jobs on a wider grid.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..config import load_config
from ..learning import (CONTROLLERS, OUTPUT_SETTLED, PE_LEVEL, PERIOD, REPORT_PERIODS, compare_one, diagnose,
                        learn_periods, pick_periods)
from .figures import figure_legend, new_figure, unit_scale

# The variants (named configurations): the paper's networks, with both phase embeddings, and
# a network designed as the deterministic-learning literature designs one.
VARIANTS = {"default": "the paper's networks (3^7 and 3^9 nodes)",
            "sincos": "the paper's networks, network 2 with cos_psi and sin_psi (3^10 nodes)",
            "designed": "designed along the orbit: q1d, q1d', cos_psi, sin_psi (225 nodes; network 2 also q2d, 675)"}
# Runs that isolate the network: start on the reference (no initial transient) and use the
# smoothed reference (the printed one jumps by 0.0032 rad, which dominates e2 for every controller).
ON_REF = ["initial.q=[-0.2, 0.0, -3.141592653589793]", "initial.dq=[0.0, 0.0, -124.711]", 'reference.variant="smoothed"']
# The learning test's setup: on the reference at hover, and the periodic yaw shape, so that both
# networks see a recurrent orbit (the paper's q2d is zero from 66 s; docs/learning.md).
DL_SETUP = ON_REF + ['reference.q2d_shape="periodic"']
SIMILAR = ["reference.q2d_scale=0.8", "reference.q1d_phase=0.7853981633974483"]
TARGET_TAU = PERIOD / 4      # s: Gamma makes the last direction above 1e-3 converge within a quarter period
SIGMA_SHARE = 0.01           # sigma at 1 % of that direction's excitation lambda / k
ADAPT_LIMIT = 100.0          # Gamma at most this (the weights' fastest mode Gamma lambda_max / k stays moderate)
# the main job's plan (within its 5 minutes on 2 cores; studies/study_dl.py runs 20 periods and the wide grid);
# "skip" leaves out the comparison cells of a variant at a gain (sincos at k = 1: 2 minutes of the budget)
OUTPUT_PLAN = {"periods": 12, "average": 2, "compare_periods": 5, "gains": (1.0, 0.01), "gamma_factors": (1.0,),
               "trajectories": ("same",), "variants": tuple(VARIANTS), "skip": (("sincos", 1.0),)}
# the smoke test's plan (the tests): Gamma capped at 1, where the designed networks take a quarter of the steps
QUICK_PLAN = {"periods": 2, "average": 1, "compare_periods": 1, "gains": (1.0,), "gamma_factors": (1.0,),
              "trajectories": ("same",), "variants": ("designed",), "probe_periods": 1, "adapt_limit": 1.0}
APPROX_REACH = 10.0          # "approximation holds": ||f - W_bar^T S|| within 10 eps*
BETTER = 0.05                # a controller is better where its RMS is more than 5 % lower


def gain_sets(k: float) -> list[str]:
    """The overrides of a run at feedback gain k1 = k2 = k (Remark 3's bound on k relaxed)."""
    return [f"controller.k1={k!r}", f"controller.k2={k!r}", "controller.remark3_strict=false"]


def _sig2(x: float) -> float:
    return float(f"{x:.2g}")


def choose_adaptation(diag: dict, cfg, limit: float = ADAPT_LIMIT) -> dict:
    """Gamma_i and sigma_i from the measured spectrum of Psi_i (docs/learning.md#gains-chosen-from-the-spectrum): the
    last direction above 1e-3 of the largest converges in ``TARGET_TAU`` (at most
    ``ADAPT_LIMIT``), and sigma is ``SIGMA_SHARE`` of its excitation (at most the configured)."""
    out = {}
    for n in (1, 2):
        pe = diag[f"n{n}"]["pe"]
        k = getattr(cfg.controller, f"k{n}")
        lam = pe["lambda_last_above"]
        if not (np.isfinite(lam) and lam > 0):
            out |= {f"Gamma{n}": getattr(cfg.controller, f"Gamma{n}"), f"sigma{n}": getattr(cfg.controller, f"sigma{n}")}
            continue
        out[f"Gamma{n}"] = _sig2(min(limit, k / (TARGET_TAU * lam)))
        out[f"sigma{n}"] = _sig2(min(getattr(cfg.controller, f"sigma{n}"), SIGMA_SHARE * lam / k))
    return out


def adaptation_sets(ad: dict, gamma_factor: float = 1.0) -> list[str]:
    """The overrides of :func:`choose_adaptation`'s choice, Gamma scaled by ``gamma_factor``."""
    return [f"controller.Gamma{n}={ad[f'Gamma{n}'] * gamma_factor!r}" for n in (1, 2)] + \
           [f"controller.sigma{n}={ad[f'sigma{n}']!r}" for n in (1, 2)]


# --- jobs (run in a worker) ----------------------------------------------------------------
def learn_job(spec: dict) -> dict:
    """Probe the orbit, choose Gamma and sigma from its spectrum, learn for ``periods`` periods,
    and diagnose the last period with ``W_bar``."""
    t0 = time.perf_counter()
    cfg = load_config(spec["config"], spec.get("sets", []))
    probe = learn_periods(cfg, spec.get("probe_periods", 2), average=1, backend=spec.get("backend", "c"))
    ad = choose_adaptation(diagnose(probe.orbit), cfg, spec.get("adapt_limit", ADAPT_LIMIT))
    g = spec.get("gamma_factor", 1.0)   # a scan around the rule's choice
    ad = {k: (_sig2(v * g) if k.startswith("Gamma") else v) for k, v in ad.items()}
    lcfg = cfg.replace({f"controller.{k}": v for k, v in ad.items()})
    pr = learn_periods(lcfg, spec["periods"], average=spec["average"], backend=spec.get("backend", "c"))
    diag = pr.diagnose()
    conv = pr.convergence()
    step = max(1, pr.orbit.t.size // 1500)
    series = {"t": pr.orbit.t[::step].tolist()}
    for n in range(2):
        series[f"f{n + 1}"] = pr.truth[n][::step].tolist()
        series[f"y{n + 1}"] = pr.output(n, pr.W_bar[n])[::step].tolist()
    return {"name": spec["name"], "status": "ok", "variant": spec["variant"], "adaptation": ad, "periods": pr.periods,
            "average": pr.average, "t_learn": pr.t_learn, "steps": pr.steps, "wall_s": pr.wall_s,
            "learn_wall_s": pr.wall_s, "job_s": time.perf_counter() - t0, "diagnostics": diag, "convergence": conv,
            "W_bar": [np.asarray(w) for w in pr.W_bar], "series": series}


def compare_job(spec: dict) -> dict:
    """One controller of the comparison (:func:`heli_sym.learning.compare_one`)."""
    t0 = time.perf_counter()
    cfg = load_config(spec["config"], spec.get("sets", []))
    out = compare_one(cfg, spec["controller"], spec["W_bar"], spec["periods"], backend=spec.get("backend", "c"))
    return {"name": spec["name"], **out, "job_s": time.perf_counter() - t0}


def job(spec: dict) -> dict:
    """A deterministic-learning job: ``spec["dl"]`` is ``"learn"`` or ``"compare"``."""
    return learn_job(spec) if spec["dl"] == "learn" else compare_job(spec)


# --- the plan ------------------------------------------------------------------------------
def learn_jobs(plan: dict, backend: str = "c") -> list[dict]:
    """One learning job per variant of ``plan``."""
    return [{"name": f"dl/{v}/learn", "dl": "learn", "variant": v, "config": v, "sets": DL_SETUP, "periods": plan["periods"],
             "average": plan["average"], "probe_periods": plan.get("probe_periods", 2),
             "adapt_limit": plan.get("adapt_limit", ADAPT_LIMIT), "backend": backend}
            for v in plan["variants"]]


def scan_jobs(plan: dict, backend: str = "c") -> list[dict]:
    """Learning runs at Gamma scaled from the rule's choice (``plan["gamma_scan"]``: variant ->
    factors): is convergence limited by Gamma, or by the orbit?"""
    jobs = []
    for v, factors in plan.get("gamma_scan", {}).items():
        for g in factors:
            jobs.append({**learn_jobs({**plan, "variants": (v,)}, backend)[0], "name": f"dl/{v}/learn@G={g:g}",
                         "gamma_factor": g})
    return jobs


def compare_jobs(plan: dict, learned: dict, backend: str = "c") -> list[dict]:
    """The comparison's jobs for every variant that learned: trajectories x gains x Gamma
    factors x controllers (the similar trajectory at the chosen Gamma only)."""
    jobs = []
    for v, traj, k, g, c in _cells(plan, learned):
        r = learned[f"dl/{v}/learn"]
        sets = DL_SETUP + gain_sets(k) + adaptation_sets(r["adaptation"], g) + (SIMILAR if traj == "similar" else [])
        jobs.append({"name": cell_name(v, traj, k, g, c), "dl": "compare", "config": v, "sets": sets, "controller": c,
                     "W_bar": r["W_bar"], "periods": plan["compare_periods"], "backend": backend})
    return jobs


def compare_count(plan: dict) -> int:
    """The number of comparison jobs of ``plan`` (every variant learning)."""
    return sum(1 for _ in _cells(plan))


def _cells(plan: dict, learned: dict | None = None):
    """(variant, trajectory, k, Gamma factor, controller) of each comparison run of ``plan``, for
    the variants whose learning run in ``learned`` is ok (every variant without ``learned``)."""
    for v in plan["variants"]:
        if learned is not None and learned.get(f"dl/{v}/learn", {}).get("status") != "ok":
            continue
        for traj in plan["trajectories"]:
            for k in plan["gains"]:
                if (v, k) in plan.get("skip", ()):
                    continue
                for g in (plan["gamma_factors"] if traj == "same" else (1.0,)):
                    if v in plan.get("narrow", ()) and (traj != "same" or g != 1.0):
                        continue   # a costly variant: the paper's trajectory at the chosen Gamma only
                    for c in CONTROLLERS:
                        yield v, traj, k, g, c


def cell_name(variant: str, traj: str, k: float, gamma_factor: float, controller: str) -> str:
    """The run name of one comparison cell."""
    return f"dl/{variant}/{traj}/k={k:g}/G={gamma_factor:g}/{controller}"


# --- claims --------------------------------------------------------------------------------
def _reuse_entry(r: dict) -> dict:
    keep = ("settle_s", "effort", "states", "wall_s", "status", "steps")
    out = {k: r.get(k) for k in keep}
    for e in ("e1", "e2"):
        out[f"{e}_rms_by_period"] = pick_periods(r.get(f"{e}_rms_by_period", []))
        out[f"{e}_max_by_period"] = pick_periods(r.get(f"{e}_max_by_period", []))
    return out


def variant_claims(runs: dict, plan: dict, v: str) -> dict | None:
    """The ``dl.variants[v]`` block of claims.json."""
    r = runs.get(f"dl/{v}/learn", {})
    if r.get("status") != "ok":
        return None
    d, c = r["diagnostics"], r["convergence"]
    last = lambda xs: xs[-1] if xs else float("nan")  # noqa: E731
    out = {"periods": r["periods"], "t_learn": r["t_learn"], "average_periods": r["average"],
           "adaptation": r["adaptation"], "learn_wall_s": r["learn_wall_s"], "steps": r["steps"],
           "pe": {n: {"directions_above_1e-3": d[n]["pe"]["directions_above_1e-3"],
                      "eig_ratio_5": d[n]["pe"]["eig_ratio_5"], "tau_s": d[n]["pe"]["tau_s"],
                      "nodes": d[n]["nodes"]} for n in ("n1", "n2")},
           "epsilon_star": {f"f{i}": d[f"n{i}"]["epsilon_star"] for i in (1, 2)},
           "epsilon_reach": {f"f{i}": d[f"n{i}"].get("epsilon_reach", float("nan")) for i in (1, 2)},
           "approximation": {f"f{i}": d[f"n{i}"]["approximation"] for i in (1, 2)},
           "approximation_over_epsilon_star": {f"f{i}": d[f"n{i}"]["approximation_over_epsilon_star"] for i in (1, 2)},
           "best_constant": {f"f{i}": d[f"n{i}"]["f_std"] / max(d[f"n{i}"]["f_rms"], 1e-300) for i in (1, 2)},
           "f_rms": {f"f{i}": d[f"n{i}"]["f_rms"] for i in (1, 2)},
           "output_change_last_period": {n: last(c[n]["output_change"]) for n in ("n1", "n2")},
           "weight_change_last_period": {n: last(c[n]["weight_change"]) for n in ("n1", "n2")},
           "output_change_by_period": {n: c[n]["output_change"] for n in ("n1", "n2")},
           "reuse": {}}
    grid: dict = {}
    for _, traj, k, g, ctl in _cells(plan, {f"dl/{v}/learn": r}):
        name = cell_name(v, traj, k, g, ctl)
        if name in runs:
            grid.setdefault(f"{traj}/k={k:g}/G={g:g}", {})[ctl] = _reuse_entry(runs[name])
    # the headline cell: the paper's trajectory at the lowest gain, the chosen Gamma
    head = f"same/k={min(plan['gains']):g}/G=1"
    out["reuse"] = grid.get(head, {})
    out["reuse_cell"] = head
    out["reuse_grid"] = grid
    return out


def _first_period(cell: dict, controller: str):
    """The first period's RMS (e1, e2) of one controller; ``"diverged"`` if its run stopped
    (diverged, or the step size or budget gave out); None if the run is missing or the value is not finite."""
    r = cell.get(controller)
    if not r:
        return None
    if r.get("status") not in (None, "ok"):
        return "diverged"
    try:
        v = [float(r[f"{e}_rms_by_period"][0]) for e in ("e1", "e2")]
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    return v if all(np.isfinite(x) for x in v) else None


def _helps(cell: dict, controller: str, against: tuple[str, ...]) -> bool | None:
    """Is ``controller``'s first-period error more than 5 % below each of ``against`` in one
    channel, and not more than 5 % above the best of them in the other? A controller whose run
    diverged loses to one that did not; None if a run is missing or every one diverged."""
    me = _first_period(cell, controller)
    others = [_first_period(cell, c) for c in against]
    if me is None or any(o is None for o in others):
        return None
    if me == "diverged":
        return None if all(o == "diverged" for o in others) else False
    others = [o for o in others if o != "diverged"]
    if not others:
        return True   # stable where every competitor diverged
    best = [min(o[i] for o in others) for i in (0, 1)]
    return any(me[i] < (1 - BETTER) * best[i] for i in (0, 1)) and not any(me[i] > (1 + BETTER) * best[i] for i in (0, 1))


def _flag(x, test) -> bool | None:
    """``test(x)`` for a finite number, None (not testable) otherwise."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return bool(test(x)) if math.isfinite(x) else None


def _learned_helps(cell: dict) -> bool | None:
    """Does the constant W_bar beat both adaptation from zero and the feedback alone in the first period?"""
    return _helps(cell, "learned", ("adaptive", "feedback"))


def _word(flags: list) -> str:
    flags = [f for f in flags if f is not None]
    if not flags:
        return "not testable"
    return "holds" if all(flags) else ("does not hold" if not any(flags) else "partly")


def dl_claims(runs: dict, plan: dict) -> dict:
    """The ``dl`` block of claims.json: per variant, and one verdict per claim with its reason."""
    variants = {v: b for v in plan["variants"] if (b := variant_claims(runs, plan, v)) is not None}
    conv = {f"{v}/{n}": _flag(b["output_change_last_period"][n], lambda x: x < OUTPUT_SETTLED)
            for v, b in variants.items() for n in ("n1", "n2")}
    appr = {f"{v}/{f}": _flag(b["approximation_over_epsilon_star"][f], lambda x: x <= APPROX_REACH)
            for v, b in variants.items() for f in ("f1", "f2")}
    reuse = {f"{v}/{cell}": _learned_helps(c) for v, b in variants.items() for cell, c in b["reuse_grid"].items()}
    warm = {f"{v}/{cell}": _helps(c, "warm", ("adaptive",)) for v, b in variants.items() for cell, c in b["reuse_grid"].items()}
    say = lambda flags: ", ".join(k for k, f in flags.items() if f) or "none"  # noqa: E731
    of = lambda flags, what: f"of {sum(f is not None for f in flags.values())} {what} testable"  # noqa: E731
    verdict = {"convergence": _word(list(conv.values())), "approximation": _word(list(appr.values())),
               "reuse": _word(list(reuse.values()))}
    reasons = {"convergence": f"W^T S along the orbit changed by < 1 % in the last period for: {say(conv)} "
                              f"({of(conv, 'networks')})",
               "approximation": f"||f - W_bar^T S|| within {APPROX_REACH:g} eps* for: {say(appr)} ({of(appr, 'functions')})",
               "reuse": f"the learned controller beat adaptation from zero and the feedback alone in the first "
                        f"period (or stayed stable where they diverged) for: {say(reuse)} ({of(reuse, 'cells')})"}
    scan = {}
    for v, factors in plan.get("gamma_scan", {}).items():
        rows = []
        for g in (1.0, *factors):
            r = runs.get(f"dl/{v}/learn" if g == 1.0 else f"dl/{v}/learn@G={g:g}", {})
            if r.get("status") != "ok":
                continue
            d, c = r["diagnostics"], r["convergence"]
            rows.append({"factor": g, "Gamma1": r["adaptation"]["Gamma1"], "Gamma2": r["adaptation"]["Gamma2"],
                         "output_change_last_period": {n: (c[n]["output_change"] or [float("nan")])[-1] for n in ("n1", "n2")},
                         "approximation": {f"f{i}": d[f"n{i}"]["approximation"] for i in (1, 2)},
                         "epsilon_reach": {f"f{i}": d[f"n{i}"].get("epsilon_reach", float("nan")) for i in (1, 2)},
                         "steps": r["steps"], "learn_wall_s": r["learn_wall_s"]})
        scan[v] = sorted(rows, key=lambda x: -x["factor"])
    # not a claim of the paper, but what the knowledge does do where it is tested: W_bar as the start of adaptation
    findings = {"warm_start": {"verdict": _word(list(warm.values())),
                               "reason": f"adaptation started from W_bar beat adaptation from zero in the first period "
                                         f"for: {say(warm)} ({of(warm, 'cells')})"}}
    return {"variants": variants, "verdict": verdict, "reasons": reasons, "findings": findings, "gamma_scan": scan,
            "plan": {k: (list(v) if isinstance(v, tuple) else v) for k, v in plan.items()}}


# --- figures -------------------------------------------------------------------------------
def figure_list(runs: dict, dl: dict):
    """Yield (file name, figure) of the section's figures."""
    V = dl["variants"]
    if not V:
        return
    cols = {v: f"C{i}" for i, v in enumerate(VARIANTS)}
    # the spectrum of Psi
    fig, axs = new_figure(1, 2, figsize=(9, 3.8))
    for ax, n in zip(axs, ("n1", "n2")):
        for v in V:
            ev = np.asarray(runs[f"dl/{v}/learn"]["diagnostics"][n]["spectrum"])
            ev = ev[:60] / ev[0]
            ax.semilogy(np.arange(1, ev.size + 1), np.maximum(ev, 1e-16), "o-", ms=2.5, color=cols[v], label=v)
        ax.axhline(PE_LEVEL, color="k", lw=0.8, ls="--", label="1e-3 of the largest")
        ax.set_xlabel(f"direction j of Psi, network {n[1]} (1)")
        ax.set_ylabel("lambda_j / lambda_1 (1)")
        ax.set_ylim(1e-16, 3)
        ax.grid(alpha=0.3, which="both")
    figure_legend(fig, axs[0], ncol=4)
    fig.suptitle("Excitation along one period of the orbit: eigenvalues of Psi = (1/T) int v^2 S S^T dt", fontsize=10)
    yield "dl_spectrum.png", fig
    # convergence of the output by period
    if any(V[v]["periods"] > 1 for v in V):
        fig, axs = new_figure(1, 2, figsize=(9, 3.8))
        for ax, n in zip(axs, ("n1", "n2")):
            for v in V:
                ch = np.asarray(V[v]["output_change_by_period"][n], dtype=float)
                ax.semilogy(np.arange(2, ch.size + 2), np.maximum(ch, 1e-16), "o-", ms=3, color=cols[v], label=v)
            ax.axhline(OUTPUT_SETTLED, color="k", lw=0.8, ls="--", label="1 %")
            ax.set_xlabel("period p of q1d (1)")
            ax.set_ylabel(f"change of W{n[1]}^T S from period p-1 (1)")
            ax.grid(alpha=0.3, which="both")
        figure_legend(fig, axs[0], ncol=4)
        fig.suptitle("Convergence judged by the network output along the orbit (mean weights of each period)", fontsize=10)
        yield "dl_convergence.png", fig
    # f_i against W_bar^T S along the last period
    fig, axs = new_figure(len(V), 2, figsize=(9, 2.3 * len(V) + 0.9), squeeze=False)
    for row, v in zip(axs, V):
        s = runs[f"dl/{v}/learn"]["series"]
        t = np.asarray(s["t"])
        for ax, i in zip(row, (1, 2)):
            f, y = np.asarray(s[f"f{i}"]), np.asarray(s[f"y{i}"])
            sc, unit = unit_scale(np.r_[f, y], "1")
            ax.plot(t, f * sc, "k-", lw=0.8, label="f_i (true)")
            ax.plot(t, y * sc, "C1-", lw=0.8, label="W_bar^T S")
            es = V[v]["epsilon_star"][f"f{i}"]
            ax.set_title(f"{v}: f{i}, eps* = {es:.2g}, error {V[v]['approximation'][f'f{i}']:.2g} (of RMS f{i})",
                         fontsize=8, loc="left")
            ax.set_ylabel(f"f{i} ({unit})")
            ax.set_xlabel("t (s)")
            ax.grid(alpha=0.3)
    figure_legend(fig, axs[0][0])
    yield "dl_approximation.png", fig
    # the per-period comparison, headline cell of each variant
    fig, axs = new_figure(len(V), 2, figsize=(9, 2.3 * len(V) + 0.9), squeeze=False)
    styles = {"adaptive": "C0o-", "learned": "C2s-", "feedback": "C3^-", "warm": "C4d--"}
    for row, v in zip(axs, V):
        cell = V[v]["reuse"]
        for ax, e, unit in zip(row, ("e1", "e2"), ("m", "rad")):
            for c in CONTROLLERS:
                ys = np.asarray(cell.get(c, {}).get(f"{e}_rms_by_period", []), dtype=float)
                if ys.size:
                    ax.semilogy(np.asarray(REPORT_PERIODS[:ys.size]), np.maximum(ys, 1e-16), styles[c], ms=4, label=c)
            ax.set_title(f"{v}, {V[v]['reuse_cell']}", fontsize=8, loc="left")
            ax.set_xlabel("period (1)")
            ax.set_ylabel(f"{e} RMS ({unit})")
            ax.grid(alpha=0.3, which="both")
    figure_legend(fig, axs[0][0], ncol=4)
    fig.suptitle("The comparison the theory means: error RMS per period, from the same initial state", fontsize=10)
    yield "dl_reuse.png", fig


# --- the text ------------------------------------------------------------------------------
def _g(x, fmt=".3g") -> str:
    try:
        return format(float(x), fmt) if math.isfinite(float(x)) else "n/a"
    except (TypeError, ValueError):
        return "n/a"


def section(dl: dict, figure) -> list[str]:
    """The report section's lines; ``figure(alt, png, caption)`` gives a figure's lines."""
    V, verdict, reasons = dl["variants"], dl["verdict"], dl["reasons"]
    L = ["## Deterministic learning, tested as the theory states it", "",
         "Deterministic learning (Wang and Hill, 2006) promises exponential convergence of the weights of the "
         "neurons near a recurrent orbit, at a rate set by the level of persistent excitation; `W_bar` then "
         "approximates `f_i` along the orbit to the lattice's own error `eps*`, and the constant-weight "
         "controller spares the transient of re-learning. This section tests exactly that "
         "(docs/learning.md): learning runs of many periods of `q1d` (62.8 s, counted from 6 s) on a recurrent "
         "orbit (the paper's `q2d` is zero from 66 s, which leaves network 2 nothing to learn, so the yaw "
         "reference here is the periodic shape `0.255 (1 - cos(0.2 (t - 6)))` rad of half `q1d`'s period), started "
         "on the reference at hover; `Gamma` and `sigma` chosen from the measured excitation spectrum; and the four "
         "controllers compared from the same initial state with the same gains.", "",
         "| claim | verdict | reason |", "|---|---|---|"]
    for key, text in (("convergence", "the output W^T S converges along the orbit"),
                      ("approximation", "W_bar^T S approximates f_i to the lattice's eps*"),
                      ("reuse", "the constant W_bar spares the transient of adaptation from zero")):
        L.append(f"| {text} | **{verdict[key]}** | {reasons[key]} |")
    w = dl.get("findings", {}).get("warm_start")
    if w:
        L.append(f"| (not a claim of the paper) W_bar as the start of adaptation spares its transient | "
                 f"**{w['verdict']}** | {w['reason']} |")
    L += ["", "| variant | periods | Gamma1, Gamma2 | sigma1, sigma2 | directions > 1e-3 (n1, n2) | eps* f1, f2 | "
          "eps* reachable f1, f2 | error f1, f2 | error / eps* f1, f2 | best constant f1, f2 | output change, last "
          "period (n1, n2) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for v, b in V.items():
        ad, pe = b["adaptation"], b["pe"]
        pair = lambda d, a, c: f"{_g(d[a])}, {_g(d[c])}"  # noqa: E731
        L.append(f"| {v} | {b['periods']} ({_g(b['t_learn'], '.0f')} s) | {pair(ad, 'Gamma1', 'Gamma2')} | "
                 f"{pair(ad, 'sigma1', 'sigma2')} | {pe['n1']['directions_above_1e-3']}, {pe['n2']['directions_above_1e-3']} | "
                 f"{pair(b['epsilon_star'], 'f1', 'f2')} | {pair(b['epsilon_reach'], 'f1', 'f2')} | "
                 f"{pair(b['approximation'], 'f1', 'f2')} | "
                 f"{pair(b['approximation_over_epsilon_star'], 'f1', 'f2')} | {pair(b['best_constant'], 'f1', 'f2')} | "
                 f"{_g(b['output_change_last_period']['n1'], '.2%')}, {_g(b['output_change_last_period']['n2'], '.2%')} |")
    L += ["", "Errors are relative RMS along the last period (of RMS f_i); *eps\\** is the lattice's best ridge fit, "
          "*eps\\* reachable* the fit with only the directions the weight law converges along within the learning run "
          "(ridge level k / (Gamma t_learn) + k sigma); *best constant* is what the mean of f_i alone achieves. Variants: " + "; ".join(f"**{v}**: {VARIANTS[v]}" for v in V) + ".", ""]
    for v, rows in dl.get("gamma_scan", {}).items():
        if len(rows) < 2:
            continue
        L += [f"Learning of **{v}** at Gamma scaled from the rule's choice (is convergence limited by Gamma?):", "",
              "| Gamma x | Gamma1, Gamma2 | output change, last period (n1, n2) | error f1, f2 | eps* reachable f1, f2 "
              "| steps |", "|---|---|---|---|---|---|"]
        for r in rows:
            oc = r["output_change_last_period"]
            L.append(f"| {r['factor']:g} | {_g(r['Gamma1'])}, {_g(r['Gamma2'])} | {_g(oc['n1'], '.2%')}, "
                     f"{_g(oc['n2'], '.2%')} | {_g(r['approximation']['f1'])}, {_g(r['approximation']['f2'])} | "
                     f"{_g(r['epsilon_reach']['f1'])}, {_g(r['epsilon_reach']['f2'])} | {r['steps']} |")
        L.append("")
    L += figure("Spectrum of Psi", "dl_spectrum.png",
                "The excitation of each lattice along one period: how many directions of Psi the orbit excites above "
                "1e-3 of the largest (dashed). Only those converge at a useful rate.")
    if any(b["periods"] > 1 for b in V.values()):
        L += figure("Convergence by period", "dl_convergence.png",
                    "The change of the network output along the orbit from one period's mean weights to the next; "
                    "below the dashed 1 % line the output has converged.")
    L += figure("f against W_bar^T S", "dl_approximation.png",
                "The true f_i along the last period against the stored W_bar^T S; each title gives eps* and the "
                "error, both relative to RMS f_i.")
    L += ["", "| variant | cell | controller | e1 RMS by period (m) | e2 RMS by period (rad) | settle (s) | "
          "effort int tau^2 dt | adapting states | wall (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for v, b in V.items():
        for cell, cs in b["reuse_grid"].items():
            for c in CONTROLLERS:
                r = cs.get(c)
                if not r:
                    continue
                lst = lambda xs: ", ".join(_g(x, ".2g") for x in xs) or r.get("status", "n/a")  # noqa: E731
                L.append(f"| {v} | {cell} | {c} | {lst(r['e1_rms_by_period'])} | {lst(r['e2_rms_by_period'])} | "
                         f"{_g(r['settle_s'])} | {_g(r['effort'])} | {r['states']} | {_g(r['wall_s'], '.1f')} |")
    periods = ", ".join(str(p) for p in REPORT_PERIODS)
    L += ["", f"Periods reported: {periods} (those the runs have); period 1 includes the 6 s hold. *settle*: the time "
          "after which both errors stay within twice their last period's maximum. *learned*: constant W_bar; "
          "*feedback*: zero weights (feedback and robust term only); *warm*: adaptation started from W_bar "
          "(an upper bound); *adapting states*: the plant's 7 and the weights that adapt (heli-sym's integrator carries "
          "the frozen weights of learned and feedback too, so their wall time is not what a controller without "
          "weight states would cost).", ""]
    L += figure("Per-period comparison", "dl_reuse.png",
                "Error RMS per period of the four controllers at the lowest gain of the plan; where adaptation from zero "
                "has a transient, the learned controller should be below it in period 1.")
    return L


__all__ = ["VARIANTS", "choose_adaptation", "compare_jobs", "dl_claims", "figure_list", "job", "learn_jobs", "section"]
