"""One closed-loop run: integrated in chunks with progress, its logged signals formed, each
chunk handed to a sink (in memory: a Result; or streamed to files). The backends are in
:mod:`heli_sym.sim.backend`."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from ..control.closed_loop import closed_loop
from ..control.vectors import AUX, N_XP
from ..errors import ConfigError
from .backend import Log
from .results import MemorySink, Result, RunEnd, RunInfo  # noqa: F401  (Result: the default sink's)


def initial_full_state(cfg, knowledge=None) -> np.ndarray:
    """x(0): the configuration's plant state, weights zero (or a knowledge's stored ``W1``, ``W2``),
    sized by the configuration's networks (``cfg.networks``)."""
    spec = cfg.networks
    x = np.zeros(spec.n_state)
    x[:N_XP] = cfg.initial_state
    if knowledge is not None:
        x[spec.weights(0)] = knowledge.W1
        x[spec.weights(1)] = knowledge.W2
    return x


def weights_of(spec, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copies of the weights ``W1``, ``W2`` in the full state ``x`` of specification ``spec``."""
    return x[spec.weights(0)].copy(), x[spec.weights(1)].copy()


def make_backend(name: str, spec=None):
    """'c' (generated, compiled) or 'numpy' (independent oracle) for the networks' specification
    ``spec`` (a :class:`~heli_sym.control.networks.NetworkSpec`; default: the default
    configuration's)."""
    if name not in ("c", "numpy"):
        raise ConfigError(f"--backend: must be 'c' or 'numpy', got {name!r}")
    if spec is None:
        from ..config import load_config

        spec = load_config("default").networks
    if name == "c":
        from .c_backend import CBackend

        return CBackend(spec)
    from .numpy_backend import NumpyBackend

    return NumpyBackend(spec)


def check_backend(be, spec) -> None:
    """ConfigError if the backend object ``be`` was made for another specification than ``spec``
    (a backend without a ``spec`` attribute is taken as it is)."""
    have = getattr(be, "spec", None)
    if have is not None and have != spec:
        raise ConfigError(f"{spec.difference(have)}: the {getattr(be, 'name', 'given')} backend was made for "
                          f"other networks than the configuration's; make one with make_backend(name, cfg.networks)")


NO_BUDGET = 2**62


def chunk_edges(t_final: float, sync: float):
    """The chunks ``(a, b)`` of a run, generated as needed: ``[k sync, (k + 1) sync]`` (the last
    ending at ``t_final``), the multiples of ``sync`` as ``np.arange(0, t_final, sync)`` has them."""
    k = 0
    while (a := k * sync) < t_final:
        b = (k + 1) * sync
        yield a, (b if b < t_final else t_final)
        k += 1


def step_budget(max_steps_per_s: int, t: float) -> int:
    """The cumulative step budget at time t (s): ``ceil(max_steps_per_s t) + 1000``, or none (0)."""
    return math.ceil(max_steps_per_s * t) + 1000 if max_steps_per_s > 0 else NO_BUDGET


def _stopped(code: int, detail: float, steps: int, t: float, rate: int) -> tuple[str, str]:
    """The status and reason of a backend's non-zero status code (``stats[5]`` its detail)."""
    if code == 1:
        return "diverged", "state NaN or outside its bound"
    if int(detail) == 2:
        return "step_budget", (f"step budget exhausted: {steps} steps by t = {t:.6g} s "
                               f"(simulation.max_steps_per_s = {rate})")
    return "step_underflow", f"step size underflow at t = {t:.6g} s"


def knowledge_provenance(knowledge) -> dict | None:
    """``{"path", "sha256", "learned_config_hash"}`` of a knowledge (anything with those
    attributes; a Knowledge never saved has no path)."""
    if knowledge is None:
        return None
    path = getattr(knowledge, "path", None)
    return {"path": str(Path(path).resolve()) if path else None, "sha256": getattr(knowledge, "sha256", None),
            "learned_config_hash": getattr(knowledge, "learned_config_hash", None)}


def run(cfg, backend="c", t_final: float | None = None, knowledge=None,
        progress: bool = False, sync_dt: float | None = None, x0: np.ndarray | None = None, sink=None):
    """Integrate the closed loop of the Config ``cfg``; never raises on divergence or an
    exhausted step budget (the status says it: ``ok``, ``diverged``, ``step_underflow``,
    ``step_budget``).

    ``backend`` is ``"c"``, ``"numpy"`` or a backend object made for the configuration's networks
    (``make_backend(name, cfg.networks)``; one made for others is refused, ConfigError naming the
    first differing field); ``knowledge`` (anything with ``W1``,
    ``W2``) sets the initial weights (and, for a learned controller, is recorded: path, sha256).

    ``sync_dt`` (s) is the chunk length: the integrator lands exactly on its multiples, where
    the weight history is sampled (default simulation.weight_log_dt). The chunks are handed to
    ``sink`` as they come (:class:`~heli_sym.sim.results.MemorySink` by default, whose
    :class:`Result` is returned; a :class:`~heli_sym.sim.results.FileSink` streams them to a
    directory and returns a :class:`~heli_sym.sim.results.StreamedRun`). Memory beyond the sink's
    is independent of the run's length.
    """
    sim = cfg.simulation
    tf = float(t_final if t_final is not None else sim.t_final)
    spec = cfg.networks
    be = make_backend(backend, spec) if isinstance(backend, str) else backend
    check_backend(be, spec)
    inp = cfg.packed
    x = initial_full_state(cfg, knowledge) if x0 is None else np.array(x0, dtype=float)
    atol = cfg.tolerances
    breaks = cfg.breakpoints(tf)
    bounds = [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]
    sync = float(sync_dt or sim.weight_log_dt)
    info = dict(getattr(be, "info", {}))
    sink = MemorySink() if sink is None else sink
    sink.open(RunInfo(cfg=cfg, backend=be.name, t_final=tf, build=info, compile_s=float(info.get("compile_s", 0.0)),
                      knowledge=knowledge_provenance(knowledge) if cfg.controller.kind == "learned" else None))
    # in C where the backend has it (a CasADi map costs ~70 ms for a 78 s log)
    aux_of = (lambda t, xp, y: be.aux(t, xp, y, inp)) if hasattr(be, "aux") else (
        lambda t, xp, y: aux_signals(t, xp, y, inp, spec))
    stats = np.zeros(6)
    h, status, reason = sim.h0, "ok", ""
    log_last, t_sample = -1e300, -1.0
    bar = _progress(tf, progress, be.name)
    wall = 0.0
    try:
        sink.chunk(np.zeros(0), np.zeros((0, N_XP)), np.zeros((0, 2)), np.zeros((0, len(AUX))),
                   (0.0, *weights_of(spec, x)))
        sink.progress(0.0, 0, 0, x, 0.0)
        for a, b in chunk_edges(tf, sync):
            t_start = time.perf_counter()
            log = Log(last=log_last)
            code, h = be.advance(a, b, x, h, inp, atol, sim.rtol, sim.h_max, sim.h0, breaks, bounds,
                                 step_budget(sim.max_steps_per_s, b), sim.log_dt, log, stats)
            log_last = log.last
            weights = None
            if code != 0:
                status, reason = _stopped(code, stats[5], int(stats[0]), float(stats[4]), sim.max_steps_per_s)
            else:
                wmax = float(np.max(np.abs(x[N_XP:]))) if x.size > N_XP else 0.0
                if not wmax <= sim.max_abs_w:
                    status = "diverged"
                    reason = f"a network weight reached {wmax:.3g} (bound simulation.max_abs_w = {sim.max_abs_w:g})"
                    stats[4] = b
                else:
                    weights = (b, *weights_of(spec, x))
            wall += time.perf_counter() - t_start
            t, xp, y = log.arrays()
            if t.size:
                t_sample = float(t[-1])
            sink.chunk(t, xp, y, aux_of(t, xp, y), weights)
            if status != "ok":
                break
            sink.progress(b, int(stats[0]), int(stats[1]), x, wall)
            if bar is not None:
                bar.update(b - a)
                bar.set_postfix(steps=int(stats[0]))
        if bar is not None:
            bar.close()
        t_end = float(stats[4]) if status != "ok" else tf
        if status == "ok" or (np.all(np.isfinite(x[:N_XP])) and t_end > t_sample):
            # final sample at the end state (its network outputs from one RHS evaluation)
            _, yf = _rhs_y(be, t_end, x, inp)
            t, xp, y = np.array([t_end]), x[:N_XP].copy()[None, :], np.asarray(yf, dtype=float)[None, :]
            sink.chunk(t, xp, y, aux_of(t, xp, y))
    except BaseException as exc:
        if bar is not None:
            bar.close()
        sink.abort(exc)
        raise
    return sink.close(RunEnd(status=status, reason=reason, t_reached=t_end, steps=int(stats[0]),
                             rejected=int(stats[1]), wall_s=wall, x_final=x.copy()))


def _rhs_y(be, t, x, inp):
    if not np.all(np.isfinite(x)):
        return None, np.full(2, np.nan)
    return be.rhs(t, x, inp)


def aux_signals(t: np.ndarray, xp: np.ndarray, y: np.ndarray, inp: dict, spec=None) -> np.ndarray:
    """Logged signals (controller.AUX) for each sample, from the symbolic closed loop of the
    networks' specification ``spec`` (default: the default configuration's)."""
    n = t.size
    if n == 0:
        return np.zeros((0, len(AUX)))
    if spec is None:
        from ..config import load_config

        spec = load_config("default").networks
    f = closed_loop(spec).aux_fn.map(n, "serial")
    out = f(t[None, :], xp.T, y[:, 0][None, :], y[:, 1][None, :], inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
    return np.asarray(out).T


def _progress(tf: float, enabled: bool, name: str):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=tf, unit="s(sim)", desc=f"simulate [{name}]", bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s "
                "[{elapsed}<{remaining}{postfix}]", file=sys.stderr)
