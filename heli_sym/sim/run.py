"""One closed-loop run: integrated in chunks with progress, its logged signals formed, its
Result returned. The backends are in :mod:`heli_sym.sim.backend`."""

from __future__ import annotations

import sys
import time

import numpy as np

from ..control.closed_loop import ClosedLoop
from ..control.vectors import AUX, N_STATE, N_XP, NODES
from ..errors import ConfigError
from .backend import Log
from .results import Result

STATUS = {0: "ok", 1: "diverged", 2: "diverged"}


def initial_full_state(cfg, knowledge=None) -> np.ndarray:
    """x(0): the configuration's plant state, weights zero (or a knowledge's stored ``W1``, ``W2``)."""
    x = np.zeros(N_STATE)
    x[:N_XP] = cfg.initial_state
    if knowledge is not None:
        x[N_XP:N_XP + NODES[0]] = knowledge.W1
        x[N_XP + NODES[0]:] = knowledge.W2
    return x


def make_backend(name: str):
    """'c' (generated, compiled) or 'numpy' (independent oracle)."""
    if name == "c":
        from .c_backend import CBackend

        return CBackend()
    if name == "numpy":
        from .numpy_backend import NumpyBackend

        return NumpyBackend()
    raise ConfigError(f"--backend: must be 'c' or 'numpy', got {name!r}")


def run(cfg, backend="c", t_final: float | None = None, knowledge=None,
        progress: bool = False, sync_dt: float | None = None, x0: np.ndarray | None = None) -> Result:
    """Integrate the closed loop of the Config ``cfg``; never raises on divergence (status says it).

    ``backend`` is ``"c"``, ``"numpy"`` or a backend object; ``knowledge`` (anything with ``W1``,
    ``W2``) sets the initial weights.

    ``sync_dt`` (s) is the chunk length: the integrator lands exactly on its multiples, where
    the weight history is sampled (default simulation.weight_log_dt).
    """
    sim = cfg.simulation
    tf = float(t_final if t_final is not None else sim.t_final)
    be = make_backend(backend) if isinstance(backend, str) else backend
    inp = cfg.packed
    x = initial_full_state(cfg, knowledge) if x0 is None else np.array(x0, dtype=float)
    atol = cfg.tolerances
    breaks = cfg.breakpoints(tf)
    bounds = [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]
    sync = float(sync_dt or sim.weight_log_dt)
    edges = list(np.arange(0.0, tf, sync)) + [tf]
    log, stats = Log(), np.zeros(6)
    w_t, W1, W2 = [0.0], [x[N_XP:N_XP + NODES[0]].copy()], [x[N_XP + NODES[0]:].copy()]
    h, status, reason = sim.h0, 0, ""
    bar = _progress(tf, progress, be.name)
    t_start = time.perf_counter()
    for a, b in zip(edges[:-1], edges[1:]):
        status, h = be.advance(a, b, x, h, inp, atol, sim.rtol, sim.h_max, sim.h0, breaks, bounds,
                               sim.max_steps, sim.log_dt, log, stats)
        if status != 0:
            reason = ("state NaN or outside its bound" if status == 1 else "step size underflow or step budget exhausted")
            break
        wmax = float(np.max(np.abs(x[N_XP:]))) if x.size > N_XP else 0.0
        if not wmax <= sim.max_abs_w:
            status, reason = 1, f"a network weight reached {wmax:.3g} (bound simulation.max_abs_w = {sim.max_abs_w:g})"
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
