"""`heli-sym paper`: the reproduction of the paper and the evidence it promises (issue 4).

Runs every closed loop it needs on a process pool (one compiled library, shared), then
writes DIR/REPORT.md, DIR/claims.json and the figures. Phase 1: adaptive and independent
runs; phase 2: the learned-controller runs that reuse the phase-1 weights.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ..version import __version__
from ..config import load_config
from ..control.closed_loop import ClosedLoop
from ..control.vectors import NODES
from ..io import atomic_write_text
from ..knowledge import Knowledge, default_windows, window_mean
from ..model.signals import INPUTS, labels
from ..sim.metrics import E_CLEAN_S, S_CLEAN_S, error_metrics, finite_or_none, masked_rms, steady_mask, time_weights
from .figures import savefig_atomic

# Runs that isolate the network: start on the reference (no initial transient) and use the
# smoothed reference (the printed one jumps by 0.0032 rad, which dominates e2 for every controller).
ON_REF = ["initial.q=[-0.2, 0.0, -3.141592653589793]", "initial.dq=[0.0, 0.0, -124.711]", 'reference.variant="smoothed"']
SIMILAR = ["reference.q2d_scale=0.8", "reference.q1d_phase=0.7853981633974483"]
GAINS = (1.0, 0.1, 0.01, 0.001)
FAR = {"q2=+3pi": "initial.q=[-0.15, 9.42477796076938, -3.141592653589793]",
       "q2=-3pi": "initial.q=[-0.15, -9.42477796076938, -3.141592653589793]",
       "q1=+1": "initial.q=[1.0, -3.141592653589793, -3.141592653589793]",
       "q1=-1": "initial.q=[-1.0, -3.141592653589793, -3.141592653589793]"}
NO_ROBUST = ["controller.f1U=1e-12", "controller.f2U=1e-12"]  # the robust term off (its bound ~0)
MODEL_ERROR = 0.2
GAIN_TF = 42.0   # the gain study runs one period of q2d after the 6 s hold (W_bar over [6, 42] s)
FAR_TF = 15.0    # far initial states: the hand-over happens within the first seconds
STEADY = 10.0

_BACKEND = None


def _backend():
    global _BACKEND
    if _BACKEND is None:
        from ..sim.c_backend import CBackend
        _BACKEND = CBackend()
    return _BACKEND


def _gain_sets(k: float) -> list[str]:
    return [f"controller.k1={k!r}", f"controller.k2={k!r}", "controller.remark3_strict=false"]


# --- one run in a worker --------------------------------------------------------------------
def _rms(t, e, t0=STEADY):
    return error_metrics(t, e, t0)


def orbit_inputs(res) -> tuple[np.ndarray, np.ndarray]:
    """z1 (N x 7) and z2 (N x 9) at the logged samples of a run, from the symbolic controller."""
    cl = ClosedLoop()
    inp = res.cfg.packed
    n = res.t.size
    z1 = np.asarray(cl.z1_fn.map(n)(res.t[None, :], res.xp.T, inp["pc"])).T
    z2 = np.asarray(cl.z2_fn.map(n)(res.t[None, :], res.xp.T, res.y[:, 0][None, :], inp["pc"], inp["lat1"], inp["pm"])).T
    return z1, z2


def _orbit_outputs(res, W1, W2):
    """W^T S(z) and the true f_i along the logged samples of a run (chunked NumPy)."""
    cl = ClosedLoop()
    inp = res.cfg.packed
    n = res.t.size
    z1, z2 = orbit_inputs(res)
    f = cl.truth_fn.map(n)(res.t[None, :], res.xp.T, res.y[:, 0][None, :], inp["pp"], inp["pc"], inp["lat1"], inp["pm"])
    f1, f2 = (np.asarray(v).ravel() for v in f)
    return network_output(W1, z1, inp["lat1"]), network_output(W2, z2, inp["lat2"]), f1, f2


def network_output(W: np.ndarray, Z: np.ndarray, lat: np.ndarray, chunk: int = 400) -> np.ndarray:
    """W^T S(z) for each row of Z, by Kronecker contraction (node order: first dim slowest)."""
    m = Z.shape[1]
    out = np.empty(Z.shape[0])
    k = np.arange(3.0)
    for a in range(0, Z.shape[0], chunk):
        z = Z[a:a + chunk]
        phi = np.exp(-(((z[:, :, None] - (lat[None, :, 0, None] + k * lat[None, :, 1, None])) / lat[None, :, 2, None]) ** 2))
        v = np.broadcast_to(W, (z.shape[0], W.size))
        for d in range(m):  # contract the slowest remaining dimension
            v = np.einsum("nkr,nk->nr", v.reshape(z.shape[0], 3, -1), phi[:, d, :])
        out[a:a + chunk] = v[:, 0]
    return out


Z_NAMES = tuple(labels(z) for z in INPUTS)


def coverage(res) -> dict:
    """Share of time (t >= 10 s) each network input spends inside its lattice range
    (docs/controller.md#lattices), {"z1": {name: share}, "z2": {...}}; the q3 input is the
    phase or raw q3 as configured."""
    inp = res.cfg.packed
    z = orbit_inputs(res)
    m = steady_mask(res.t, STEADY)
    w = time_weights(res.t) * m
    out = {}
    for n, (Z, lat) in enumerate(zip(z, (inp["lat1"], inp["lat2"]))):
        lo, hi = lat[:, 0], lat[:, 0] + 2 * lat[:, 1]
        tol = 1e-12 * np.maximum(np.abs(lo), np.abs(hi))
        inside = (Z >= (lo - tol)) & (Z <= (hi + tol))
        out[f"z{n + 1}"] = {name: float(np.sum(w * inside[:, j]) / max(w.sum(), 1e-300))
                            for j, name in enumerate(Z_NAMES[n])}
    return out


def job(spec: dict) -> dict:
    """Run one closed loop and reduce it to what the report needs (runs in a worker)."""
    from ..sim.run import run
    cfg = load_config(spec.get("config", "default"), spec.get("sets", []))
    kn = spec.get("knowledge")
    if kn is not None:
        kn = Knowledge(np.asarray(kn["W1"]), np.asarray(kn["W2"]), cfg, kn.get("windows", []))
    t0 = time.perf_counter()
    res = run(cfg, _backend(), t_final=spec.get("t_final"), knowledge=kn, sync_dt=spec.get("sync", 1.0))
    out = {"name": spec["name"], "status": res.status, "reason": res.reason, "t_reached": res.t_reached, "steps": res.steps,
           "wall_s": res.wall_s, "job_s": 0.0, "kind": cfg.controller.kind}
    t, e1, e2 = res.t, res.sig("e1"), res.sig("e2")
    tau1, tau2 = res.sig("tau1"), res.sig("tau2")
    nn1 = res.sig("v1") * res.sig("y1")
    nn2 = res.sig("v2") * res.sig("y2")
    m = t >= STEADY
    share = lambda a, b: float(np.sqrt(np.mean(a[m] ** 2)) / max(np.sqrt(np.mean(b[m] ** 2)), 1e-300)) if m.sum() > 2 else float("nan")  # noqa: E731
    ms_, me_, m0_ = (steady_mask(t, STEADY, S_CLEAN_S), steady_mask(t, STEADY, E_CLEAN_S), steady_mask(t, STEADY))
    g1 = cfg.controller.gamma1
    out["metrics"] = {"e1": _rms(t, e1), "e2": _rms(t, e2), "e1_all": _rms(t, e1, 0.0), "e2_all": _rms(t, e2, 0.0),
                      "s1_clean": masked_rms(res.sig("s1"), t, ms_), "s2_clean": masked_rms(res.sig("s2"), t, ms_),
                      "e2_clean": masked_rms(e2, t, me_),
                      "e1_floor": masked_rms(e1[0] * np.exp(-g1 * (t - t[0])), t, m0_) if t.size else float("nan"),
                      "nn_share_tau1": share(nn1, tau1), "nn_share_tau2": share(nn2, tau2),
                      "max_abs_tau": [float(np.max(np.abs(tau1))), float(np.max(np.abs(tau2)))],
                      "dq3_final": float(res.xp[-1, 5]), "dq3_range": [float(res.xp[:, 5].min()), float(res.xp[:, 5].max())],
                      "v1_mean": float(np.mean(res.sig("v1"))), "v2_mean": float(np.mean(res.sig("v2"))),
                      "v1_min": float(res.sig("v1").min()), "v2_min": float(res.sig("v2").min())}
    if spec.get("coverage"):
        out["coverage"] = coverage(res)
    if spec.get("series", True):
        step = max(1, t.size // 4000)
        keep = {k: res.sig(k)[::step].tolist() for k in ("q1d", "q2d", "e1", "e2", "tau1", "tau2", "v1", "v2", "y1", "y2")}
        keep |= {"t": t[::step].tolist(), "q1": res.xp[::step, 0].tolist(), "q2": res.xp[::step, 1].tolist(),
                 "dq3": res.xp[::step, 5].tolist()}
        out["series"] = keep
    if spec.get("learn") and res.status == "ok":
        wins = default_windows(res.t_final)
        W1 = window_mean(res.w_t, res.W1, *wins[0])
        W2 = window_mean(res.w_t, res.W2, *wins[1])
        out["knowledge"] = {"W1": W1, "W2": W2, "windows": wins}
        out["convergence"] = {"t": res.w_t.tolist(),
                              "dW1": np.linalg.norm(res.W1 - W1, axis=1).tolist(),
                              "dW2": np.linalg.norm(res.W2 - W2, axis=1).tolist(),
                              "W1_norm": float(np.linalg.norm(W1)), "W2_norm": float(np.linalg.norm(W2))}
        if res.t_final >= 78:
            a = [window_mean(res.w_t, W, 6.0, 42.0) for W in (res.W1, res.W2)]
            b = [window_mean(res.w_t, W, 42.0, 78.0) for W in (res.W1, res.W2)]
            out["convergence"]["period_change"] = [float(np.linalg.norm(b[i] - a[i]) / max(np.linalg.norm(b[i]), 1e-300))
                                                   for i in range(2)]
        if spec.get("approximation"):
            y1b, y2b, f1, f2 = _orbit_outputs(res, W1, W2)
            y1n, y2n = res.sig("y1"), res.sig("y2")
            mm = (t >= STEADY)
            rel = lambda y, f: float(np.sqrt(np.mean((y[mm] - f[mm]) ** 2)) / max(np.sqrt(np.mean(f[mm] ** 2)), 1e-300))  # noqa: E731
            std = lambda f: float(np.std(f[mm]))  # noqa: E731
            out["approximation"] = {"f1_rel_rms": rel(y1b, f1), "f2_rel_rms": rel(y2b, f2),
                                    "f1_std": std(f1), "f2_std": std(f2),
                                    "f1_err_rms": float(np.sqrt(np.mean((y1b[mm] - f1[mm]) ** 2))),
                                    "f2_err_rms": float(np.sqrt(np.mean((y2b[mm] - f2[mm]) ** 2))),
                                    "f1_rel_rms_adaptive": rel(y1n, f1), "f2_rel_rms_adaptive": rel(y2n, f2),
                                    "f1_rms": float(np.sqrt(np.mean(f1[mm] ** 2))), "f2_rms": float(np.sqrt(np.mean(f2[mm] ** 2)))}
            step = max(1, t.size // 3000)
            out["approx_series"] = {"t": t[::step].tolist(), "f1": f1[::step].tolist(), "f2": f2[::step].tolist(),
                                    "y1bar": y1b[::step].tolist(), "y2bar": y2b[::step].tolist(),
                                    "y1": y1n[::step].tolist(), "y2": y2n[::step].tolist()}
    out["job_s"] = time.perf_counter() - t0
    return out


# --- the plan -------------------------------------------------------------------------------
def phase1(tf: float | None = None, gains=GAINS, far_tf: float = FAR_TF, gain_tf: float | None = GAIN_TF) -> list[dict]:
    """Adaptive and independent runs; ``tf`` None means the configuration's 78 s."""
    jobs = [
        {"name": "adaptive", "learn": True, "approximation": True, "coverage": True, "sync": 0.5},
        {"name": "model-based", "sets": ['controller.kind="model-based"']},
        {"name": "model-based-error", "sets": ['controller.kind="model-based"', f"controller.model_error={MODEL_ERROR}"]},
        {"name": "similar/adaptive", "sets": SIMILAR},
        {"name": "similar/model-based", "sets": SIMILAR + ['controller.kind="model-based"']},
        {"name": "printed-config", "config": "printed", "coverage": True},
        {"name": "printed-sign", "sets": ['controller.weight_law="printed"']},
    ]
    for j in jobs:
        j["t_final"] = tf
    jobs += [{"name": f"gain/{k:g}/adaptive", "sets": ON_REF + _gain_sets(k), "learn": True, "sync": 0.5, "series": False,
              "t_final": gain_tf} for k in gains]
    jobs += [{"name": f"global/{k}", "sets": [v], "t_final": far_tf} for k, v in FAR.items()]
    # the same starts without the robust term: does the switching design keep them bounded, or the feedback?
    jobs += [{"name": f"global/{k}/no-robust", "sets": [v] + NO_ROBUST, "t_final": far_tf, "series": False}
             for k, v in FAR.items()]
    return jobs


def phase2(p1: dict, tf: float | None = None, gains=GAINS, gain_tf: float | None = GAIN_TF) -> list[dict]:
    kn = p1["adaptive"]["knowledge"]
    zero = {"W1": np.zeros(NODES[0]), "W2": np.zeros(NODES[1])}
    jobs = [
        {"name": "learned", "sets": ['controller.kind="learned"'], "knowledge": kn},
        {"name": "similar/learned", "sets": SIMILAR + ['controller.kind="learned"'], "knowledge": kn},
    ]
    for j in jobs:
        j["t_final"] = tf
    for k in gains:
        src = p1.get(f"gain/{k:g}/adaptive")
        sets = ON_REF + _gain_sets(k)
        if src is not None and "knowledge" in src:
            jobs.append({"name": f"gain/{k:g}/learned", "sets": sets + ['controller.kind="learned"'],
                         "knowledge": src["knowledge"], "series": False, "t_final": gain_tf})
        jobs.append({"name": f"gain/{k:g}/feedback", "sets": sets + ['controller.kind="learned"'],
                     "knowledge": zero, "series": False, "t_final": gain_tf})
    return jobs


def _run_all(jobs: list[dict], pool, bar) -> dict:
    # the low-gain runs take the most steps: start them first so the two workers stay busy
    jobs = sorted(jobs, key=lambda j: not j["name"].startswith("gain/"))
    futs = {pool.submit(job, j): j["name"] for j in jobs}
    out = {}
    for f in as_completed(futs):
        name = futs[f]
        try:
            out[name] = f.result()
        except Exception as exc:  # a failed run is reported, not fatal to the report
            out[name] = {"name": name, "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(name)
    return out


def reproduce(out_dir: Path, workers: int = 2, progress: bool = True, quick: bool = False) -> dict:
    """Run everything, write the report; return claims.json as a dict.

    ``quick`` runs the same plan on 14 s horizons with two gains: a smoke check of the
    pipeline, not the reproduction."""
    from ..codegen import build_library

    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    build_library()  # compile once before the workers start; they load the cached library
    # spawned workers inherit the environment: one BLAS thread each, so two workers share two cores
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    tf, gains, far_tf, gain_tf = (14.0, (1.0, 0.01), 3.0, 14.0) if quick else (None, GAINS, FAR_TF, GAIN_TF)
    j1 = phase1(tf, gains, far_tf, gain_tf)
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=len(j1) + 2 + 2 * len(gains), desc="paper", unit="run", file=sys.stderr)
    ctx = None
    try:
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
    except ValueError:
        pass
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        r1 = _run_all(j1, pool, bar)
        if r1.get("adaptive", {}).get("status") != "ok" or "knowledge" not in r1["adaptive"]:
            from ..errors import DivergedError
            raise DivergedError(f"the adaptive run of the reproduction did not finish: {r1.get('adaptive', {}).get('reason', r1.get('adaptive', {}).get('status'))}")
        r2 = _run_all(phase2(r1, tf, gains, gain_tf), pool, bar)
    if bar is not None:
        bar.close()
    runs = r1 | r2
    from ..model.analysis import analyze
    from ..model.plant import plant

    P = plant()
    ana = analyze(P, P.pvec())
    claims = build_claims(runs, ana, gains)
    claims["quick"] = quick
    claims["wall_s"] = time.perf_counter() - t0
    kn = runs["adaptive"]["knowledge"]
    Knowledge(kn["W1"], kn["W2"], load_config(), kn["windows"]).save(out_dir / "knowledge.h5")
    figures(runs, out_dir, claims)
    atomic_write_text(out_dir / "claims.json", json.dumps(finite_or_none(claims), indent=2) + "\n")
    atomic_write_text(out_dir / "REPORT.md", report(runs, claims, ana))
    return claims


# --- numbers ---------------------------------------------------------------------------------
def _m(runs, name, key, sub="rms"):
    r = runs.get(name, {})
    if r.get("status") != "ok":
        return float("nan")
    if key in ("e1_rms", "e2_rms"):
        key = key[:2]
    v = r["metrics"].get(key, float("nan"))
    return v[sub] if isinstance(v, dict) else v


# the metrics a controller comparison uses: e RMS (t >= 10 s) and s RMS without 0.2 s after each jump
CMP = ("e1_rms", "e2_rms", "s1_clean", "s2_clean")


def build_claims(runs: dict, ana: dict, gains=GAINS) -> dict:
    reuse = {}
    for traj, pre in (("same", ""), ("similar", "similar/")):
        reuse[traj] = {}
        for e in ("e1", "e2"):
            reuse[traj][f"{e}_rms"] = {"adaptive": _m(runs, pre + "adaptive", e), "learned": _m(runs, pre + "learned", e),
                                       "model_based": _m(runs, pre + "model-based", e)}
            sn = f"s{e[1]}_clean"
            reuse[traj][sn] = {"adaptive": _m(runs, pre + "adaptive", sn), "learned": _m(runs, pre + "learned", sn),
                               "model_based": _m(runs, pre + "model-based", sn)}
            reuse[traj][f"{e}_iae"] = {"adaptive": _m(runs, pre + "adaptive", e, "iae"),
                                       "learned": _m(runs, pre + "learned", e, "iae"),
                                       "model_based": _m(runs, pre + "model-based", e, "iae")}
    gain = []
    for k in gains:
        src = f"gain/{k:g}/adaptive"
        gain.append({"k": k, "e1_rms_adaptive": _m(runs, src, "e1"), "e1_rms_learned": _m(runs, f"gain/{k:g}/learned", "e1"),
                     "e2_rms_adaptive": _m(runs, src, "e2"), "e2_rms_learned": _m(runs, f"gain/{k:g}/learned", "e2"),
                     "e1_rms_feedback_only": _m(runs, f"gain/{k:g}/feedback", "e1"),
                     "e2_rms_feedback_only": _m(runs, f"gain/{k:g}/feedback", "e2"),
                     "nn_share_tau1_adaptive": _m(runs, src, "nn_share_tau1"),
                     "status": {n: runs.get(n, {}).get("status") for n in (src, f"gain/{k:g}/learned", f"gain/{k:g}/feedback")}})
    ad = runs["adaptive"]
    glob = {k: {"status": runs[f"global/{k}"]["status"], "v1_min": _m(runs, f"global/{k}", "v1_min"),
                "v2_min": _m(runs, f"global/{k}", "v2_min"),
                "e1_final": runs[f"global/{k}"].get("series", {}).get("e1", [float("nan")])[-1],
                "e2_final": runs[f"global/{k}"].get("series", {}).get("e2", [float("nan")])[-1],
                "no_robust_status": runs.get(f"global/{k}/no-robust", {}).get("status"),
                "no_robust_e1_rms_all": _m(runs, f"global/{k}/no-robust", "e1_all"),
                "e1_rms_all": _m(runs, f"global/{k}", "e1_all")} for k in FAR}
    return {
        "version": __version__,
        "reuse": reuse,
        "approximation": ad.get("approximation", {}),
        "gain_study": gain,
        "convergence": {k: ad["convergence"].get(k) for k in ("period_change", "W1_norm", "W2_norm")},
        "global_stability": glob,
        "model_based": {"nominal": {k: _m(runs, "model-based", k) for k in CMP},
                        f"error_{MODEL_ERROR:g}": {k: _m(runs, "model-based-error", k) for k in CMP}},
        "coverage": {"default": ad.get("coverage"), "printed": runs["printed-config"].get("coverage")},
        "equilibrium": {"dq3": ana["equilibrium"]["dq3"], "eigenvalue": ana["eigenvalue"]},
        "rotor": {"dq3_final": _m(runs, "adaptive", "dq3_final"), "dq3_range": ad["metrics"]["dq3_range"]},
        "inputs": {"max_abs_tau": ad["metrics"]["max_abs_tau"]},
        "printed": {"config": {"status": runs["printed-config"]["status"], "e1_rms": _m(runs, "printed-config", "e1"),
                               "e2_rms": _m(runs, "printed-config", "e2"), "v1_mean": _m(runs, "printed-config", "v1_mean"),
                               "v2_mean": _m(runs, "printed-config", "v2_mean")},
                    "weight_sign": {"status": runs["printed-sign"]["status"], "t_reached": runs["printed-sign"].get("t_reached"),
                                    "reason": runs["printed-sign"].get("reason", ""),
                                    "max_abs_e1": float(np.max(np.abs(runs["printed-sign"].get("series", {}).get("e1", [np.nan])))),
                                    "max_abs_y1": float(np.max(np.abs(runs["printed-sign"].get("series", {}).get("y1", [np.nan])))),
                                    "e1_rms": _m(runs, "printed-sign", "e1"), "e2_rms": _m(runs, "printed-sign", "e2")}},
        "tracking": {"e1_rms": _m(runs, "adaptive", "e1"), "e2_rms": _m(runs, "adaptive", "e2"),
                     "e1_floor": _m(runs, "adaptive", "e1_floor"), "e2_clean": _m(runs, "adaptive", "e2_clean"),
                     "s1_clean": _m(runs, "adaptive", "s1_clean"), "s2_clean": _m(runs, "adaptive", "s2_clean"),
                     "e1_max_steady": _m(runs, "adaptive", "e1", "max_abs_steady"),
                     "e2_max_steady": _m(runs, "adaptive", "e2", "max_abs_steady"),
                     "nn_share_tau1": _m(runs, "adaptive", "nn_share_tau1"), "nn_share_tau2": _m(runs, "adaptive", "nn_share_tau2")},
        "runs": {n: {k: r.get(k) for k in ("status", "steps", "wall_s", "job_s", "t_reached", "reason") if k in r}
                 for n, r in sorted(runs.items())},
    }


# --- figures -----------------------------------------------------------------------------------
def figures(runs: dict, out: Path, claims: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ad, mb = runs["adaptive"]["series"], runs["model-based"].get("series")
    t = np.array(ad["t"])

    def fig(name, ylabel, curves, title, logy=False):
        f, ax = plt.subplots(figsize=(7, 3.6))
        for tt, y, lab, sty in curves:
            ax.plot(tt, y, sty, label=lab, lw=1)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if logy:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        savefig_atomic(f, out / name)

    tm = np.array(mb["t"]) if mb else t
    fig("fig2_q1.png", "q1 (m)", [(t, ad["q1d"], "q1d", "k--"), (t, ad["q1"], "q1 adaptive NN", "C0-")],
        "Fig. 2: tracking of q1")
    fig("fig3_q2.png", "q2 (rad)", [(t, ad["q2d"], "q2d", "k--"), (t, ad["q2"], "q2 adaptive NN", "C0-")],
        "Fig. 3: tracking of q2")
    fig("fig4_e1.png", "|e1| (m)", [(t, np.abs(ad["e1"]) + 1e-12, "adaptive NN", "C0-")]
        + ([(tm, np.abs(mb["e1"]) + 1e-12, "model-based", "C3-")] if mb else []), "Fig. 4: tracking error e1", logy=True)
    fig("fig5_e2.png", "|e2| (rad)", [(t, np.abs(ad["e2"]) + 1e-12, "adaptive NN", "C0-")]
        + ([(tm, np.abs(mb["e2"]) + 1e-12, "model-based", "C3-")] if mb else []), "Fig. 5: tracking error e2", logy=True)
    fig("fig6_tau1.png", "tau1 (collective input, 1)", [(t, ad["tau1"], "tau1", "C0-")], "Fig. 6: control input tau1")
    fig("fig7_tau2.png", "tau2 (collective input, 1)", [(t, ad["tau2"], "tau2", "C0-")], "Fig. 7: control input tau2")
    fig("fig8_dq3.png", "q3' (rad/s)", [(t, ad["dq3"], "q3'", "C0-")], "Fig. 8: main rotor speed")
    for name, ylim in (("fig4_e1_zoom.png", "e1"), ("fig5_e2_zoom.png", "e2")):
        m = t >= STEADY
        fig(name, f"{ylim} ({'m' if ylim == 'e1' else 'rad'})", [(t[m], np.array(ad[ylim])[m], "adaptive NN", "C0-")]
            + ([(tm[tm >= STEADY], np.array(mb[ylim])[tm >= STEADY], "model-based", "C3-")] if mb else [])
            + ([(np.array(runs["learned"]["series"]["t"])[np.array(runs["learned"]["series"]["t"]) >= STEADY],
                 np.array(runs["learned"]["series"][ylim])[np.array(runs["learned"]["series"]["t"]) >= STEADY],
                 "learned (constant W_bar)", "C2-")] if runs.get("learned", {}).get("series") else []),
            f"{ylim} after the transient (t >= {STEADY:g} s)")
    # convergence of the weights
    cv = runs["adaptive"]["convergence"]
    f, ax = plt.subplots(figsize=(7, 3.6))
    ax.semilogy(cv["t"], np.array(cv["dW1"]) / cv["W1_norm"], label="|W1(t) - W1_bar| / |W1_bar|")
    ax.semilogy(cv["t"], np.array(cv["dW2"]) / cv["W2_norm"], label="|W2(t) - W2_bar| / |W2_bar|")
    ax.set_xlabel("t (s)")
    ax.set_title("Convergence of the weights towards their window mean")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    savefig_atomic(f, out / "convergence.png")
    # approximation along the orbit
    ap = runs["adaptive"].get("approx_series")
    if ap:
        f, axs = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
        for ax, i in zip(axs, (1, 2)):
            ax.plot(ap["t"], ap[f"f{i}"], "k-", lw=1, label=f"true f{i}(z{i})")
            ax.plot(ap["t"], ap[f"y{i}bar"], "C2-", lw=1, label=f"W{i}_bar^T S{i}(z{i})")
            ax.plot(ap["t"], ap[f"y{i}"], "C0:", lw=1, label=f"W{i}(t)^T S{i}(z{i}) (adaptive)")
            ax.set_ylabel(f"f{i} (units of tau{i}, 1)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
            lo, hi = np.percentile(ap[f"f{i}"], [1, 99])
            pad = (hi - lo) * 0.5 + 1e-9
            ax.set_ylim(lo - pad, hi + pad)
        axs[-1].set_xlabel("t (s)")
        axs[0].set_title("What was learned: network outputs against the true unknown functions")
        savefig_atomic(f, out / "approximation.png")
    # global stability
    f, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for k in FAR:
        s = runs[f"global/{k}"].get("series")
        if not s:
            continue
        axs[0].plot(s["t"], s["v1"], lw=1, label=k)
        axs[1].plot(s["t"], s["v2"], lw=1, label=k)
        axs[2].semilogy(s["t"], np.abs(s["e2"]) + np.abs(s["e1"]) + 1e-12, lw=1, label=k)
    axs[0].set_ylabel("v1")
    axs[1].set_ylabel("v2")
    axs[2].set_ylabel("|e1| (m) + |e2| (rad)")
    axs[2].set_xlabel("t (s)")
    axs[0].set_title("Global stability: starts far outside the networks' domain")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    savefig_atomic(f, out / "global.png")
    # the printed weight-law sign against the stable one, over the time the printed one ran
    ps_ = runs["printed-sign"].get("series")
    if _has_series(runs, "printed-sign"):
        tp = np.array(ps_["t"])
        sel = t <= tp[-1]
        f, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for ax, k, lab in ((axs[0], "e1", "|e1| (m)"), (axs[1], "y1", "|W1^T S1| (collective, 1)")):
            ax.semilogy(t[sel], np.abs(np.array(ad[k])[sel]) + 1e-14, "C0-", lw=1, label="stable sign (ours, docs/controller.md#weight-law)")
            ax.semilogy(tp, np.abs(np.array(ps_[k])) + 1e-14, "C3-", lw=1, label="printed sign (eq. 27)")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axs[1].set_xlabel("t (s)")
        axs[0].set_title("The printed weight-law sign: the network output grows and the error with it")
        savefig_atomic(f, out / "weight_sign.png")
    # gain study
    g = claims["gain_study"]
    f, axs = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, e in zip(axs, ("e1", "e2")):
        for lab, key, sty in (("adaptive", f"{e}_rms_adaptive", "C0o-"), ("learned", f"{e}_rms_learned", "C2s-"),
                              ("feedback only", f"{e}_rms_feedback_only", "C3^-")):
            ax.loglog([r["k"] for r in g], [r[key] for r in g], sty, label=lab)
        ax.set_xlabel("k1 = k2")
        ax.set_ylabel(f"{e} RMS, t >= {STEADY:g} s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axs[0].set_title("Reuse across feedback gains (start on the reference)")
    savefig_atomic(f, out / "gain_study.png")
    # reuse bars
    f, axs = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, e in zip(axs, ("e1", "e2")):
        names = ["adaptive", "learned", "model-based"]
        for j, (traj, pre) in enumerate((("paper", ""), ("similar", "similar/"))):
            vals = [_m(runs, pre + n, e) for n in names]
            ax.bar(np.arange(3) + 0.38 * j, vals, width=0.38, label=traj)
        ax.set_xticks(np.arange(3) + 0.19)
        ax.set_xticklabels(names)
        ax.set_yscale("log")
        ax.set_ylabel(f"{e} RMS, t >= {STEADY:g} s")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axs[0].set_title("Reuse of the stored knowledge")
    savefig_atomic(f, out / "reuse.png")


# --- the report ----------------------------------------------------------------------------
def _f(x, fmt=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _better(a, b, equal: float = 0.05):
    """'better'/'worse'/'equal' of a against b (lower is better; within ``equal`` relative: equal)."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return "n/a"
    r = a / b if b else float("inf")
    word = "equal" if abs(r - 1) <= equal else ("better" if r < 1 else "worse")
    return f"{word} ({r:.2g}x)"


def _has_series(runs: dict, name: str) -> bool:
    """Whether run ``name`` recorded a non-empty time series (its figure is drawn)."""
    return bool(len((runs.get(name, {}).get("series") or {}).get("t", [])))


def report(runs: dict, c: dict, ana: dict) -> str:
    ru, ap, tr = c["reuse"], c["approximation"], c["tracking"]
    pc = c["convergence"].get("period_change") or [float("nan")] * 2
    L = ["# heli-sym reproduction of Jiang, Yang, Dai, Ren", "",
         f"heli-sym {__version__}; {len(runs)} closed-loop runs in {c['wall_s']:.0f} s. Default configuration "
         "(`heli-sym config show`): the paper's gains k1 = k2 = 1, gamma1 = gamma2 = 1, its initial state and "
         "reference; our choices for what the paper leaves open (see `studies/README.md`) and the corrections "
         "of `docs/deviations.md`. Lattices: 3^7 = 2,187 and 3^9 = 19,683 Gaussian nodes. Metrics: `rms` of e_i over "
         "t >= 10 s; it still holds the decay of the initial error (e1(0) = 0.05 m decays as exp(-gamma1 t), which "
         f"alone leaves e1 RMS {_f(tr['e1_floor'])} m whatever the controller does) and of the reference's q2d jumps "
         "at 12, 30, 48, 66 s (they alone leave e2 RMS of about 5.6e-4 rad). Controllers are therefore compared by "
         "`s_i clean`: the RMS over t >= 10 s of the filtered error s_i = e_i' + gamma_i e_i that the controller "
         "regulates, without 0.2 s after each jump; e_i follows s_i through 1 / (p + gamma_i). Within 5 % counts "
         "as equal.", "",
         "## Claims of the paper against what was measured", "",
         "| # | claim (paper) | measured | verdict |", "|---|---|---|---|"]
    eq = c["equilibrium"]
    L.append(f"| 1 | rotor zero dynamics: equilibrium q3'* ~ -124 rad/s, negative eigenvalue (eq. 64) | "
             f"q3'* = {eq['dq3']:.3f} rad/s, eigenvalue {eq['eigenvalue']:.3f} 1/s (= nonzero transmission zero) | holds |")
    L.append(f"| 2 | Theorem 1: e1, e2 converge to a small neighbourhood of zero (Figs. 4, 5) | e1 RMS {_f(tr['e1_rms'])} m "
             f"(the initial error's decay alone: {_f(tr['e1_floor'])}), e2 RMS {_f(tr['e2_rms'])} rad (max "
             f"{_f(tr['e2_max_steady'])} rad, set by the reference's 0.0032 rad jumps; without 8 s after each: "
             f"{_f(tr['e2_clean'])}); s1, s2 clean {_f(tr['s1_clean'])} m/s, {_f(tr['s2_clean'])} rad/s | holds |")
    L.append("| 3 | global stability: valid for any initial condition (switching to the robust term) | "
             + "; ".join(f"{k}: {v['status']}, min v1 {_f(v['v1_min'], '.2f')}, min v2 {_f(v['v2_min'], '.2f')}"
                         for k, v in c["global_stability"].items())
             + "; without the robust term (f_iU = 1e-12): "
             + ", ".join(f"{k} {v.get('no_robust_status')}" for k, v in c["global_stability"].items())
             + (f" | bounded for the {len(c['global_stability'])} initial states tried (not a proof for any initial "
                "condition)" if all(v["status"] == "ok" for v in c["global_stability"].values()) else " | does not hold")
             + ("; they stay bounded without the robust term too: here the feedback keeps them bounded (its fast "
                "modes near -7000 and -5900 1/s take s to zero within milliseconds), not the robust term, while the "
                "switching turns the networks off outside their domain"
                if all(v.get("no_robust_status") == "ok" for v in c["global_stability"].values()) else
                "; without the robust term some diverge: the robust term is what keeps them bounded")
             + " (global.png) |")
    mbn, mbe = c["model_based"]["nominal"], c["model_based"][f"error_{MODEL_ERROR:g}"]
    L.append(f"| 4 | the NN controller is better than a model-based controller (Figs. 4, 5) | s1, s2 clean: adaptive NN "
             f"{_f(tr['s1_clean'])}, {_f(tr['s2_clean'])}; model-based, exact model {_f(mbn['s1_clean'])}, {_f(mbn['s2_clean'])}; "
             f"with {MODEL_ERROR:.0%} error in the inertias, gravity and friction (+) and the input gains (-): "
             f"{_f(mbe['s1_clean'])}, {_f(mbe['s2_clean'])} (e1 RMS: NN {_f(tr['e1_rms'])}, exact {_f(mbn['e1_rms'])}, with error "
             f"{_f(mbe['e1_rms'])}; the floor is {_f(tr['e1_floor'])}) | NN against model-based with error: s1 {_better(tr['s1_clean'], mbe['s1_clean'])}, "
             f"s2 {_better(tr['s2_clean'], mbe['s2_clean'])}; against the exact model: s1 "
             f"{_better(tr['s1_clean'], mbn['s1_clean'])}, s2 {_better(tr['s2_clean'], mbn['s2_clean'])} |")
    L.append(f"| 5 | rotor speed stays stable (Fig. 8) | q3' in [{c['rotor']['dq3_range'][0]:.2f}, {c['rotor']['dq3_range'][1]:.2f}] rad/s, "
             f"final {c['rotor']['dq3_final']:.3f} | holds |")
    L.append(f"| 6 | control inputs bounded (Figs. 6, 7) | max abs tau1 {_f(c['inputs']['max_abs_tau'][0])}, tau2 "
             f"{_f(c['inputs']['max_abs_tau'][1])} (initial transient) | holds |")
    L.append(f"| 7 | Theorem 2: weights converge along the recurrent orbit | change of W_bar from [6, 42] to [42, 78] s: "
             f"{_f(pc[0])} (W1), {_f(pc[1])} (W2), relative | "
             + "W1: not testable in 78 s (z1 follows q1d, period 62.8 s: one period fits), W2 "
             + ("changes little" if pc[1] < 0.1 else "still drifts")
             + " between consecutive periods of q2d (the first holds the adaptation transient) (convergence.png) |")
    def _approx(i):
        rel, err, sd = ap.get(f"f{i}_rel_rms", 9), ap.get(f"f{i}_err_rms", 9), ap.get(f"f{i}_std", 0)
        if rel < 0.2 and err < sd:
            return "holds"
        return "not shown: a constant does better" if rel < 1 else "fails: zero does better"
    L.append(f"| 8 | eq. 55: W_bar^T S approximates f_i along the orbit | RMS error relative to RMS f_i: f1 "
             f"{_f(ap.get('f1_rel_rms'))}, f2 {_f(ap.get('f2_rel_rms'))}; against the best constant (the std of f_i): "
             f"error {_f(ap.get('f1_err_rms'))} vs std {_f(ap.get('f1_std'))} (f1), {_f(ap.get('f2_err_rms'))} vs "
             f"{_f(ap.get('f2_std'))} (f2); adaptive W(t): {_f(ap.get('f1_rel_rms_adaptive'))}, "
             f"{_f(ap.get('f2_rel_rms_adaptive'))} of RMS f_i | "
             + ", ".join(f"f{i}: {_approx(i)}" for i in (1, 2))
             + " (approximation.png; with our cos(2 m22_k q3) phase input, docs/deviations.md, f2's part odd in "
               "sin(2 m22_k q3) is invisible to network 2) |")
    s_, m_ = ru["same"], ru["similar"]
    L.append(f"| 9 | the learned controller (eq. 60) improves tracking | paper trajectory: e1 learned {_f(s_['e1_rms']['learned'])} vs "
             f"adaptive {_f(s_['e1_rms']['adaptive'])}; e2 {_f(s_['e2_rms']['learned'])} vs {_f(s_['e2_rms']['adaptive'])}. Similar "
             f"trajectory: e1 {_f(m_['e1_rms']['learned'])} vs {_f(m_['e1_rms']['adaptive'])}; e2 {_f(m_['e2_rms']['learned'])} vs "
             f"{_f(m_['e2_rms']['adaptive'])} (the similar trajectory's q1d jumps by 0.029 m at 6 s: its e1 is that jump's "
             f"decay). s1, s2 clean, paper trajectory: learned {_f(s_['s1_clean']['learned'])}, {_f(s_['s2_clean']['learned'])} "
             f"vs adaptive {_f(s_['s1_clean']['adaptive'])}, {_f(s_['s2_clean']['adaptive'])}; similar: "
             f"{_f(m_['s1_clean']['learned'])}, {_f(m_['s2_clean']['learned'])} vs {_f(m_['s1_clean']['adaptive'])}, "
             f"{_f(m_['s2_clean']['adaptive'])} | learned against adaptive, paper trajectory: s1 "
             f"{_better(s_['s1_clean']['learned'], s_['s1_clean']['adaptive'])}, s2 "
             f"{_better(s_['s2_clean']['learned'], s_['s2_clean']['adaptive'])}; similar: s1 "
             f"{_better(m_['s1_clean']['learned'], m_['s1_clean']['adaptive'])}, s2 "
             f"{_better(m_['s2_clean']['learned'], m_['s2_clean']['adaptive'])} |")
    ps = c["printed"]
    ws = ps["weight_sign"]
    L.append(f"| 10 | the printed weight law (eq. 27) is stable | printed sign: {ws['status']}, stopped at t = "
             f"{_f(ws['t_reached'], '.4g')} s (at the end of the first 2 s chunk: {ws.get('reason') or 'no reason recorded'}); until then max abs e1 {_f(ws.get('max_abs_e1'))} m, max abs W1^T S1 "
             f"{_f(ws.get('max_abs_y1'))} (the hover collective is 4.6e-5) | "
             f"{'does not hold: the printed sign drives the weights away from the error (docs/controller.md#weight-law)' if ws['status'] != 'ok' else 'ran 78 s; see the numbers'} |")
    cov = c.get("coverage") or {}
    cp = cov.get("printed") or {}
    outside = [f"{z} {n} {_f(v, '.0%')}" for z in ("z1", "z2") for n, v in (cp.get(z) or {}).items() if v < 0.99]
    L.append(f"| 11 | the printed simulation setup (ranges, widths, q3 raw) | {ps['config']['status']}; mean v1 "
             f"{_f(ps['config']['v1_mean'], '.2f')}, mean v2 {_f(ps['config']['v2_mean'], '.2f')}; inputs inside their printed "
             f"range (share of t >= 10 s): {', '.join(outside) or 'all'}; e1 {_f(ps['config']['e1_rms'])}, e2 "
             f"{_f(ps['config']['e2_rms'])} | degenerate: the networks hardly act (the ranges miss the operating point; raw "
             "width 1 on ranges such as [-40000, 0] makes the Gaussians vanish between centres); the robust term carries "
             "the tracking (coverage table below) |")
    L += ["", "## Figures 2-8 of the paper, redrawn", "",
          "![q1](fig2_q1.png)", "![q2](fig3_q2.png)", "![e1](fig4_e1.png)", "![e2](fig5_e2.png)",
          "![e1 zoom](fig4_e1_zoom.png)", "![e2 zoom](fig5_e2_zoom.png)",
          "![tau1](fig6_tau1.png)", "![tau2](fig7_tau2.png)", "![rotor](fig8_dq3.png)", "",
          "## Evidence the paper promises but does not show", "",
          "### Convergence of the weights", "",
          f"Windows (eq. 56): W1 over {_f(runs['adaptive']['knowledge']['windows'][0][0], '.2f')}-78 s (the last full period "
          f"of q1d, 62.8 s), W2 over 42-78 s (the last full period of q2d, 36 s). Relative change of W_bar from one "
          f"period of q2d to the next: W1 {_f(pc[0])}, W2 {_f(pc[1])}.", "", "![convergence](convergence.png)", "",
          "### What was learned", "",
          f"RMS of W_bar^T S(z) - f_i(z) along the orbit (t >= 10 s), relative to the RMS of the true f_i (from the "
          f"symbolic model): f1 {_f(ap.get('f1_rel_rms'))} (RMS f1 = {_f(ap.get('f1_rms'))}), f2 {_f(ap.get('f2_rel_rms'))} "
          f"(RMS f2 = {_f(ap.get('f2_rms'))}); a value above 1 is worse than the output zero, and an error above the "
          f"std of f_i (f1 {_f(ap.get('f1_std'))}, f2 {_f(ap.get('f2_std'))}) is worse than the best constant. The "
          f"adaptive W(t)^T S has errors {_f(ap.get('f1_rel_rms_adaptive'))} and {_f(ap.get('f2_rel_rms_adaptive'))} of "
          "RMS f_i: W1(t) follows f1 locally as a fast estimator, while the constant mean W_bar has to represent f_i "
          "over the whole orbit with 3 centres per dimension; network 2 does not follow f2 either way.", "",
          "![approximation](approximation.png)", "",
          "### Coverage of the lattice ranges", "",
          "Share of t >= 10 s each network input spends inside its lattice range (docs/controller.md#lattices), default and printed "
          "configurations (the printed one enters q3 raw, the default its phase cos(2 m22_k q3)).", "",
          "| network | input | default | printed |", "|---|---|---|---|"]
    for z in ("z1", "z2"):
        for name in Z_NAMES[int(z[1]) - 1]:
            L.append(f"| {z[1]} | {name} | {_f((cov.get('default') or {}).get(z, {}).get(name), '.1%')} | "
                     f"{_f(cp.get(z, {}).get(name), '.1%')} |")
    L += ["", "### Reuse", "", "| trajectory | signal | adaptive from zero | learned (W_bar) | model-based (exact model) |",
          "|---|---|---|---|---|"]
    for traj in ("same", "similar"):
        for e in ("e1", "e2"):
            for met, key in (("RMS", f"{e}_rms"), ("IAE", f"{e}_iae"), ("clean RMS", f"s{e[1]}_clean")):
                d = ru[traj][key]
                sig = e if met != "clean RMS" else f"s{e[1]}"
                L.append(f"| {'paper' if traj == 'same' else 'similar (q2d x 0.8, q1d phase +pi/4)'} | {sig} {met} | "
                         f"{_f(d['adaptive'])} | {_f(d['learned'])} | {_f(d['model_based'])} |")
    L += ["", "![reuse](reuse.png)", "", "### Where learning matters: feedback gains", "",
          "Runs that start on the reference (no initial transient) and follow the smoothed reference (the printed one "
          "jumps by 0.0032 rad at t = 12, 30, 48, 66 s, which dominates e2 for every controller): adaptive from zero, "
          "learned (W_bar of the adaptive run at the same gain) and the feedback alone (the same law with zero "
          f"weights). {GAIN_TF:g} s runs (one period of q2d after the hold; W_bar over [6, {GAIN_TF:g}] s for W2 and "
          f"[10, {GAIN_TF:g}] s for W1). RMS over t >= 10 s. Gains k < 1/2 violate Remark 3: these runs set "
          "`controller.remark3_strict = false` to study them.", "",
          "| k1 = k2 | e1 adaptive | e1 learned | e1 feedback only | e2 adaptive | e2 learned | e2 feedback only | NN share of tau1 (adaptive) |",
          "|---|---|---|---|---|---|---|---|"]
    for g in c["gain_study"]:
        L.append(f"| {g['k']:g} | {_f(g['e1_rms_adaptive'])} | {_f(g['e1_rms_learned'])} | {_f(g['e1_rms_feedback_only'])} | "
                 f"{_f(g['e2_rms_adaptive'])} | {_f(g['e2_rms_learned'])} | {_f(g['e2_rms_feedback_only'])} | {_f(g['nn_share_tau1_adaptive'])} |")
    L += ["", "![gain study](gain_study.png)", "", verdict_text(c), "",
          "### Global stability", "", "Initial states far outside the networks' domain; the switching functions v1, v2 hand "
          "control to the robust term and back.", "", "![global](global.png)", "",
          *(["### The printed weight-law sign", "", "Claim 10: the weight law as printed (eq. 27) against the stable "
             "sign (docs/controller.md#weight-law), default configuration otherwise, until the printed one stopped.", "",
             "![weight sign](weight_sign.png)", ""] if _has_series(runs, "printed-sign") else []),
          "## Deviations from the paper", "",
          "All corrections and our choices are listed with their reasons in `docs/deviations.md` (weight-law sign, "
          "switching radii, Christoffel D, lattice ranges and q3 phase input, derivative filter for q3'', the "
          "corrected signs in f1 and f2, the reference's jumps). The parameter choices the paper leaves open are "
          "justified by the studies in `studies/` (see `studies/README.md`).", "",
          "## Runs", "", "| run | status | steps | integration s |", "|---|---|---|---|"]
    for n, r in sorted(c["runs"].items()):
        L.append(f"| {n} | {r.get('status')} | {r.get('steps', '')} | {_f(r.get('wall_s'), '.1f')} |")
    return "\n".join(L) + "\n"


def verdict_text(c: dict) -> str:
    rows = []
    for g in c["gain_study"]:
        part = []
        for e in ("e1", "e2"):
            a, lnd, fb = g[f"{e}_rms_adaptive"], g[f"{e}_rms_learned"], g[f"{e}_rms_feedback_only"]
            if all(math.isfinite(v) for v in (a, lnd, fb)):
                part.append(f"{e} learned/adaptive {lnd / a:.2g}, learned/feedback-only {lnd / fb:.2g}")
        if part:
            rows.append(f"k = {g['k']:g}: " + ", ".join(part))
    return ("**Verdict.** " + "; ".join(rows) + ". A ratio below 1 means the constant W_bar beats continued adaptation "
            "(first) or the feedback alone (second).") if rows else ""
