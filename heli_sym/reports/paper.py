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
from ..config import NAMED, load_config
from ..control.networks import NetworkSpec
from ..io import atomic_write_text
from ..knowledge import Q1D_PERIOD, Q2D_PERIOD, Knowledge, default_windows, window_mean
from ..learning import lattice_bounds, network_output, orbit_inputs, orbit_truth
from ..model.signals import labels
from ..sim.metrics import E_CLEAN_S, S_CLEAN_S, error_metrics, finite_or_none, masked_rms, steady_mask, time_weights
from . import learning as dl_report
from .learning import ON_REF, SIMILAR, gain_sets as _gain_sets
from .figures import figure_legend, legend_above, new_figure, savefig_atomic, unit_scale

GAINS = (1.0, 0.1, 0.01, 0.001)
FAR = {"q2=+3pi": "initial.q=[-0.15, 9.42477796076938, -3.141592653589793]",
       "q2=-3pi": "initial.q=[-0.15, -9.42477796076938, -3.141592653589793]",
       "q1=+1": "initial.q=[1.0, -3.141592653589793, -3.141592653589793]",
       "q1=-1": "initial.q=[-1.0, -3.141592653589793, -3.141592653589793]"}
NO_ROBUST = ["controller.f1U=1e-12", "controller.f2U=1e-12"]  # the robust term off (its bound ~0)
MODEL_ERROR = 0.2
GAIN_TF = 42.0   # the gain study runs one period of q2d after the 6 s hold (W_bar over [6, 42] s)
FAR_TF = 15.0    # far initial states: the hand-over happens within the first seconds
RATE_GAINS = (1.0, 0.1, 0.01)   # the sample-rate section: the lowest stable rate of the sampled loop at these gains
RATE_TF = 14.0   # its runs: the hold and the first rise of q2d, on the gain study's setup
STEADY = 10.0

_BACKEND: dict = {}   # (backend name, NetworkSpec) -> backend, one each per worker process


def _backend(spec: NetworkSpec, name: str = "c"):
    """The worker's backend ``name`` ('c' or 'numpy') of the networks' specification ``spec``
    (built or loaded once)."""
    if (name, spec) not in _BACKEND:
        from ..sim.run import make_backend
        _BACKEND[(name, spec)] = make_backend(name, spec)
    return _BACKEND[(name, spec)]


# --- one run in a worker --------------------------------------------------------------------
def _rms(t, e, t0=STEADY):
    return error_metrics(t, e, t0)


def _orbit_outputs(res, W1, W2):
    """W^T S(z) and the true f_i along the logged samples of a run (chunked NumPy)."""
    spec = res.cfg.networks
    inp = res.cfg.packed
    z1, z2 = orbit_inputs(res)
    f1, f2 = orbit_truth(res)
    return (network_output(W1, z1, inp["lat1"], spec[0].centres), network_output(W2, z2, inp["lat2"], spec[1].centres),
            f1, f2)


def z_names(spec: NetworkSpec) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The labels of each network's inputs (model.signals.labels), in lattice order."""
    return tuple(labels(net.inputs) for net in spec.nets)



def coverage(res) -> dict:
    """Share of time (t >= 10 s) each network input spends inside its lattice range
    (docs/controller.md#lattices), {"z1": {label: share}, "z2": {...}}, keyed by the labels of
    the run's network inputs (``res.cfg.networks``)."""
    inp = res.cfg.packed
    spec = res.cfg.networks
    z = orbit_inputs(res)
    m = steady_mask(res.t, STEADY)
    w = time_weights(res.t) * m
    out = {}
    for n, (Z, lat, names) in enumerate(zip(z, (inp["lat1"], inp["lat2"]), z_names(spec))):
        lo, hi = lattice_bounds(lat, spec[n].centres)
        tol = 1e-12 * np.maximum(np.abs(lo), np.abs(hi))
        inside = (Z >= (lo - tol)) & (Z <= (hi + tol))
        out[f"z{n + 1}"] = {name: float(np.sum(w * inside[:, j]) / max(w.sum(), 1e-300))
                            for j, name in enumerate(names)}
    return out


def rate_job(spec: dict) -> dict:
    """The lowest sample rate at which the sampled-data loop (the exported controller, its inputs
    held on the plant) stays stable at one gain, bisected to 10 % (runs in a worker)."""
    from ..embedded.sampled import stability_limit

    t0 = time.perf_counter()
    cfg = load_config(spec.get("config", "default"), spec.get("sets", []))
    lim = stability_limit(cfg, spec["t_final"], tol=1.1)
    return {"name": spec["name"], "status": "ok", "k": spec["rate_k"], "steps": len(lim["trials"]), "t_final": spec["t_final"],
            "wall_s": time.perf_counter() - t0, "job_s": time.perf_counter() - t0,
            **{k: lim[k] for k in ("estimate_hz", "lambda", "stable_hz", "unstable_hz")}}


def job(spec: dict) -> dict:
    """Run one closed loop and reduce it to what the report needs (runs in a worker)."""
    from ..sim.run import run
    if "rate_k" in spec:
        return rate_job(spec)
    if "dl" in spec:
        return dl_report.job(spec)
    cfg = load_config(spec.get("config", "default"), spec.get("sets", []))
    kn = spec.get("knowledge")
    if kn is not None:
        kn = Knowledge(np.asarray(kn["W1"]), np.asarray(kn["W2"]), cfg, kn.get("windows", []))
    t0 = time.perf_counter()
    res = run(cfg, _backend(cfg.networks, spec.get("backend", "c")), t_final=spec.get("t_final"), knowledge=kn, sync_dt=spec.get("sync", 1.0))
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
def phase1(tf: float | None = None, gains=GAINS, far_tf: float = FAR_TF, gain_tf: float | None = GAIN_TF,
           rate_tf: float = RATE_TF) -> list[dict]:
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
    jobs += [{"name": f"rate/{k:g}", "rate_k": k, "sets": ON_REF + _gain_sets(k), "t_final": rate_tf}
             for k in RATE_GAINS]
    # the same starts without the robust term: does the switching design keep them bounded, or the feedback?
    jobs += [{"name": f"global/{k}/no-robust", "sets": [v] + NO_ROBUST, "t_final": far_tf, "series": False}
             for k, v in FAR.items()]
    return jobs


def with_base(jobs: list[dict], config: str = "default", backend: str = "c") -> list[dict]:
    """The jobs on the base configuration ``config`` (a name or a TOML file) and ``backend``,
    except those that name their own configuration (the printed setup)."""
    return [{"config": config, **j, "backend": backend} for j in jobs]


def phase2(p1: dict, tf: float | None = None, gains=GAINS, gain_tf: float | None = GAIN_TF,
           config: str = "default") -> list[dict]:
    kn = p1["adaptive"]["knowledge"]
    n1, n2 = load_config(config, ON_REF).networks.nodes   # the gain runs' networks
    zero = {"W1": np.zeros(n1), "W2": np.zeros(n2)}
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


def plan_specs(jobs: list[dict]) -> set[NetworkSpec]:
    """The networks' specifications the jobs' configurations use (one library each)."""
    return {load_config(j.get("config", "default"), j.get("sets", [])).networks for j in jobs}


def _run_all(jobs: list[dict], pool, bar) -> dict:
    # the low-gain runs take the most steps: start them first so the two workers stay busy
    jobs = sorted(jobs, key=lambda j: (not j["name"].startswith("dl/"), not j["name"].startswith("gain/")))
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


def reproduce(out_dir: Path, workers: int = 2, progress: bool = True, quick: bool = False, config: str = "default",
              backend: str = "c") -> dict:
    """Run everything, write the report; return claims.json as a dict.

    ``quick`` runs the same plan on 14 s horizons with two gains: a smoke check of the
    pipeline, not the reproduction. ``config`` is the base configuration of every run but the
    printed setup's (a name or a TOML file; its networks are used throughout) and of the learning
    section's (which tests the named variants default, sincos and designed, docs/learning.md),
    ``backend`` the backend ('c', or 'numpy': about 200 times slower)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs, claims, ana = collect(workers, progress, quick, config, backend)
    claims["wall_s"] = time.perf_counter() - t0
    kn = runs["adaptive"]["knowledge"]
    Knowledge(kn["W1"], kn["W2"], load_config(config), kn["windows"]).save(out_dir / "knowledge.h5")
    figures(runs, out_dir, claims)
    atomic_write_text(out_dir / "claims.json", json.dumps(finite_or_none(claims), indent=2) + "\n")
    atomic_write_text(out_dir / "REPORT.md", report(runs, claims, ana))
    return claims


def collect(workers: int = 2, progress: bool = True, quick: bool = False, config: str = "default",
            backend: str = "c") -> tuple[dict, dict, dict]:
    """Run the plan on the base configuration ``config`` with ``backend`` and reduce it: (runs,
    claims, analysis); writes nothing. ``claims`` holds ``quick``, ``config`` and ``wall_s``
    (the time of the runs and the analysis)."""
    from ..codegen import build_library

    t0 = time.perf_counter()
    tf, gains, far_tf, gain_tf = (14.0, (1.0, 0.01), 3.0, 14.0) if quick else (None, GAINS, FAR_TF, GAIN_TF)
    config = str(Path(config).resolve()) if config not in NAMED else config   # the workers' cwd may differ
    dl_plan = dl_report.QUICK_PLAN if quick else dl_report.OUTPUT_PLAN
    j1 = with_base(phase1(tf, gains, far_tf, gain_tf, rate_tf=2.0 if quick else RATE_TF), config, backend)
    j1 += dl_report.learn_jobs(dl_plan, backend)
    # compile once per specification before the workers start; they load the cached libraries
    if backend == "c":
        for spec in sorted(plan_specs(j1), key=NetworkSpec.tag):
            build_library(spec)
    # spawned workers inherit the environment: one BLAS thread each, so two workers share two cores
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm
        n_dl = dl_report.compare_count(dl_plan)   # the learning jobs are in j1
        bar = tqdm(total=len(j1) + 2 + 2 * len(gains) + n_dl, desc="paper", unit="run", file=sys.stderr)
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
        j2 = with_base(phase2(r1, tf, gains, gain_tf, config), config, backend) + dl_report.compare_jobs(dl_plan, r1, backend)
        r2 = _run_all(j2, pool, bar)
    if bar is not None:
        bar.close()
    runs = r1 | r2
    from ..model.analysis import analyze
    from ..model.plant import plant

    P = plant()
    ana = analyze(P, P.pvec())
    claims = build_claims(runs, ana, gains, config)
    claims["dl"] = dl_report.dl_claims(runs, dl_plan)
    claims["quick"] = quick
    claims["backend"] = backend
    claims["wall_s"] = time.perf_counter() - t0
    return runs, claims, ana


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


def _first(run: dict, key: str) -> float:
    """The first logged sample of signal ``key`` of a run (NaN if it has no series)."""
    v = (run.get("series") or {}).get(key) or []
    return float(v[0]) if len(v) else float("nan")


def build_claims(runs: dict, ana: dict, gains=GAINS, config: str = "default") -> dict:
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
    c = {
        "version": __version__,
        "reuse": reuse,
        "approximation": ad.get("approximation", {}),
        "gain_study": gain,
        "convergence": {k: ad["convergence"].get(k) for k in ("period_change", "W1_norm", "W2_norm")},
        "global_stability": glob,
        "model_based": {"nominal": {k: _m(runs, "model-based", k) for k in CMP},
                        f"error_{MODEL_ERROR:g}": {k: _m(runs, "model-based-error", k) for k in CMP}},
        "coverage": {"default": ad.get("coverage"), "printed": runs["printed-config"].get("coverage")},
        "networks": {"default": load_config(config).networks.to_dict(), "printed": load_config("printed").networks.to_dict()},
        "config": load_config(config).name,
        "equilibrium": {"dq3": ana["equilibrium"]["dq3"], "eigenvalue": ana["eigenvalue"],
                        "tau1": ana["equilibrium"].get("tau1")},
        "rotor": {"dq3_final": _m(runs, "adaptive", "dq3_final"), "dq3_range": ad["metrics"]["dq3_range"]},
        "inputs": {"max_abs_tau": ad["metrics"]["max_abs_tau"]},
        "sample_rate": {f"{r['k']:g}": {k: r.get(k) for k in ("estimate_hz", "lambda", "stable_hz", "unstable_hz", "t_final")}
                        for n, r in runs.items() if n.startswith("rate/") and r.get("status") == "ok"},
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
                     "nn_share_tau1": _m(runs, "adaptive", "nn_share_tau1"), "nn_share_tau2": _m(runs, "adaptive", "nn_share_tau2"),
                     "e1_initial": _first(ad, "e1"), "e2_initial": _first(ad, "e2")},
        "runs": {n: {k: r.get(k) for k in ("status", "steps", "wall_s", "job_s", "t_reached", "reason") if k in r}
                 for n, r in sorted(runs.items())},
    }
    c["verdicts"] = claim_verdicts(c)
    return c


# --- figures -----------------------------------------------------------------------------------
# axis labels without a unit: the switching functions (their value is a share, 0 to 1) and the
# category axes; every other label names its unit in parentheses (tests/test_figures.py checks it)
DIMENSIONLESS = ("v1", "v2", "error measure")
ZOOM_T = 1.0  # the zoomed panels of Figs. 6 and 7 start here, after the t = 0 spike


def _series(runs: dict, name: str):
    s = runs.get(name, {}).get("series")
    return s if s and len(s.get("t", [])) else None


def _time_figure(title, ylabel, curves, logy=False, hline=None):
    """One panel over t; ``curves`` = (t, y, label, style); legend above the axes."""
    fig, ax = new_figure()
    for tt, y, lab, sty in curves:
        ax.plot(tt, y, sty, label=lab, lw=1)
    if hline is not None:
        ax.axhline(hline[0], color="0.4", ls=":", lw=1, label=hline[1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    legend_above(ax, ncol=4)
    fig.suptitle(title, fontsize=11)
    return fig


def _input_figure(t, u, name, title, level=None, clip: float | None = None):
    """A control input: the whole run (its t = 0 spike) and, below, t >= ZOOM_T scaled so the
    steady part shows; ``clip`` (a percentile, e.g. 2) cuts the zoom's y range to the
    [clip, 100 - clip] percentiles, so short spikes leave it (the top panel shows them)."""
    fig, axs = new_figure(2, 1, figsize=(7.5, 5.4))
    t, u = np.asarray(t), np.asarray(u)
    m = t >= ZOOM_T
    z = u[m]
    if clip is not None:
        lo, hi = np.percentile(z, [clip, 100 - clip])
        pad = 0.25 * (hi - lo) or 1e-12
        lo, hi = lo - pad, hi + pad
        z = np.clip(z, lo, hi)
    k, unit = unit_scale(np.concatenate([z, [] if level is None else [level[0]]]))
    axs[0].plot(t, u, "C0-", lw=1, label=f"{name}, whole run")
    axs[1].plot(t[m], u[m] * k, "C0-", lw=1,
                label=f"{name}, t >= {ZOOM_T:g} s (zoom" + (", spikes cut)" if clip is not None else ")"))
    if clip is not None:
        axs[1].set_ylim(lo * k, hi * k)
    if level is not None:
        for ax, kk in ((axs[0], 1.0), (axs[1], k)):
            ax.axhline(level[0] * kk, color="C3", ls="--", lw=1, label=level[1])
    axs[0].set_ylabel(f"{name} (1)")
    axs[1].set_ylabel(f"{name} ({unit})")
    axs[1].set_xlim(axs[0].get_xlim())
    for ax in axs:
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        legend_above(ax, ncol=3)
    fig.suptitle(title, fontsize=11)
    return fig


def figure_list(runs: dict, claims: dict):
    """Yield (file name, matplotlib figure) for every figure of the report, in report order;
    the caller saves and closes each. Figures whose runs are missing are left out."""

    ad, mb = runs["adaptive"]["series"], _series(runs, "model-based")
    ln = _series(runs, "learned")
    t = np.array(ad["t"])
    tm = np.array(mb["t"]) if mb else t
    eq = claims.get("equilibrium", {})
    yield "fig2_q1.png", _time_figure("Fig. 2: tracking of q1", "q1 (m)",
                                      [(t, ad["q1d"], "q1d (reference)", "k--"), (t, ad["q1"], "q1, adaptive NN", "C0-")])
    yield "fig3_q2.png", _time_figure("Fig. 3: tracking of q2", "q2 (rad)",
                                      [(t, ad["q2d"], "q2d (reference)", "k--"), (t, ad["q2"], "q2, adaptive NN", "C0-")])
    for name, e, unit, num in (("fig4_e1.png", "e1", "m", 4), ("fig5_e2.png", "e2", "rad", 5)):
        yield name, _time_figure(f"Fig. {num}: tracking error {e} (log scale)", f"|{e}| ({unit})",
                                 [(t, np.abs(ad[e]) + 1e-12, "adaptive NN", "C0-")]
                                 + ([(tm, np.abs(mb[e]) + 1e-12, "model-based (exact model)", "C3-")] if mb else []),
                                 logy=True)
    for name, e, unit in (("fig4_e1_zoom.png", "e1", "m"), ("fig5_e2_zoom.png", "e2", "rad")):
        curves = [(t, ad[e], "adaptive NN", "C0-")]
        if mb:
            curves.append((tm, mb[e], "model-based (exact model)", "C3-"))
        if ln:
            curves.append((np.array(ln["t"]), ln[e], "learned (constant W_bar)", "C2-"))
        curves = [(np.asarray(tt)[np.asarray(tt) >= STEADY], np.asarray(y)[np.asarray(tt) >= STEADY], lab, sty)
                  for tt, y, lab, sty in curves]
        k, u = unit_scale(np.concatenate([c[1] for c in curves]), unit)
        yield name, _time_figure(f"{e} after the transient (t >= {STEADY:g} s)", f"{e} ({u})",
                                 [(tt, y * k, lb, sty) for tt, y, lb, sty in curves])
    lvl = eq.get("tau1")
    yield "fig6_tau1.png", _input_figure(t, ad["tau1"], "tau1", "Fig. 6: control input tau1 (main collective)",
                                         None if lvl is None else (lvl, f"hover collective tau1* = {lvl:.3g}"))
    yield "fig7_tau2.png", _input_figure(t, ad["tau2"], "tau2", "Fig. 7: control input tau2 (tail collective)", clip=2.0)
    dq = eq.get("dq3")
    yield "fig8_dq3.png", _time_figure("Fig. 8: main rotor speed", "q3' (rad/s)", [(t, ad["dq3"], "q3', adaptive NN", "C0-")],
                                       hline=None if dq is None else (dq, f"zero-dynamics equilibrium {dq:.2f} rad/s"))
    # convergence of the weights
    cv = runs["adaptive"]["convergence"]
    wins = runs["adaptive"].get("knowledge", {}).get("windows") or []
    fig, ax = new_figure()
    ax.semilogy(cv["t"], np.array(cv["dW1"]) / cv["W1_norm"], "C0-", label="W1: |W1(t) - W1_bar| / |W1_bar|")
    ax.semilogy(cv["t"], np.array(cv["dW2"]) / cv["W2_norm"], "C1-", label="W2: |W2(t) - W2_bar| / |W2_bar|")
    for w, c, nm in zip(wins, ("C0", "C1"), ("W1", "W2")):
        ax.axvspan(w[0], w[1], color=c, alpha=0.08 if nm == "W1" else 0.12, lw=0, label=f"{nm}_bar window {w[0]:.1f}-{w[1]:.0f} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("relative distance to the window mean (1)")
    ax.grid(alpha=0.3)
    legend_above(ax, ncol=2)
    fig.suptitle("Convergence of the weights towards their window mean W_bar (eq. 56)", fontsize=11)
    yield "convergence.png", fig
    # approximation along the orbit
    ap = runs["adaptive"].get("approx_series")
    if ap:
        fig, axs = new_figure(2, 1, figsize=(7.5, 5.8), sharex=True)
        for ax, i in zip(axs, (1, 2)):
            lo, hi = np.percentile(ap[f"f{i}"], [1, 99])
            pad = (hi - lo) * 0.5 + 1e-9
            lo, hi = lo - pad, hi + pad
            k, u = unit_scale([lo, hi])
            ax.plot(ap["t"], np.asarray(ap[f"f{i}"]) * k, "k-", lw=1, label="true f_i(z_i) (symbolic model)")
            ax.plot(ap["t"], np.asarray(ap[f"y{i}bar"]) * k, "C2-", lw=1, label="W_bar_i^T S_i(z_i) (stored, constant)")
            ax.plot(ap["t"], np.asarray(ap[f"y{i}"]) * k, "C0:", lw=1, label="W_i(t)^T S_i(z_i) (adaptive)")
            ax.set_ylabel(f"f{i} ({u}, like tau{i})")
            ax.set_ylim(lo * k, hi * k)
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel("t (s)")
        figure_legend(fig, axs[0])
        fig.suptitle("What was learned: network outputs against the true unknown functions", fontsize=11)
        yield "approximation.png", fig
    # global stability: v1, v2, |e1|, |e2| on separate axes; the mirrored starts solid and dashed
    styles = {"q2=+3pi": ("C0", "-", 2.8, 0.55), "q2=-3pi": ("C1", "--", 1.2, 1.0),
              "q1=+1": ("C2", "-", 2.8, 0.55), "q1=-1": ("C3", "--", 1.2, 1.0)}
    names = {"q2=+3pi": "q2(0) = +3 pi (solid)", "q2=-3pi": "q2(0) = -3 pi (dashed)",
             "q1=+1": "q1(0) = +1 m (solid)", "q1=-1": "q1(0) = -1 m (dashed)"}
    fig, axs = new_figure(4, 1, figsize=(7.5, 8.2), sharex=True)
    for k in FAR:
        s = _series(runs, f"global/{k}")
        if not s:
            continue
        c, ls, lw, al = styles.get(k, (None, "-", 1.0, 1.0))
        kw = {"color": c, "ls": ls, "lw": lw, "alpha": al, "label": names.get(k, k)}
        axs[0].plot(s["t"], s["v1"], **kw)
        axs[1].plot(s["t"], s["v2"], **kw)
        axs[2].semilogy(s["t"], np.abs(s["e1"]) + 1e-12, **kw)
        axs[3].semilogy(s["t"], np.abs(s["e2"]) + 1e-12, **kw)
    for ax, lab in zip(axs, ("v1", "v2", "|e1| (m)", "|e2| (rad)")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    for ax in axs[:2]:
        ax.set_ylim(-0.08, 1.08)
    axs[-1].set_xlabel("t (s)")
    figure_legend(fig, axs[0], ncol=2)
    fig.suptitle("Global stability: starts far outside the networks' domain", fontsize=11)
    yield "global.png", fig
    # the printed weight-law sign against the stable one, over the time the printed one ran
    ps_ = _series(runs, "printed-sign")
    if ps_:
        tp = np.array(ps_["t"])
        sel = t <= tp[-1]
        pos = lambda y: np.where(np.abs(y) > 0, np.abs(y), np.nan)  # noqa: E731  (log axes: no fake floor)
        fig, axs = new_figure(2, 1, figsize=(7.5, 5.4), sharex=True)
        for ax, k, lab in ((axs[0], "e1", "|e1| (m)"), (axs[1], "y1", "|W1^T S1| (1, like tau1)")):
            ax.semilogy(t[sel], pos(np.array(ad[k])[sel]), "C0-", lw=1, label="stable sign (ours, docs/controller.md#weight-law)")
            ax.semilogy(tp, pos(np.array(ps_[k])), "C3-", lw=1, label="printed sign (eq. 27)")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        if lvl is not None:
            axs[1].axhline(abs(lvl), color="0.3", ls=":", lw=1, label=f"hover collective |tau1*| = {abs(lvl):.2g}")
        axs[1].set_xlabel("t (s)")
        h0, l0 = axs[0].get_legend_handles_labels()
        h1, l1 = axs[1].get_legend_handles_labels()
        fig.legend(h0 + h1[2:], l0 + l1[2:], loc="outside lower center", ncol=2, fontsize=8, frameon=False)
        fig.suptitle("The printed weight-law sign: the network output grows, the error with it", fontsize=11)
        yield "weight_sign.png", fig
    # gain study
    g = claims["gain_study"]
    fig, axs = new_figure(1, 2, figsize=(9, 4.0))
    for ax, e, unit in zip(axs, ("e1", "e2"), ("m", "rad")):
        for lab, key, sty in (("adaptive from zero", f"{e}_rms_adaptive", "C0o-"), ("learned (W_bar)", f"{e}_rms_learned", "C2s-"),
                              ("feedback only (zero weights)", f"{e}_rms_feedback_only", "C3^-")):
            ax.loglog([r["k"] for r in g], [r[key] for r in g], sty, label=lab)
        ax.set_xlabel("k1 = k2 (s/m, s/rad)")
        ax.set_ylabel(f"{e} RMS over t >= {STEADY:g} s ({unit})")
        ax.grid(alpha=0.3, which="both")
    figure_legend(fig, axs[0])
    fig.suptitle("Reuse across feedback gains (runs start on the reference)", fontsize=11)
    yield "gain_study.png", fig
    # reuse: each controller's measure relative to the adaptive run's (1 = equal)
    ru = claims["reuse"]
    mets = (("e1_rms", "e1 RMS"), ("e2_rms", "e2 RMS"), ("s1_clean", "s1 clean RMS"), ("s2_clean", "s2 clean RMS"))
    ctrl = (("learned", "learned (W_bar)", "C2"), ("model_based", "model-based (exact model)", "C3"))
    fig, axs = new_figure(2, 1, figsize=(7.5, 6.4), sharex=True)
    x = np.arange(len(mets))
    allr = []
    for ax, (traj, title) in zip(axs, (("same", "paper trajectory"), ("similar", "similar trajectory (q2d x 0.8, q1d phase +pi/4)"))):
        for j, (key, lab, col) in enumerate(ctrl):
            r = np.array([_ratio(ru[traj][m][key], ru[traj][m]["adaptive"]) for m, _ in mets])
            allr += [v for v in r if np.isfinite(v) and v > 0]
            bars = ax.bar(x + (j - 0.5) * 0.36, r - 1, bottom=1, width=0.34, color=col, label=lab)
            ax.bar_label(bars, labels=[_ratio_short(v) for v in r], fontsize=7, padding=2)
        ax.axhline(1, color="k", lw=0.8, label="adaptive from zero (= 1)")
        ax.set_yscale("log")
        ax.set_ylabel("RMS / adaptive RMS (1)")
        ax.set_title(title, fontsize=9, loc="left")
        ax.grid(alpha=0.3, axis="y", which="both")
    lo, hi = (min(allr + [1.0]), max(allr + [1.0])) if allr else (0.5, 2.0)
    for ax in axs:
        ax.set_ylim(lo / 6, hi * 6)
    axs[-1].set_xticks(x)
    axs[-1].set_xticklabels([lab for _, lab in mets])
    axs[-1].set_xlabel("error measure")
    figure_legend(fig, axs[0])
    fig.suptitle("Reuse of the stored knowledge: above 1 worse than adaptive, below 1 better", fontsize=11)
    yield "reuse.png", fig
    yield from dl_report.figure_list(runs, claims.get("dl", {"variants": {}}))


def _ratio(a, b) -> float:
    try:
        return float(a) / float(b) if b else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def _ratio_short(r: float) -> str:
    """A bar label: the ratio with two significant digits."""
    return "n/a" if not math.isfinite(r) else (f"{r:.2g}" if r < 10 else _times(r))


def figures(runs: dict, out: Path, claims: dict) -> None:
    """Write every figure of the report into ``out``."""
    for name, fig in figure_list(runs, claims):
        savefig_atomic(fig, out / name)


# --- the report ----------------------------------------------------------------------------
def _f(x, fmt=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


VERDICTS = ("holds", "does not hold", "partly", "not testable")
EQUAL = 0.05      # within 5 % counts as equal
SMALL = 0.01      # claim 2: a steady RMS below 1 % of the initial error is a small neighbourhood
SETTLED = 0.1     # claim 7: W_bar changing less than 10 % from one period of q2d to the next
CLAIMS = {
    1: "rotor zero dynamics: equilibrium q3'* ~ -124 rad/s, negative eigenvalue (eq. 64)",
    2: "Theorem 1: e1, e2 converge to a small neighbourhood of zero (Figs. 4, 5)",
    3: "global stability: valid for any initial condition (switching to the robust term)",
    4: "the NN controller is better than a model-based controller (Figs. 4, 5)",
    5: "rotor speed stays stable (Fig. 8)",
    6: "control inputs bounded (Figs. 6, 7)",
    7: "Theorem 2: weights converge along the recurrent orbit",
    8: "eq. 55: W_bar^T S approximates f_i along the orbit",
    9: "the learned controller (eq. 60) improves tracking",
    10: "the printed weight law (eq. 27) is stable",
    11: "the printed simulation setup (ranges, widths, q3 raw) puts the orbit inside the networks' domain",
}


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _fin(*xs) -> bool:
    return all(math.isfinite(_num(x)) for x in xs)


def _times(r: float) -> str:
    """A factor >= 1 with two significant digits: 1.7, 45, 620, 39,000."""
    return f"{r:.2g}" if r < 10 else f"{float(f'{r:.2g}'):,.0f}"


def _pct(r: float) -> str:
    return "n/a" if not _fin(r) else f"{100 * r:.2g} %"


def compare(a, b, equal: float = EQUAL) -> str:
    """'better', 'worse' or 'equal' of a against b, lower is better (within ``equal``
    relative: 'equal'); 'n/a' when either is missing or b is zero."""
    a, b = _num(a), _num(b)
    if not (_fin(a, b) and b > 0 and a >= 0):
        return "n/a"
    r = a / b
    return "equal" if abs(r - 1) <= equal else ("better" if r < 1 else "worse")


def ratio_text(a, b, equal: float = EQUAL) -> str:
    """a against b, lower is better, as the report writes every ratio: '45x worse',
    '620x better', 'equal (within 5 %)', or 'n/a'."""
    word = compare(a, b, equal)
    if word == "n/a":
        return word
    if word == "equal":
        return f"equal (within {equal:.0%})".replace("%", " %")
    r = _num(a) / _num(b)
    return f"{_times(1 / r)}x better" if word == "better" else f"{_times(r)}x worse"


def _all_better(words) -> str:
    """The verdict of a claim that one thing beats another on every comparison in ``words``."""
    words = list(words)
    if not words or "n/a" in words:
        return "not testable"
    n = words.count("better")
    return "holds" if n == len(words) else ("does not hold" if n == 0 else "partly")


def _share(flags) -> str:
    flags = list(flags)
    return "holds" if flags and all(flags) else ("does not hold" if not any(flags) else "partly")


def claim_verdicts(c: dict) -> list[dict]:
    """One entry per claim: {"claim", "statement", "verdict", "reason"}; the verdict (one of
    VERDICTS) is decided from the measured numbers in ``c`` (claims.json, NaN or None where a
    run is missing), the reason is one line."""
    out = []

    def add(n, verdict, reason):
        assert verdict in VERDICTS, verdict
        out.append({"claim": n, "statement": CLAIMS[n], "verdict": verdict, "reason": reason})

    eq = c.get("equilibrium") or {}
    dq3, ev = _num(eq.get("dq3")), _num(eq.get("eigenvalue"))
    add(1, "not testable" if not _fin(dq3, ev) else _share([abs(dq3 + 124) < 1.5, ev < 0]),
        f"q3'* = {_f(dq3, '.1f')} rad/s, eigenvalue {_f(ev)} 1/s")

    tr = c.get("tracking") or {}
    r1 = _num(tr.get("e1_rms")) / abs(_num(tr.get("e1_initial")) or float("nan"))
    r2 = _num(tr.get("e2_rms")) / abs(_num(tr.get("e2_initial")) or float("nan"))
    add(2, "not testable" if not _fin(r1, r2) else _share([r1 < SMALL, r2 < SMALL]),
        f"RMS over t >= {STEADY:g} s is {_pct(r1)} (e1) and {_pct(r2)} (e2) of the initial error "
        f"(threshold {SMALL:.0%})".replace("%)", " %)"))

    gs = c.get("global_stability") or {}
    ok = [v.get("status") == "ok" for v in gs.values()]
    nr = [v.get("no_robust_status") == "ok" for v in gs.values()]
    add(3, "not testable" if not gs else _share(ok),
        f"{sum(ok)} of {len(ok)} far starts stay bounded (a sample, not a proof); "
        + ("bounded without the robust term too" if nr and all(nr) else f"{len(nr) - sum(nr)} diverge without the robust term"))

    mbn = (c.get("model_based") or {}).get("nominal") or {}
    mbe = (c.get("model_based") or {}).get(f"error_{MODEL_ERROR:g}") or {}
    pairs = [(tr.get(s), m.get(s)) for m in (mbe, mbn) for s in ("s1_clean", "s2_clean")]
    r = [ratio_text(a, b) for a, b in pairs]
    add(4, _all_better(compare(a, b) for a, b in pairs),
        f"s1, s2 clean: {r[0]}, {r[1]} than model-based with {MODEL_ERROR:.0%} model error; {r[2]}, {r[3]} than the "
        "exact model".replace("% model", " % model"))

    ro = c.get("rotor") or {}
    lo, hi = (list(ro.get("dq3_range") or []) + [None, None])[:2]
    fin = _num(ro.get("dq3_final"))
    add(5, "not testable" if not _fin(lo, hi, fin, dq3) else _share([abs(fin - dq3) <= 0.01 * abs(dq3)]),
        f"q3' stays in [{_f(_num(lo), '.2f')}, {_f(_num(hi), '.2f')}] rad/s and ends at {_f(fin, '.2f')} "
        f"(equilibrium {_f(dq3, '.2f')})")

    mt = list((c.get("inputs") or {}).get("max_abs_tau") or [None, None])
    ad_ok = ((c.get("runs") or {}).get("adaptive") or {}).get("status", "ok") == "ok"
    add(6, "not testable" if len(mt) < 2 else _share([_fin(*mt) and ad_ok]),
        f"max abs tau1 {_f(_num(mt[0]))}, tau2 {_f(_num(mt[1]))} over the whole run, finite")

    pc = list((c.get("convergence") or {}).get("period_change") or [None, None])
    if not _fin(pc[1]):
        add(7, "not testable", "needs two periods of q2d (the 78 s runs; the quick plan has 14 s)")
    else:
        add(7, "partly" if _num(pc[1]) < SETTLED else "does not hold",
            f"W2_bar still changes {_pct(_num(pc[1]))} from one q2d period to the next in 78 s (settled: below {SETTLED:.0%}); "
            "W1 not testable (one q1d period fits)".replace("%)", " %)"))

    ap = c.get("approximation") or {}
    parts, flags = [], []
    for i in (1, 2):
        rel, err, sd, rms = (_num(ap.get(f"f{i}_{k}")) for k in ("rel_rms", "err_rms", "std", "rms"))
        if not _fin(rel, err, sd):
            flags.append(None)
            parts.append(f"f{i} n/a")
        elif rel < 1:
            flags.append(rel < 0.2 and err < sd)
            parts.append(f"f{i} error {_pct(rel)} of RMS f{i}, {ratio_text(err, sd)} than the best constant")
        else:
            flags.append(False)
            parts.append(f"f{i} error {ratio_text(err, rms if _fin(rms) and rms > 0 else err / rel)} than the output zero")
    add(8, "not testable" if None in flags else _share(flags), "; ".join(parts))

    ru = c.get("reuse") or {}
    pairs = [((ru.get(tj) or {}).get(s) or {}) for tj in ("same", "similar") for s in ("s1_clean", "s2_clean")]
    r = [ratio_text(d.get("learned"), d.get("adaptive")) for d in pairs]
    add(9, _all_better(compare(d.get("learned"), d.get("adaptive")) for d in pairs),
        f"learned against adaptive, s1, s2 clean: {r[0]}, {r[1]} (paper trajectory); {r[2]}, {r[3]} (similar)")

    ws = (c.get("printed") or {}).get("weight_sign") or {}
    st = ws.get("status")
    add(10, "holds" if st == "ok" else ("does not hold" if st in ("diverged", "failed") else "not testable"),
        "ran to the end" if st == "ok" else f"{st or 'n/a'} at t = {_f(_num(ws.get('t_reached')), '.3g')} s: the weights grow "
        "away from the error")

    pcf = (c.get("printed") or {}).get("config") or {}
    cp = (c.get("coverage") or {}).get("printed") or {}
    shares = [_num(v) for z in ("z1", "z2") for v in (cp.get(z) or {}).values()]
    v1, v2 = _num(pcf.get("v1_mean")), _num(pcf.get("v2_mean"))
    if pcf.get("status") != "ok" or not shares or not _fin(v1, v2):
        add(11, "does not hold" if pcf.get("status") in ("diverged", "failed") else "not testable",
            f"printed configuration: {pcf.get('status') or 'n/a'}")
    else:
        inside = sum(s >= 0.99 for s in shares)
        add(11, _share([inside == len(shares), min(v1, v2) >= 0.5]),
            f"{inside} of {len(shares)} network inputs stay inside their printed range; mean v1 {v1:.2f}, v2 {v2:.2f} "
            "(1: networks on)")
    return out


def _has_series(runs: dict, name: str) -> bool:
    """Whether run ``name`` recorded a non-empty time series (its figure is drawn)."""
    return bool(len((runs.get(name, {}).get("series") or {}).get("t", [])))


def _figure(alt: str, png: str, caption: str) -> list[str]:
    """A figure of the report and its caption: what the figure shows and what to look at."""
    return [f"![{alt}]({png})", "", f"*{caption}*", ""]


def _details(c: dict) -> dict[int, list[str]]:
    """The long form of each claim's measurement and verdict (the sections under the table)."""
    ru, ap, tr = c["reuse"], c["approximation"], c["tracking"]
    pc = c["convergence"].get("period_change") or [float("nan")] * 2
    eq = c["equilibrium"]
    gs = c["global_stability"]
    mbn, mbe = c["model_based"]["nominal"], c["model_based"][f"error_{MODEL_ERROR:g}"]
    s_, m_ = ru["same"], ru["similar"]
    ps = c["printed"]
    ws = ps["weight_sign"]
    cov = c.get("coverage") or {}
    cp = cov.get("printed") or {}
    outside = [f"{z} {n} {_f(v, '.0%')}" for z in ("z1", "z2") for n, v in (cp.get(z) or {}).items() if v < 0.99]
    d = {}
    d[1] = [f"q3'* = {eq['dq3']:.3f} rad/s, eigenvalue {eq['eigenvalue']:.3f} 1/s (the nonzero transmission zero of the "
            "hover linearization, `heli-sym analyze`). The verdict asks for q3'* within 1.5 rad/s of -124 and a negative "
            "eigenvalue."]
    d[2] = [f"e1 RMS {_f(tr['e1_rms'])} m (the initial error's decay alone leaves {_f(tr['e1_floor'])}), e2 RMS "
            f"{_f(tr['e2_rms'])} rad (max {_f(tr['e2_max_steady'])} rad, set by the reference's 0.0032 rad jumps; without 8 s "
            f"after each: {_f(tr['e2_clean'])}); initial errors {_f(tr.get('e1_initial'))} m, {_f(tr.get('e2_initial'))} rad; "
            f"s1, s2 clean {_f(tr['s1_clean'])} m/s, {_f(tr['s2_clean'])} rad/s (Figs. 4, 5)."]
    d[3] = ["; ".join(f"{k}: {v['status']}, min v1 {_f(v['v1_min'], '.2f')}, min v2 {_f(v['v2_min'], '.2f')}" for k, v in gs.items())
            + "; without the robust term (f_iU = 1e-12): " + ", ".join(f"{k} {v.get('no_robust_status')}" for k, v in gs.items())
            + f". Bounded for the {len(gs)} initial states tried, which is a sample, not a proof for any initial condition. "
            + ("They stay bounded without the robust term too: here the feedback keeps them bounded (its fast modes near "
               "-7000 and -5900 1/s take s to zero within milliseconds), not the robust term, while the switching turns "
               "the networks off outside their domain." if all(v.get("no_robust_status") == "ok" for v in gs.values()) else
               "Without the robust term some diverge: the robust term is what keeps them bounded.")
            + " See [global stability](#global-stability)."]
    d[4] = [f"s1, s2 clean: adaptive NN {_f(tr['s1_clean'])}, {_f(tr['s2_clean'])}; model-based, exact model "
            f"{_f(mbn['s1_clean'])}, {_f(mbn['s2_clean'])}; with {MODEL_ERROR:.0%} error in the inertias, gravity and friction "
            f"(+) and the input gains (-): {_f(mbe['s1_clean'])}, {_f(mbe['s2_clean'])} (e1 RMS: NN {_f(tr['e1_rms'])}, exact "
            f"{_f(mbn['e1_rms'])}, with error {_f(mbe['e1_rms'])}; the floor is {_f(tr['e1_floor'])}). The NN against the "
            f"model-based controller with error: s1 {ratio_text(tr['s1_clean'], mbe['s1_clean'])}, s2 "
            f"{ratio_text(tr['s2_clean'], mbe['s2_clean'])}; against the exact model: s1 {ratio_text(tr['s1_clean'], mbn['s1_clean'])}, "
            f"s2 {ratio_text(tr['s2_clean'], mbn['s2_clean'])}. 'Holds' needs the NN better in all four comparisons."]
    d[5] = [f"q3' in [{c['rotor']['dq3_range'][0]:.2f}, {c['rotor']['dq3_range'][1]:.2f}] rad/s, final "
            f"{c['rotor']['dq3_final']:.3f} rad/s; the verdict asks for the final speed within 1 % of the equilibrium (Fig. 8)."]
    d[6] = [f"max abs tau1 {_f(c['inputs']['max_abs_tau'][0])}, tau2 {_f(c['inputs']['max_abs_tau'][1])}, reached in the "
            "initial transient (Figs. 6, 7)."]
    d[7] = [f"Change of W_bar from [6, 42] to [42, 78] s: {_f(pc[0])} (W1), {_f(pc[1])} (W2), relative. W1 is not testable "
            "in 78 s (z1 follows q1d, period 62.8 s: one period fits); W2 "
            + ("changes little" if _num(pc[1]) < SETTLED else "still drifts")
            + " between consecutive periods of q2d (the first holds the adaptation transient). See "
              "[convergence of the weights](#convergence-of-the-weights)."]
    d[8] = [f"RMS error relative to RMS f_i: f1 {_f(ap.get('f1_rel_rms'))}, f2 {_f(ap.get('f2_rel_rms'))}; against the best "
            f"constant (the std of f_i): error {_f(ap.get('f1_err_rms'))} vs std {_f(ap.get('f1_std'))} (f1), "
            f"{_f(ap.get('f2_err_rms'))} vs {_f(ap.get('f2_std'))} (f2); adaptive W(t): {_f(ap.get('f1_rel_rms_adaptive'))}, "
            f"{_f(ap.get('f2_rel_rms_adaptive'))} of RMS f_i. 'Holds' for f_i needs an error below 20 % of RMS f_i and below "
            "the best constant's. With our cos(2 m22_k q3) phase input (docs/deviations.md), f2's part odd in "
            "sin(2 m22_k q3) is invisible to network 2. See [what was learned](#what-was-learned)."]
    d[9] = [f"Paper trajectory: e1 learned {_f(s_['e1_rms']['learned'])} vs adaptive {_f(s_['e1_rms']['adaptive'])}; e2 "
            f"{_f(s_['e2_rms']['learned'])} vs {_f(s_['e2_rms']['adaptive'])}. Similar trajectory: e1 {_f(m_['e1_rms']['learned'])} "
            f"vs {_f(m_['e1_rms']['adaptive'])}; e2 {_f(m_['e2_rms']['learned'])} vs {_f(m_['e2_rms']['adaptive'])} (the similar "
            "trajectory's q1d jumps by 0.029 m at 6 s: its e1 is that jump's decay; e2 is set by the reference's jumps for "
            f"every controller). s1, s2 clean, paper trajectory: learned {_f(s_['s1_clean']['learned'])}, "
            f"{_f(s_['s2_clean']['learned'])} vs adaptive {_f(s_['s1_clean']['adaptive'])}, {_f(s_['s2_clean']['adaptive'])}; "
            f"similar: {_f(m_['s1_clean']['learned'])}, {_f(m_['s2_clean']['learned'])} vs {_f(m_['s1_clean']['adaptive'])}, "
            f"{_f(m_['s2_clean']['adaptive'])}. The learned controller against the adaptive one, paper trajectory: s1 "
            f"{ratio_text(s_['s1_clean']['learned'], s_['s1_clean']['adaptive'])}, s2 "
            f"{ratio_text(s_['s2_clean']['learned'], s_['s2_clean']['adaptive'])}; similar: s1 "
            f"{ratio_text(m_['s1_clean']['learned'], m_['s1_clean']['adaptive'])}, s2 "
            f"{ratio_text(m_['s2_clean']['learned'], m_['s2_clean']['adaptive'])}. 'Holds' needs the learned controller "
            "better in all four. See [reuse](#reuse) and [feedback gains](#where-learning-matters-feedback-gains)."]
    lvl = eq.get("tau1")
    d[10] = [f"Printed sign: {ws['status']}, stopped at t = {_f(ws['t_reached'], '.4g')} s (at the end of the first 2 s chunk: "
             f"{ws.get('reason') or 'no reason recorded'}); until then max abs e1 {_f(ws.get('max_abs_e1'))} m, max abs W1^T S1 "
             f"{_f(ws.get('max_abs_y1'))} (the hover collective is {_f(abs(_num(lvl)) if lvl is not None else 4.6e-5, '.2g')}). "
             + ("The printed sign drives the weights away from the error (docs/controller.md#weight-law). "
                if ws["status"] != "ok" else "")
             + "See [the printed weight-law sign](#the-printed-weight-law-sign)."]
    d[11] = [f"Printed configuration: {ps['config']['status']}; mean v1 {_f(ps['config']['v1_mean'], '.2f')}, mean v2 "
             f"{_f(ps['config']['v2_mean'], '.2f')}; inputs inside their printed range (share of t >= 10 s): "
             f"{', '.join(outside) or 'all'}; e1 {_f(ps['config']['e1_rms'])}, e2 {_f(ps['config']['e2_rms'])}. "
             + ("Degenerate: the networks hardly act (the ranges miss the operating point; raw width 1 on ranges such as "
                "[-40000, 0] makes the Gaussians vanish between centres); the robust term carries the tracking. "
                if min(_num(ps['config']['v1_mean']), _num(ps['config']['v2_mean'])) < 0.5 else "")
             + "See [coverage of the lattice ranges](#coverage-of-the-lattice-ranges)."]
    return d


def _window_text(run: dict | None, n: int) -> str:
    """The averaging window network ``n`` (0, 1) of a learning run actually used, as text (s)."""
    if not run or "knowledge" not in run:
        return "n/a (no learning run finished)"
    tb, tc = run["knowledge"]["windows"][n]
    return f"[{tb:g}, {tc:g}] s"


def _first_gain(runs: dict) -> str | None:
    return next((k for k in runs if k.startswith("gain/") and k.endswith("/adaptive") and "knowledge" in runs[k]), None)


def _spec_of(c: dict, which: str = "default") -> NetworkSpec:
    """The networks' specification of the default (or printed) configuration as the claims
    recorded it (claims of an earlier heli-sym have none: today's)."""
    d = (c.get("networks") or {}).get(which)
    return NetworkSpec.from_dict(d) if d else load_config(which).networks


def _lattice_text(c: dict) -> str:
    """``'network 1: 7 inputs, 3^7 = 2,187 nodes; network 2: 9 inputs, 3^9 = 19,683 nodes'``."""
    spec = _spec_of(c)
    return f"network 1: {spec[0].describe()}; network 2: {spec[1].describe()}"


def _centres_text(c: dict) -> str:
    """How many centres each input of the default networks has, as text."""
    cs = {v for net in _spec_of(c).nets for v in net.centres}
    return f"{cs.pop()} centres per dimension" if len(cs) == 1 else "its lattice's few centres per dimension"


def _inputs_difference(c: dict) -> str:
    """How the printed configuration's network inputs differ from the default's, as text
    (``'network 2 of the printed one takes q3 where the default takes cos psi'``)."""
    a, b = _spec_of(c), _spec_of(c, "printed")
    parts = []
    for n in (0, 1):
        da, db = labels(a[n].inputs), labels(b[n].inputs)
        only_a, only_b = [v for v in da if v not in db], [v for v in db if v not in da]
        if only_a or only_b:
            parts.append(f"network {n + 1} of the printed one takes {', '.join(only_b) or 'no other input'} where the "
                         f"default takes {', '.join(only_a) or 'no other input'}")
    return "; ".join(parts) or "both take the same inputs"


def _coverage_rows(cov: dict, z: str) -> list[tuple[str, str | None, str | None]]:
    """The rows of network ``z`` ('z1', 'z2') in the coverage table: ``(label, default's input,
    printed's input)``, the two configurations' inputs aligned by name (difflib); where they take
    different inputs at the same place (the azimuth: cos psi or q3) the label names both, and an
    input only one of them takes has a row of its own."""
    import difflib

    d, p = (list((cov.get(which) or {}).get(z) or {}) for which in ("default", "printed"))
    if not d and not p:
        d = list(z_names(load_config().networks)[int(z[1]) - 1])
    rows = []
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(a=d, b=p, autojunk=False).get_opcodes():
        if op == "equal" or (op == "replace" and i2 - i1 == j2 - j1):
            rows += [(a if a == b else f"{a} / {b}", a, b) for a, b in zip(d[i1:i2], p[j1:j2])]
        else:
            rows += [(a, a, None) for a in d[i1:i2]] + [(b, None, b) for b in p[j1:j2]]
    return rows


def _rate_section(c: dict) -> list[str]:
    """The sample-rate section: the lowest stable rate of the sampled-data loop per gain."""
    sr = c.get("sample_rate") or {}
    if not sr:
        return []
    L = ["### The sample rate the controller needs", "",
         "The paper's analysis is in continuous time. The exported controller (docs/embedded.md: the same law, "
         "sampled, its weight update exact over a period) on the plant with its inputs held between samples "
         f"(`heli-sym simulate --rate`), on the gain study's setup for {_f(next(iter(sr.values())).get('t_final'), 'g')} s: "
         "the lowest rate at which the loop "
         "stays within its bounds, bisected to 10 %, against the estimate lambda / 2 from the fastest mode lambda of "
         "the plant-controller block (what `--rate` is checked against).", "",
         "| k = k1 = k2 | fastest mode (1/s) | estimate (Hz) | stable from (Hz) |", "|---|---|---|---|"]
    for k, r in sorted(sr.items(), key=lambda kv: -float(kv[0])):
        L.append(f"| {k} | {_f(r['lambda'], '.0f')} | {_f(r['estimate_hz'], '.0f')} | {_f(r['stable_hz'], '.0f')} |")
    top = sr.get("1")
    if top:
        L += ["", f"At the paper's gains the controller needs at least {_f(top['stable_hz'], '.0f')} Hz on real hardware "
              "to stay stable; tracking as well as the continuous loop needs far more, and a 1 kHz or 250 Hz computer "
              "allows only lower gains (the full table, adaptive and learned, stability and tracking within 10 %: "
              "`studies/study_sample_rate.py`, docs/embedded.md)."]
    return L + [""]


def report(runs: dict, c: dict, ana: dict) -> str:
    ru, ap, tr = c["reuse"], c["approximation"], c["tracking"]
    pc = c["convergence"].get("period_change") or [float("nan")] * 2
    L = ["# heli-sym reproduction of Jiang, Yang, Dai, Ren", "",
         f"heli-sym {__version__}; {len(runs)} closed-loop runs in {c['wall_s']:.0f} s. Default configuration "
         "(`heli-sym config show`): the paper's gains k1 = k2 = 1, gamma1 = gamma2 = 1, its initial state and "
         "reference; our choices for what the paper leaves open (see `studies/README.md`) and the corrections "
         f"of `docs/deviations.md`. Lattices of Gaussian nodes: {_lattice_text(c)}. Metrics: `rms` of e_i over "
         "t >= 10 s; it still holds the decay of the initial error (e1(0) = 0.05 m decays as exp(-gamma1 t), which "
         f"alone leaves e1 RMS {_f(tr['e1_floor'])} m whatever the controller does) and of the reference's q2d jumps "
         "at 12, 30, 48, 66 s (they alone leave e2 RMS of about 5.6e-4 rad). Controllers are therefore compared by "
         "`s_i clean`: the RMS over t >= 10 s of the filtered error s_i = e_i' + gamma_i e_i that the controller "
         "regulates, without 0.2 s after each jump; e_i follows s_i through 1 / (p + gamma_i). Within 5 % counts "
         "as equal.", "",
         "## Claims of the paper against what was measured", "",
         "Verdicts: `holds`, `does not hold`, `partly` (some of the comparisons or parts hold), `not testable` (the "
         "runs cannot decide it); each is computed from the measured numbers (`claims.json`, field `verdicts`). "
         "The numbers and the reasoning behind each row are in [claim details](#claim-details).", "",
         "| # | claim (paper) | verdict | reason |", "|---|---|---|---|"]
    vs = c.get("verdicts") or claim_verdicts(c)
    for v in vs:
        L.append(f"| {v['claim']} | {v['statement']} | **{v['verdict']}** | {v['reason']} ([details](#claim-{v['claim']})) |")
    L += ["", "## Claim details", ""]
    det = _details(c)
    for v in vs:
        L += [f"### Claim {v['claim']}", "", f"**{v['statement']}**: {v['verdict']}.", "", *det.get(v["claim"], []), ""]
    L += ["## Figures 2-8 of the paper, redrawn", "",
          *_figure("q1", "fig2_q1.png", "Fig. 2: the altitude q1 (blue) against its reference q1d (dashed). Look at the "
                   "first 10 s: q1 starts 0.05 m above the reference and joins it; afterwards the two are indistinguishable "
                   "at this scale (Fig. 4 shows the error)."),
          *_figure("q2", "fig3_q2.png", "Fig. 3: the yaw angle q2 against q2d. q2 starts at -pi rad and joins the reference "
                   "within about 6 s; the reference's ramps and holds are followed from then on."),
          *_figure("e1", "fig4_e1.png", "Fig. 4: |e1| on a log scale, adaptive NN (blue) and the model-based controller with "
                   "the exact model (red), both from 0.05 m. Look at the level each settles at after the exp(-t) decay "
                   "(about 15 s): the gap is the NN's residual error against the exact model (claim 4)."),
          *_figure("e2", "fig5_e2.png", "Fig. 5: |e2| on a log scale. The saw teeth at 12, 30, 48, 66 s are the printed "
                   "reference's 0.0032 rad jumps, the same for both controllers. Look between the teeth: the level where "
                   "each controller's error levels off is what separates them (claim 4)."),
          *_figure("e1 zoom", "fig4_e1_zoom.png", "e1 after the transient, linear scale. Look at the learned controller "
                   "(constant W_bar, green) against the adaptive (blue) and model-based (red) ones: the size of its error "
                   "is claim 9's result on the paper trajectory."),
          *_figure("e2 zoom", "fig5_e2_zoom.png", "e2 after the transient, linear scale. Here e2 is the reference's jumps and "
                   "their exp(-t) decay for every controller: look for any difference between the three curves (they "
                   "overlap where they agree)."),
          *_figure("tau1", "fig6_tau1.png", f"Fig. 6: the main collective tau1. Top: the whole run, dominated by the t = 0 spike "
                   f"(the initial error). Bottom: from t = {ZOOM_T:g} s on, scaled, with the hover collective tau1* of the "
                   "zero-dynamics equilibrium (red, dashed): look whether tau1 settles on it and how far the reference's "
                   "jumps move it."),
          *_figure("tau2", "fig7_tau2.png", f"Fig. 7: the tail collective tau2. Top: the whole run (the t = 0 spike from the "
                   f"pi rad initial yaw error) and the spikes at 12, 30, 48, 66 s that answer the reference's jumps. "
                   f"Bottom: from t = {ZOOM_T:g} s on, the y range cut to the 2-98 % range of tau2 so the level between "
                   "the spikes shows (the spikes leave the panel): look at that level and its drift."),
          *_figure("rotor", "fig8_dq3.png", "Fig. 8: the rotor speed q3' from its initial -120 rad/s; the dotted line is the "
                   "zero-dynamics equilibrium (claim 1). Look whether q3' reaches it and stays there (claim 5)."),
          "## Evidence the paper promises but does not show", "",
          "### Convergence of the weights", "",
          f"Windows (eq. 56): W1 over {_window_text(runs['adaptive'], 0)} (the last full period "
          f"of q1d, {Q1D_PERIOD:.1f} s, where it fits), W2 over {_window_text(runs['adaptive'], 1)} (the last full period of "
          f"q2d, {Q2D_PERIOD:g} s, where it fits). Relative change of W_bar from one "
          f"period of q2d to the next: W1 {_f(pc[0])}, W2 {_f(pc[1])}.", "",
          *_figure("convergence", "convergence.png", "Distance of W_i(t) from its window mean W_bar_i, relative to |W_bar_i|, "
                   "log scale; the shaded bands are the averaging windows. Look inside the bands: converged weights would "
                   f"stay flat and small there (relative change between the two q2d periods: W1 {_f(pc[0])}, W2 "
                   f"{_f(pc[1])}; claim 7)."),
          "### What was learned", "",
          f"RMS of W_bar^T S(z) - f_i(z) along the orbit (t >= 10 s), relative to the RMS of the true f_i (from the "
          f"symbolic model): f1 {_f(ap.get('f1_rel_rms'))} (RMS f1 = {_f(ap.get('f1_rms'))}), f2 {_f(ap.get('f2_rel_rms'))} "
          f"(RMS f2 = {_f(ap.get('f2_rms'))}); a value above 1 is worse than the output zero, and an error above the "
          f"std of f_i (f1 {_f(ap.get('f1_std'))}, f2 {_f(ap.get('f2_std'))}) is worse than the best constant. The "
          f"adaptive W(t)^T S has errors {_f(ap.get('f1_rel_rms_adaptive'))} and {_f(ap.get('f2_rel_rms_adaptive'))} of "
          "RMS f_i: W1(t) follows f1 locally as a fast estimator, while the constant mean W_bar has to represent f_i "
          f"over the whole orbit with {_centres_text(c)}; network 2 does not follow f2 either way.", "",
          *_figure("approximation", "approximation.png", "The true unknown functions f1, f2 along the orbit (black) against "
                   "the stored network W_bar^T S (green) and the adaptive one W(t)^T S (blue, dotted); the y range is cut "
                   "to the 1-99 % range of f_i (the start-up transient leaves it). Look at the green curve against the "
                   "black one: their gap is claim 8's approximation error."),
          "### Coverage of the lattice ranges", "",
          "Share of t >= 10 s each network input spends inside its lattice range (docs/controller.md#lattices), default and printed "
          f"configurations ({_inputs_difference(c)}; a row 'a / b' is input a of the default, b of the printed one).", "",
          "| network | input | default | printed |", "|---|---|---|---|"]
    cov = c.get("coverage") or {}
    cp = cov.get("printed") or {}
    for z in ("z1", "z2"):
        for label, a, b in _coverage_rows(cov, z):
            L.append(f"| {z[1]} | {label} | {_f((cov.get('default') or {}).get(z, {}).get(a), '.1%')} | "
                     f"{_f(cp.get(z, {}).get(b), '.1%')} |")
    L += ["", "### Reuse", "", "| trajectory | signal | adaptive from zero | learned (W_bar) | model-based (exact model) |",
          "|---|---|---|---|---|"]
    for traj in ("same", "similar"):
        for e in ("e1", "e2"):
            for met, key in (("RMS", f"{e}_rms"), ("IAE", f"{e}_iae"), ("clean RMS", f"s{e[1]}_clean")):
                d = ru[traj][key]
                sig = e if met != "clean RMS" else f"s{e[1]}"
                L.append(f"| {'paper' if traj == 'same' else 'similar (q2d x 0.8, q1d phase +pi/4)'} | {sig} {met} | "
                         f"{_f(d['adaptive'])} | {_f(d['learned'])} | {_f(d['model_based'])} |")
    L += ["", *_figure("reuse", "reuse.png", "Each controller's error measure divided by the adaptive run's (log scale, 1 = "
                       "equal, bars start at 1): above 1 worse than adaptive, below 1 better; the numbers on the bars are the "
                       "ratios. e1 and e2 RMS are nearly equal for all controllers (the initial error's decay and the "
                       "reference's jumps dominate them); the clean s RMS bars separate the controllers and decide claim 9."),
          "### Where learning matters: feedback gains", "",
          "Runs that start on the reference (no initial transient) and follow the smoothed reference (the printed one "
          "jumps by 0.0032 rad at t = 12, 30, 48, 66 s, which dominates e2 for every controller): adaptive from zero, "
          "learned (W_bar of the adaptive run at the same gain) and the feedback alone (the same law with zero "
          f"weights). W_bar over {_window_text(runs.get(_first_gain(runs)), 1)} for W2 and "
          f"{_window_text(runs.get(_first_gain(runs)), 0)} for W1. RMS over t >= 10 s. Gains k < 1/2 violate Remark 3: these runs set "
          "`controller.remark3_strict = false` to study them.", "",
          "| k1 = k2 | e1 adaptive | e1 learned | e1 feedback only | e2 adaptive | e2 learned | e2 feedback only | NN share of tau1 (adaptive) |",
          "|---|---|---|---|---|---|---|---|"]
    for g in c["gain_study"]:
        L.append(f"| {g['k']:g} | {_f(g['e1_rms_adaptive'])} | {_f(g['e1_rms_learned'])} | {_f(g['e1_rms_feedback_only'])} | "
                 f"{_f(g['e2_rms_adaptive'])} | {_f(g['e2_rms_learned'])} | {_f(g['e2_rms_feedback_only'])} | {_f(g['nn_share_tau1_adaptive'])} |")
    L += ["", *_figure("gain study", "gain_study.png", "RMS errors against the feedback gain (log-log). Look at the gap "
                       "between the learned (green) and the feedback-only (red) lines: it is what the stored knowledge "
                       "contributes; the adaptive run from zero (blue) is continued adaptation at the same gain."),
          verdict_text(c), "",
          "### Global stability", "", "Initial states far outside the networks' domain; the switching functions v1, v2 hand "
          "control to the robust term and back.", "",
          *_figure("global", "global.png", "The switching functions v1, v2 (1: networks on, 0: robust term) and |e1|, |e2| "
                   "for four far starts. The mirrored starts q2(0) = +3 pi / -3 pi and q1(0) = +1 / -1 m give nearly "
                   "identical curves: each pair is drawn solid and thick (+) and dashed on top (-), so where only one "
                   "line shows, the two coincide. Look at the e panels: whether every start decays to the reference "
                   "(claim 3), and at v1, v2: when the networks take over."),
          *(["### The printed weight-law sign", "", "Claim 10: the weight law as printed (eq. 27) against the stable "
             "sign (docs/controller.md#weight-law), default configuration otherwise, until the printed one stopped.", "",
             *_figure("weight sign", "weight_sign.png", "|e1| and the network output |W1^T S1| (log scales) with the stable "
                      "sign (blue) and the printed one (red), with the hover collective (dotted) for scale. Look where the "
                      "red curves leave the blue ones: a network output growing past the hover collective and e1 "
                      "growing with it is the instability of claim 10.")]
            if _has_series(runs, "printed-sign") else []),
          *_rate_section(c),
          *(dl_report.section(c["dl"], _figure) + [""] if c.get("dl", {}).get("variants") else []),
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
            if _fin(a, lnd, fb):
                part.append(f"{e} learned {ratio_text(lnd, a)} than adaptive and {ratio_text(lnd, fb)} than feedback only")
        if part:
            rows.append(f"k = {g['k']:g}: " + ", ".join(part))
    return ("**Verdict.** " + "; ".join(rows) + ". 'Than feedback only' is what the stored knowledge adds to the "
            "feedback; 'than adaptive' compares it with continued adaptation.") if rows else ""
