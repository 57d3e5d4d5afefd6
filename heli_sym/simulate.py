"""Closed-loop simulation runs: backends, chunked integration with progress, results files.

A backend integrates ``x = [xp (7), W1 (2187), W2 (19683)]`` from t0 to t1 with the
adaptive ROS34PW2 method and logs thinned samples ``(t, xp, y1, y2)``. The C backend calls
the generated library; the NumPy backend (:mod:`heli_sym.numpy_backend`) is an
independent implementation used as the test oracle and the benchmark peer.
"""

from __future__ import annotations

import ctypes
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .config import config_hash
from .controller import AUX, N_XP, NODES, ClosedLoop, breakpoints, initial_state, pack
from .errors import ConfigError, DataError
from .io import atomic_path, atomic_write_text
from .reference import BREAKS

N_STATE = N_XP + NODES[0] + NODES[1]
STATUS = {0: "ok", 1: "diverged", 2: "diverged"}
STEADY_T = 10.0


@dataclass
class Log:
    """Thinned samples gathered over the chunks of a run."""

    t: list = field(default_factory=list)
    xp: list = field(default_factory=list)
    y: list = field(default_factory=list)
    last: float = -1e300

    def arrays(self):
        if not self.t:
            return np.zeros(0), np.zeros((0, N_XP)), np.zeros((0, 2))
        return np.concatenate(self.t), np.concatenate(self.xp), np.concatenate(self.y)


# --- the C backend --------------------------------------------------------------------------
_D = ctypes.POINTER(ctypes.c_double)


def _p(a: np.ndarray):
    return a.ctypes.data_as(_D)


class CBackend:
    """The generated closed loop, compiled and loaded with ctypes."""

    name = "c"

    def __init__(self, path: Path | None = None):
        """Build (or take from the cache) the library of the current sources, or load ``path``,
        a library built from them otherwise (e.g. by ``make -C generated libheli.so``)."""
        from .codegen import build_library

        t0 = time.perf_counter()
        self.path, self.info = (Path(path), {"path": str(path)}) if path is not None else build_library()
        self.lib = ctypes.CDLL(str(self.path))
        self.lib.heli_advance.restype = ctypes.c_int
        self.lib.heli_advance.argtypes = [ctypes.c_double, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D, _D,
                                          ctypes.c_double, ctypes.c_double, ctypes.c_double, _D, ctypes.c_int,
                                          _D, ctypes.c_longlong, ctypes.c_double, _D, ctypes.c_int,
                                          ctypes.POINTER(ctypes.c_int), _D, _D, _D, _D]
        self.lib.heli_rhs_eval.argtypes = [ctypes.c_double, _D, _D, _D, _D, _D, _D, _D, _D]
        self.lib.heli_aux_series.argtypes = [ctypes.c_int, _D, _D, _D, _D, _D, _D, _D, _D, _D]
        self.lib.heli_step_full.argtypes = [ctypes.c_double, ctypes.c_double, _D, _D, _D, _D, _D, _D, _D,
                                            ctypes.c_double, _D, _D, _D]
        if self.lib.heli_n_state() != N_STATE:
            raise DataError(f"cached library {self.path} has {self.lib.heli_n_state()} states, expected {N_STATE}")
        self.info["load_s"] = time.perf_counter() - t0

    @staticmethod
    def _inputs(inp):
        # lattices are column-major in CasADi
        return [np.ascontiguousarray(inp[k].T.ravel() if inp[k].ndim == 2 else inp[k], dtype=float)
                for k in ("pp", "pc", "lat1", "lat2", "pm")]

    def rhs(self, t: float, x: np.ndarray, inp: dict) -> tuple[np.ndarray, np.ndarray]:
        """Full right-hand side xdot and network outputs y at (t, x)."""
        x = np.ascontiguousarray(x, dtype=float)
        xdot, y = np.zeros(N_STATE), np.zeros(2)
        args = self._inputs(inp)
        self.lib.heli_rhs_eval(t, _p(x), *map(_p, args), _p(xdot), _p(y))
        return xdot, y

    def aux(self, t: np.ndarray, xp: np.ndarray, y: np.ndarray, inp: dict) -> np.ndarray:
        """The logged signals (controller.AUX) of logged samples, in C (as :func:`aux_signals`)."""
        t, xp, y = (np.ascontiguousarray(a, dtype=float) for a in (t, xp, y))
        out = np.zeros((t.size, len(AUX)))
        if t.size and self.lib.heli_aux_series(t.size, _p(t), _p(xp), _p(y), *map(_p, self._inputs(inp)), _p(out)):
            raise RuntimeError("heli_aux_series failed")
        return out

    def step(self, t: float, h: float, x: np.ndarray, inp: dict, atol: np.ndarray, rtol: float):
        """One ROS34PW2 step (for tests): returns (x_new, scaled error, y at t)."""
        x = np.ascontiguousarray(x, dtype=float)
        xn, err, y = np.zeros(N_STATE), np.zeros(1), np.zeros(2)
        self.lib.heli_step_full(t, h, _p(x), *map(_p, self._inputs(inp)), _p(np.ascontiguousarray(atol)), rtol,
                                _p(xn), _p(err), _p(y))
        return xn, float(err[0]), y

    def advance(self, t0, t1, x, h, inp, atol, rtol, h_max, h_restart, breaks, bounds, max_steps,
                log_dt, log: Log, stats: np.ndarray):
        """Integrate x in place from t0 to t1; returns (status code, next step size)."""
        args = self._inputs(inp)
        cap = int(min((t1 - t0) / log_dt + 4, 400_000))  # thinned log; the C side stops logging when full
        lt, lx, ly = np.zeros(cap), np.zeros((cap, N_XP)), np.zeros((cap, 2))
        n = ctypes.c_int(0)
        last = np.array([log.last])
        hh = np.array([h])
        br = np.ascontiguousarray(breaks, dtype=float) if len(breaks) else np.zeros(1)
        status = self.lib.heli_advance(t0, t1, _p(x), _p(hh), *map(_p, args), _p(atol), rtol, h_max, h_restart,
                                       _p(br), len(breaks), _p(np.asarray(bounds, dtype=float)), int(max_steps),
                                       log_dt, _p(last), cap, ctypes.byref(n), _p(lt), _p(lx), _p(ly), _p(stats))
        if status < 0:
            raise MemoryError("heli_advance: out of memory")
        log.t.append(lt[:n.value].copy())
        log.xp.append(lx[:n.value].copy())
        log.y.append(ly[:n.value].copy())
        log.last = float(last[0])
        return status, float(hh[0])


def make_backend(name: str):
    """'c' (generated, compiled) or 'numpy' (independent oracle)."""
    if name == "c":
        return CBackend()
    if name == "numpy":
        from .numpy_backend import NumpyBackend

        return NumpyBackend()
    raise ConfigError(f"--backend: must be 'c' or 'numpy', got {name!r}")


# --- a run ----------------------------------------------------------------------------------
def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def initial_full_state(cfg: dict, knowledge: dict | None = None) -> np.ndarray:
    """x(0): plant state from the configuration, weights zero (or the stored W_bar)."""
    x = np.zeros(N_STATE)
    x[:N_XP] = initial_state(cfg)
    if knowledge is not None:
        x[N_XP:N_XP + NODES[0]] = knowledge["W1"]
        x[N_XP + NODES[0]:] = knowledge["W2"]
    return x


def tolerances(cfg: dict) -> np.ndarray:
    """Absolute tolerance per state: atol on q, q3' and the filter, atol_dq on q1', q2'
    (the yaw rate carries a 1030 rad/s azimuth ripple whose integral on q2 is below 1e-7 rad),
    atol_w on the weights."""
    sim = cfg["simulation"]
    a = np.full(N_STATE, sim["atol_w"])
    a[:N_XP] = sim["atol"]
    a[3:5] = sim["atol_dq"]
    return a


@dataclass
class Result:
    """Everything a run produced (arrays in SI units as documented in docs/results.md)."""

    cfg: dict
    backend: str
    status: str
    t_final: float
    t_reached: float
    steps: int
    rejected: int
    wall_s: float
    compile_s: float
    t: np.ndarray
    xp: np.ndarray
    y: np.ndarray
    aux: np.ndarray
    w_t: np.ndarray
    W1: np.ndarray
    W2: np.ndarray
    x_final: np.ndarray
    reason: str = ""
    build: dict = field(default_factory=dict)

    def sig(self, name: str) -> np.ndarray:
        return self.aux[:, AUX.index(name)]


def run(cfg: dict, backend="c", t_final: float | None = None, knowledge: dict | None = None,
        progress: bool = False, sync_dt: float | None = None, x0: np.ndarray | None = None) -> Result:
    """Integrate the closed loop of ``cfg``; never raises on divergence (status says it).

    ``sync_dt`` (s) is the chunk length: the integrator lands exactly on its multiples, where
    the weight history is sampled (default simulation.weight_log_dt).
    """
    sim = cfg["simulation"]
    tf = float(t_final if t_final is not None else sim["t_final"])
    be = make_backend(backend) if isinstance(backend, str) else backend
    inp = pack(cfg)
    x = initial_full_state(cfg, knowledge) if x0 is None else np.array(x0, dtype=float)
    atol = tolerances(cfg)
    breaks = breakpoints(cfg, tf)
    bounds = [sim["max_abs_q1"], sim["max_abs_q2"], sim["max_abs_dq3"]]
    sync = float(sync_dt or sim["weight_log_dt"])
    edges = list(np.arange(0.0, tf, sync)) + [tf]
    log, stats = Log(), np.zeros(6)
    w_t, W1, W2 = [0.0], [x[N_XP:N_XP + NODES[0]].copy()], [x[N_XP + NODES[0]:].copy()]
    h, status, reason = sim["h0"], 0, ""
    bar = _progress(tf, progress, be.name)
    t_start = time.perf_counter()
    for a, b in zip(edges[:-1], edges[1:]):
        status, h = be.advance(a, b, x, h, inp, atol, sim["rtol"], sim["h_max"], sim["h0"], breaks, bounds,
                               sim["max_steps"], sim["log_dt"], log, stats)
        if status != 0:
            reason = ("state NaN or outside its bound" if status == 1 else "step size underflow or step budget exhausted")
            break
        wmax = float(np.max(np.abs(x[N_XP:]))) if x.size > N_XP else 0.0
        if not wmax <= sim["max_abs_w"]:
            status, reason = 1, f"a network weight reached {wmax:.3g} (bound simulation.max_abs_w = {sim['max_abs_w']:g})"
            stats[4] = b
            break
        w_t.append(b)
        W1.append(x[N_XP:N_XP + NODES[0]].copy())
        W2.append(x[N_XP + NODES[0]:].copy())
        if bar is not None:
            bar.update(b - a)
            bar.set_postfix(steps=int(stats[0]))
    wall = time.perf_counter() - t_start
    if bar is not None:
        bar.close()
    t, xp, y = log.arrays()
    t_end = float(stats[4]) if status != 0 else tf
    if status == 0 or (np.all(np.isfinite(x[:N_XP])) and t_end > (t[-1] if t.size else -1)):
        # final sample at the end state (its network outputs from one RHS evaluation)
        _, yf = _rhs_y(be, t_end, x, inp)
        t, xp, y = np.r_[t, t_end], np.vstack([xp, x[:N_XP]]), np.vstack([y, yf])
    # in C where the backend has it (a CasADi map costs ~70 ms for a 78 s log)
    aux = be.aux(t, xp, y, inp) if hasattr(be, "aux") else aux_signals(t, xp, y, inp)
    return Result(cfg=cfg, backend=be.name, status=STATUS[status], t_final=tf, t_reached=t_end,
                  steps=int(stats[0]), rejected=int(stats[1]), wall_s=wall,
                  compile_s=float(getattr(be, "info", {}).get("compile_s", 0.0)), t=t, xp=xp, y=y, aux=aux,
                  w_t=np.array(w_t), W1=np.array(W1), W2=np.array(W2), x_final=x.copy(), reason=reason,
                  build=dict(getattr(be, "info", {})))


def _rhs_y(be, t, x, inp):
    if not np.all(np.isfinite(x)):
        return None, np.full(2, np.nan)
    return be.rhs(t, x, inp)


_AUX_MAP: dict = {}


def aux_signals(t: np.ndarray, xp: np.ndarray, y: np.ndarray, inp: dict) -> np.ndarray:
    """Logged signals (controller.AUX) for each sample, from the symbolic closed loop."""
    n = t.size
    if n == 0:
        return np.zeros((0, len(AUX)))
    if "f" not in _AUX_MAP:
        _AUX_MAP["f"] = ClosedLoop().aux_fn
    f = _AUX_MAP["f"].map(n, "serial")
    out = f(t[None, :], xp.T, y[:, 0][None, :], y[:, 1][None, :], inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
    return np.asarray(out).T


def _progress(tf: float, enabled: bool, name: str):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=tf, unit="s(sim)", desc=f"simulate [{name}]", bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s "
                "[{elapsed}<{remaining}{postfix}]", file=sys.stderr)


# --- metrics and files ----------------------------------------------------------------------
def _trapz(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


# The reference's q2d jumps (value 0.0032 rad, velocity 0.117 rad/s) at 12, 30, 48, 66 s decay
# in e2 as exp(-gamma2 t) whatever the controller does (docs/deviations.md row 12): "clean"
# metrics leave out E_CLEAN_S after each jump for e (e^-8 of the jump left), S_CLEAN_S for s
# (the loop settles s within milliseconds).
JUMPS = BREAKS[1::2]
E_CLEAN_S = 8.0
S_CLEAN_S = 0.2


def time_weights(t: np.ndarray) -> np.ndarray:
    """Trapezoidal time weight (s) of each sample."""
    if t.size < 2:
        return np.ones_like(t)
    d = np.diff(t)
    return np.r_[d[0] / 2, (d[:-1] + d[1:]) / 2, d[-1] / 2]


def masked_rms(x, t: np.ndarray, mask=None) -> float:
    """Time-weighted RMS of x over the samples in ``mask`` (NaN if none), in x's units."""
    w = time_weights(t)
    if mask is not None:
        w = w * mask
    if w.sum() <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(w * np.asarray(x) ** 2) / w.sum()))


def steady_mask(t: np.ndarray, t_from: float = STEADY_T, clean: float = 0.0, t_to: float | None = None) -> np.ndarray:
    """Samples with t >= t_from (s) (and <= t_to), without the ``clean`` seconds after each jump."""
    m = t >= t_from
    if t_to is not None:
        m &= t <= t_to
    for b in JUMPS:
        if clean > 0:
            m &= ~((t >= b - 1e-9) & (t < b + clean))
    return m


def error_metrics(t: np.ndarray, e: np.ndarray, t_from: float = STEADY_T) -> dict:
    """RMS, integral absolute error and max |e| over t >= t_from (time-weighted)."""
    m = t >= t_from
    if m.sum() < 2:
        return {"rms": float("nan"), "max_abs_steady": float("nan"), "iae": float("nan")}
    tt, ee = t[m], e[m]
    span = tt[-1] - tt[0]
    return {"rms": float(np.sqrt(_trapz(ee**2, tt) / span)), "max_abs_steady": float(np.max(np.abs(ee))),
            "iae": _trapz(np.abs(ee), tt)}


def summary(res: Result) -> dict:
    """The summary.json document (fields fixed by issue 3; more are welcome)."""
    e1, e2 = res.sig("e1"), res.sig("e2")
    return {
        "status": res.status, "reason": res.reason, "backend": res.backend, "t_final": res.t_final,
        "t_reached": res.t_reached, "steps": res.steps, "rejected_steps": res.rejected, "wall_s": res.wall_s,
        "compile_s": res.compile_s,
        "metrics": {"e1": error_metrics(res.t, e1) | {"rms_all": error_metrics(res.t, e1, 0.0)["rms"]},
                    "e2": error_metrics(res.t, e2) | {"rms_all": error_metrics(res.t, e2, 0.0)["rms"]}},
        "final": {"dq3": float(res.xp[-1, 5]) if res.xp.size else float("nan"),
                  "q": [float(v) for v in res.xp[-1, :3]] if res.xp.size else []},
        "controller": res.cfg["controller"]["kind"], "config_hash": config_hash(res.cfg),
        "version": __version__, "samples": int(res.t.size),
    }


def finite_or_none(obj):
    """Replace NaN/inf by None (null) so the JSON is standard."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_results(res: Result, out: Path) -> dict:
    """Write DIR/results.h5 and DIR/summary.json atomically, as a pair (a lock in DIR); return
    the summary."""
    import h5py

    out.mkdir(parents=True, exist_ok=True)
    doc = finite_or_none(summary(res))

    def write(tmp: Path):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = "heli-sym results"
            f.attrs["format_version"] = 1
            f.attrs["heli_sym_version"] = __version__
            f.attrs["git_commit"] = git_commit()
            f.attrs["config"] = json.dumps(res.cfg, sort_keys=True)
            f.attrs["config_hash"] = config_hash(res.cfg)
            f.attrs["status"] = res.status
            f.attrs["backend"] = res.backend
            cols = {"t": (res.t, "s"), "q": (res.xp[:, 0:3], "m, rad, rad"), "dq": (res.xp[:, 3:6], "m/s, rad/s, rad/s"),
                    "q_d": (np.column_stack([res.sig("q1d"), res.sig("q2d")]), "m, rad"),
                    "dq_d": (np.column_stack([res.sig("dq1d"), res.sig("dq2d")]), "m/s, rad/s"),
                    "e": (np.column_stack([res.sig("e1"), res.sig("e2")]), "m, rad"),
                    "s": (np.column_stack([res.sig("s1"), res.sig("s2")]), "m/s, rad/s"),
                    "tau": (np.column_stack([res.sig("tau1"), res.sig("tau2")]), "1 (collective inputs)"),
                    "v1": (res.sig("v1"), "1"), "v2": (res.sig("v2"), "1"),
                    "nn1": (res.sig("y1"), "1 (W1^T S1)"), "nn2": (res.sig("y2"), "1 (W2^T S2)"),
                    "ddq3_hat": (res.sig("ddq3_hat"), "rad/s^2 (filtered)"), "filter_state": (res.xp[:, 6], "rad/s"),
                    "weights/t": (res.w_t, "s"), "weights/W1": (res.W1, "1"), "weights/W2": (res.W2, "1")}
            for name, (arr, unit) in cols.items():
                d = f.create_dataset(name, data=np.asarray(arr), compression="gzip" if arr.size > 10000 else None)
                d.attrs["units"] = unit
            fs = f.create_dataset("final_state", data=res.x_final)
            fs.attrs["units"] = "m, rad, rad, m/s, rad/s, rad/s, rad/s, 1 (weights)"
            fs.attrs["layout"] = "q1, q2, q3, q1', q2', q3', filter state, W1 (2187), W2 (19683)"
            f.attrs["summary"] = json.dumps(doc)

    from filelock import FileLock

    # each file lands atomically; the lock keeps the pair from one run when two share DIR
    with FileLock(str(out / ".heli-sym-results.lock"), timeout=600):
        atomic_path(out / "results.h5", write)
        atomic_write_text(out / "summary.json", json.dumps(doc, indent=2) + "\n")
    return doc


def read_results(path: Path) -> dict:
    """Load a results file (DataError if missing or corrupt)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return {k: f[k][()] for k in ("t", "q", "dq", "e", "tau", "nn1", "nn2", "v1", "v2")} | {
                "config": json.loads(f.attrs["config"]), "summary": json.loads(f.attrs["summary"]),
                "W_t": f["weights/t"][()], "W1": f["weights/W1"][()], "W2": f["weights/W2"][()]}
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"results file '{path}': cannot be read ({exc})") from None
