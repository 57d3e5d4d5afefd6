"""Shared machinery of the parameter studies (studies/study_*.py).

Every study runs a small grid of closed-loop simulations with :func:`heli_sym.sim.run.run`
on two worker processes (one compiled C backend per process and networks' specification,
reused), reduces each run to a
few numbers in the worker (the weight histories never leave it), and writes
``studies/results/<name>/summary.json``, ``README.md`` and PNG figures.

Metrics (all time-weighted, trapezoidal over the logged samples):

- ``e*_rms``: RMS of the tracking error over t >= 10 s (the issue's metric);
- ``e1_floor``: the part of e1 RMS the initial error alone leaves, RMS of e1(0) exp(-gamma1 t) over
  the same samples (1.95e-7 m over [10, 78] s for the paper's 0.05 m); e1 RMS cannot go below it
  whatever the controller does, so near it s1 RMS tells settings apart;
- ``e*_rms_clean``, ``s*_rms_clean``: the same with the stretches after the reference's
  jumps removed (q2d jumps by 0.0032 rad and its velocity by 0.117 rad/s at t = 12, 30, 48,
  66 s; the jump in e2 decays with gamma2 = 1/s whatever the controller does, and alone
  gives e2 RMS of about 5.5e-4 rad over [10, 78] s). e is cleaned over 8 s after each jump
  (e^-8 of the jump is left), s over 0.2 s (the loop settles s in milliseconds);
  ``s_i`` is the filtered error the controller regulates, ``e_i`` follows it through
  1 / (p + gamma_i);
- ``share_net*``: RMS of the network's part ``v_i W^T S`` of ``tau_i`` over RMS of ``tau_i``
  (clean steady mask), likewise ``share_fb*`` (the feedback ``k_i s_i``) and
  ``share_rob*`` (the robust term ``(1 - v_i) f_iU tanh(s_i f_iU / omega_i)``).
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(1, str(Path(__file__).resolve().parent.parent))  # the repository, if heli_sym is not installed
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from heli_sym import config as hconfig  # noqa: E402
from heli_sym.control.vectors import AUX  # noqa: E402
from heli_sym.io import atomic_write_text  # noqa: E402
from heli_sym.model.reference import BREAKS
from heli_sym.sim import c_backend  # noqa: E402
from heli_sym.sim import metrics  # noqa: E402
from heli_sym.sim import results as sim_results  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402

STUDIES = Path(__file__).resolve().parent
RESULTS = STUDIES / "results"
T_STEADY = metrics.STEADY_T
JUMPS = metrics.JUMPS            # 12, 30, 48, 66 s: q2d value and velocity jumps (docs/deviations.md row 12)
E_CLEAN_S = metrics.E_CLEAN_S     # e decays as exp(-gamma t): exclude 8 s after a jump
S_CLEAN_S = metrics.S_CLEAN_S     # s settles in ms: exclude 0.2 s after a jump
FAR_STARTS = {                     # initial q far outside the networks' domain
    "q2=+3pi": [-0.15, 3 * np.pi, -np.pi],
    "q2=-3pi": [-0.15, -3 * np.pi, -np.pi],
    "q1=+1": [1.0, -np.pi, -np.pi],
    "q1=-1": [-1.0, -np.pi, -np.pi],
}

# --- the worker side ---------------------------------------------------------------------------
_BE: dict = {}   # NetworkSpec -> CBackend of this process
_FN: dict = {}


def default_spec():
    """The default configuration's networks' specification."""
    return hconfig.load_config("default").networks


def _init_worker():
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    backend()


def backend(spec=None):
    """This process's C backend of the networks' specification ``spec`` (default: the default
    configuration's), loaded once."""
    spec = default_spec() if spec is None else spec
    if spec not in _BE:
        _BE[spec] = c_backend.CBackend(spec)
    return _BE[spec]


def pool(workers: int = 2, specs=()) -> ProcessPoolExecutor:
    """Two worker processes, each with its own compiled backends (the libraries of the default
    specification and of ``specs`` built, if the generated sources changed, once here before the
    workers load them from the cache; another specification a worker meets is built there)."""
    from heli_sym.codegen import build_library
    for spec in dict.fromkeys([default_spec(), *specs]):
        build_library(spec)
    return ProcessPoolExecutor(max_workers=workers, initializer=_init_worker)


def load_cfg(name: str = "default", sets: list[str] | None = None):
    return hconfig.load_config(name, sets=list(sets or []))


def q_set(q) -> str:
    return "initial.q=[" + ", ".join(repr(float(v)) for v in q) + "]"


def run(cfg: dict, t_final: float | None = None, sync_dt: float | None = None):
    t0 = time.perf_counter()
    res = sim_run.run(cfg, backend(cfg.networks), t_final=t_final, sync_dt=sync_dt)
    res.wall_total = time.perf_counter() - t0
    return res


# --- masks and metrics -------------------------------------------------------------------------
weights_dt = metrics.time_weights      # the package's masks and metrics (heli_sym.sim.metrics)
rms = metrics.masked_rms


def share(mask_bool, t, within=None) -> float:
    """Time share of the samples where mask_bool holds (within the samples of ``within``)."""
    w = weights_dt(t)
    if within is not None:
        w = w * within
    return float(np.sum(w * mask_bool) / w.sum()) if w.sum() > 0 else float("nan")


steady_mask = metrics.steady_mask


def tracking(res, t_from=T_STEADY) -> dict:
    """Tracking metrics of one run (see the module docstring)."""
    t = res.t
    out = {"status": res.status, "t_reached": res.t_reached, "steps": res.steps,
           "wall_s": getattr(res, "wall_total", res.wall_s)}
    if res.status != "ok" or t.size < 3 or t[-1] < t_from + 1:
        return out
    c = res.cfg.controller
    m = steady_mask(t, t_from)
    me, ms = steady_mask(t, t_from, E_CLEAN_S), steady_mask(t, t_from, S_CLEAN_S)
    for i in (1, 2):
        e, s = res.sig(f"e{i}"), res.sig(f"s{i}")
        tau, v, y = res.sig(f"tau{i}"), res.sig(f"v{i}"), res.sig(f"y{i}")
        k, fU, om = getattr(c, f"k{i}"), getattr(c, f"f{i}U"), getattr(c, f"omega{i}")
        zeta = fU * np.tanh(s * fU / om)
        rt = rms(tau, t, ms)
        if i == 1:
            out["e1_floor"] = rms(e[0] * np.exp(-c.gamma1 * (t - t[0])), t, m)
        out |= {f"e{i}_rms": rms(e, t, m), f"e{i}_max": float(np.max(np.abs(e[m]))),
                f"e{i}_rms_clean": rms(e, t, me), f"s{i}_rms_clean": rms(s, t, ms),
                f"share_net{i}": rms(v * y, t, ms) / rt, f"share_fb{i}": rms(k * s, t, ms) / rt,
                f"share_rob{i}": rms((1 - v) * zeta, t, ms) / rt,
                f"v{i}_below1_steady": share(v < 1 - 1e-12, t, m)}
    return out


# --- network inputs, outputs and the true unknown functions -------------------------------------
def z_inputs(res) -> tuple[np.ndarray, np.ndarray]:
    """z1 (N x m1) and z2 (N x m2), the networks' inputs (``res.cfg.networks``), from the logged
    samples, formed by the symbolic controller."""
    from heli_sym.learning import orbit_inputs
    return orbit_inputs(res)


def net_output(W: np.ndarray, lat: np.ndarray, Z: np.ndarray, centres, chunk: int = 400) -> np.ndarray:
    """W^T S(z) for every row z of Z, ``centres`` per input (``cfg.networks[n].centres``;
    heli_sym.learning.network_output)."""
    from heli_sym.learning import network_output
    return network_output(W, Z, lat, centres, chunk)


PHASE_SIGNALS = ("cos_psi", "sin_psi")   # the rotor-phase embeddings: they sweep their whole range [-1, 1]


def azimuth_input(cfg) -> str:
    """How network 2 takes the rotor azimuth: ``"phase"`` (cos psi only), ``"phase (cos, sin)"``,
    ``"raw"`` (q3 itself) or ``"none"`` (the former ``network.q3_input``, from ``network.inputs2``)."""
    inputs = cfg.networks[1].inputs
    if "cos_psi" in inputs or "sin_psi" in inputs:
        return "phase (cos, sin)" if {"cos_psi", "sin_psi"} <= set(inputs) else "phase"
    return "raw" if "q3" in inputs else "none"


def lattice_bounds(lat: np.ndarray, centres):
    """``(lo, hi)`` per input: the first and the last centre (heli_sym.learning.lattice_bounds)."""
    from heli_sym.learning import lattice_bounds as lb
    return lb(lat, centres)


def _fn(name, spec=None):
    key = (name, spec)
    if key not in _FN:
        if name == "truth":
            from heli_sym.control.closed_loop import closed_loop
            _FN[key] = closed_loop(spec).truth_fn
        elif name == "forward":
            from heli_sym.model.plant import plant
            P = plant()
            _FN[key] = (P.forward, P.pvec())
    return _FN[key]


def true_f(res, xp=None) -> tuple[np.ndarray, np.ndarray]:
    """The true f1(z1), f2(z2) of the plant at every logged sample (symbolic model);
    ``xp`` replaces the logged plant states (same tau1, i.e. same network-1 output)."""
    inp = res.cfg.packed
    n = res.t.size
    f = _fn("truth", res.cfg.networks).map(n, "serial")
    f1, f2 = f(res.t[None, :], (res.xp if xp is None else xp).T, res.sig("y1")[None, :], inp["pp"], inp["pc"], inp["lat1"], inp["pm"])
    return np.asarray(f1).ravel(), np.asarray(f2).ravel()


def true_ddq3(res) -> np.ndarray:
    """The plant's q3'' at every logged sample: forward dynamics with the logged tau."""
    fwd, p = _fn("forward")
    n = res.t.size
    tau = np.vstack([res.sig("tau1"), res.sig("tau2")])
    return np.asarray(fwd.map(n, "serial")(res.xp[:, 0:3].T, res.xp[:, 3:6].T, tau, p))[2]


def window_mean(res, tb, tc):
    from heli_sym.knowledge import window_mean as wm
    return wm(res.w_t, res.W1, tb, tc), wm(res.w_t, res.W2, tb, tc)


def rel(a, b) -> float:
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b) / nb) if nb > 0 else float("nan")


# --- output ------------------------------------------------------------------------------------
def finite(obj):
    return metrics.finite_or_none(_plain(obj))


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def out_dir(name: str) -> Path:
    d = RESULTS / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def write_json(path: Path, doc: dict) -> None:
    atomic_write_text(path, json.dumps(finite(doc), indent=2) + "\n")


def write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def run_study(name: str, work, cases, plots, readme, meta: dict) -> None:
    """Run ``work`` over ``cases`` on the pool, then write the figures, ``summary.json`` (``meta``,
    the wall time, the environment and every run without its time series) and the README."""
    t0 = time.perf_counter()
    d = out_dir(name)
    with pool() as ex:
        rows = list(ex.map(work, cases))
    wall = time.perf_counter() - t0
    plots(rows, d)
    write_json(d / "summary.json", {"study": name, "wall_s": wall, **meta, "env": header_info(),
                                    "runs": [{k: v for k, v in r.items() if k != "series"} for r in rows]})
    readme(rows, wall, d)
    print(f"{name}: {len(rows)} runs in {wall:.1f} s -> {d}")


def g(x, digits: int = 3) -> str:
    """Compact number for tables."""
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if np.isinf(x):
        return "never" if x > 0 else "-inf"
    if not np.isfinite(x):
        return "nan"
    if x == 0:
        return "0"
    if 1e-2 <= abs(x) < 1e4:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def pct(x) -> str:
    """A share as a percentage with enough digits to tell 100 % from 99.97 %."""
    if x is None or not np.isfinite(x):
        return "-"
    return "100 %" if x == 1 else ("0 %" if x == 0 else f"{100 * x:.2f} %")


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(g(v) if not isinstance(v, str) else v for v in r) + " |" for r in rows]
    return "\n".join(lines)


def thin(t: np.ndarray, *ys, n: int = 1500):
    """At most about n samples for plotting (keeps the last)."""
    if t.size <= n:
        return (t, *ys)
    idx = np.unique(np.r_[np.linspace(0, t.size - 1, n).astype(int), t.size - 1])
    return (t[idx], *(y[idx] for y in ys))


def figure(*args, **kw):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt.subplots(*args, **kw)


def savefig(fig, path: Path):
    from heli_sym.reports.figures import savefig_atomic
    savefig_atomic(fig, path)


def header_info() -> dict:
    import platform
    return {"python": platform.python_version(), "cpus": os.cpu_count(), "git_commit": sim_results.git_commit(),
            "argv": sys.argv}


__all__ = ["AUX", "BREAKS"]


def far_metrics(res, t_from: float = T_STEADY) -> dict:
    """Behaviour of a run from a far initial state: bounded?, when each network takes over
    for good (v_i = 1 from then on), peak errors and inputs, errors after t_from."""
    t = res.t
    out = {"status": res.status, "t_reached": res.t_reached, "steps": res.steps,
           "wall_s": getattr(res, "wall_total", res.wall_s), "bounded": res.status == "ok"}
    if t.size < 3:
        return out
    for i in (1, 2):
        v, e, s, tau = res.sig(f"v{i}"), res.sig(f"e{i}"), res.sig(f"s{i}"), res.sig(f"tau{i}")
        below = np.nonzero(v < 1 - 1e-12)[0]
        if below.size == 0:
            t_in = 0.0
        elif below[-1] == t.size - 1:
            t_in = float("inf")
        else:
            t_in = float(t[below[-1] + 1])
        m = t >= t_from
        ms = steady_mask(t, t_from, S_CLEAN_S)
        out |= {f"t_in{i}": t_in, f"v{i}_below1_share": share(v < 1 - 1e-12, t),
                f"e{i}_max": float(np.max(np.abs(e))), f"tau{i}_max": float(np.max(np.abs(tau))),
                f"e{i}_rms_late": rms(e, t, m) if m.sum() > 2 else float("nan"),
                f"s{i}_rms_late": rms(s, t, ms) if ms.sum() > 2 else float("nan"),
                f"e{i}_final": float(abs(e[-1]))}
    out["dq3_range"] = [float(res.xp[:, 5].min()), float(res.xp[:, 5].max())]
    return out
