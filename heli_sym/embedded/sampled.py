"""The sampled-data closed loop: the embedded controller (:mod:`heli_sym.embedded.controller`) at a
sample rate, the plant (:mod:`heli_sym.embedded.plant`) between samples with its inputs held.

At each sample ``k`` (``t = k T``, ``T = 1 / rate``): the plant state ``x = (q, dq)`` is measured,
``heli_ctrl_step`` forms ``tau``, and ``tau`` is held over ``[t, t + T]`` while the plant is
advanced by classical RK4 in ``n`` substeps (``heli_plant_hold``). The loop is C
(``templates/sampled.c``), compiled with the plant and the controller into one shared library
per configuration (the sample period is set at run time, so one build serves every rate), cached
by content hash (:func:`heli_sym.embedded.plant.compile_library`), and driven from here
with ctypes in chunks of ``simulation.weight_log_dt``, so that the weight history is sampled and
progress reported; the result is a :class:`heli_sym.sim.results.Result`, as
:func:`heli_sym.sim.run.run` returns (summaries, metrics, the results files).

**The plant's substep.** By default the smallest ``n`` with ``T / n <= 0.1 ms``
(:data:`MAX_SUBSTEP`). Between samples the plant has its inputs held, so nothing in it is stiff
(the closed loop's fast modes are the controller's feedback, which the hold cuts); what sets the
step is the rotor-azimuth ripple: ``M22`` and ``D`` vary with ``cos(2 m22_k q3)``, at
``2 m22_k |q3'| = 8.29 x 124.7 = 1030 rad/s``. At ``h = 0.1 ms``, ``h omega = 0.10`` and RK4's
relative error per step on that oscillation is about ``(h omega)^5 / 120 = 1e-7``: ten substeps
a sample in place of one change the closed loop's states by 4e-11 (rad/s) over a second at
10 kHz, the plant's alone by 1e-11 over 0.2 s (``tests/test_sampled.py``,
``tests/test_plant_c.py``, which also checks the order 4), far below the sampling's own effect
(first order in T: 2.6e-5 rad in q3 at 40 kHz).

**Chattering.** While network 2 is off (``v2 = 0``, the first second of the default run), the
robust term of channel 2 (slope ``f2U^2 / omega2 = 10`` through ``b2 = c22 q3'^2 = -2380``) gives
the continuous loop a mode near -6e4 1/s, not the -7000 1/s of hover with the networks on. Below
about 30 kHz (``T |lambda| > 2``) the sampled loop then chatters in channel 2: bounded (the tanh
saturates) and it settles once ``v2`` rises, but there the state is sensitive to perturbations
of 1e-12 at the 1e-3 rad/s level in dq2 (a different substep, compiler or CPU moves it that much).

The measurements are exact (no noise, no quantization, no delay beyond the hold); the
controller's derivative filter and weight law are its own discretization (exact for the held
sample, see ``templates/heli_ctrl.c``).
"""

from __future__ import annotations

import ctypes
import math
import tempfile
import time
from numbers import Real
from pathlib import Path

import numpy as np

from ..control.vectors import AUX, N_XP
from ..errors import ConfigError
from ..sim.results import MemorySink, RunEnd, RunInfo
from ..sim.run import knowledge_provenance
from .plant import TEMPLATES, compile_library, set_plant_signatures, write_plant
from .rate import validate_rate

MAX_SUBSTEP = 1e-4   # s: the plant's largest RK4 substep (the 1030 rad/s azimuth ripple, module docstring)

_D = ctypes.POINTER(ctypes.c_double)
_LL = ctypes.POINTER(ctypes.c_longlong)


def default_substeps(rate_hz: float) -> int:
    """The smallest n with ``T / n <= MAX_SUBSTEP`` (``T = 1 / rate_hz``)."""
    return max(1, math.ceil(1.0 / (rate_hz * MAX_SUBSTEP) * (1 - 1e-12)))


def write_sampled(cfg, out_dir: Path | str, rate_hz: float, knowledge=None) -> list[Path]:
    """Write the sources of the sampled loop into ``out_dir``: the controller
    (``write_controller``, without its rate check: a rate that is too low is simulated, and
    diverges), the plant, ``heli_sampled.c`` and ``heli_sampled.h``. Return the paths."""
    from .controller import write_controller

    out = Path(out_dir)
    files = list(write_controller(cfg, out, rate_hz, knowledge=knowledge, check=False))
    files += write_plant(cfg, out)
    for name in ("sampled.c", "sampled.h"):
        dst = out / f"heli_{name}"
        dst.write_text((TEMPLATES / name).read_text(encoding="utf-8"))
        files.append(dst)
    return files


LIBRARY_RATE = 10000.0   # Hz: the rate the simulation library's sources are written for (any rate runs)


def sampled_library(cfg, knowledge=None) -> tuple[Path, dict]:
    """The shared library of the sampled loop of ``cfg`` (built or taken from the cache): its
    path and build information (key, compiler, cached, compile_s, generate_s). One library
    serves every rate: the sources are written for :data:`LIBRARY_RATE` and the period is set
    when a run starts (``heli_ctrl_init_period``). Its key covers every source, so the
    configuration's numbers and a learned controller's ``W_bar``."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="heli-sampled-") as tmp:
        files = write_sampled(cfg, tmp, LIBRARY_RATE, knowledge)
        gen_s = time.perf_counter() - t0
        # the controller's standalone program (its own main) is not part of the library
        srcs = [f for f in files if f.suffix in (".c", ".h") and not f.name.endswith("_main.c")]
        lib, info = compile_library(srcs, "heli-sampled")
    return lib, info | {"generate_s": gen_s}


class SampledLoop:
    """The compiled sampled loop of one configuration at one rate, loaded with ctypes: one
    controller state (``reset`` starts it again), the plant state ``x``, and the time in samples."""

    def __init__(self, cfg, rate_hz: float, knowledge=None, substeps: int | None = None):
        self.cfg = cfg
        self.rate = validate_rate(rate_hz)
        if substeps is None:
            substeps = default_substeps(self.rate)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ConfigError(f"substeps: must be a positive integer, got {substeps!r}")
        self.substeps = substeps
        path, self.info = sampled_library(cfg, knowledge)
        self.lib = lib = ctypes.CDLL(str(path))
        _signatures(lib)
        sizes = np.zeros(4, dtype=np.int64)
        lib.heli_sampled_sizes(sizes.ctypes.data_as(_LL))
        nbytes, n1, n2, naux = (int(v) for v in sizes)
        if (n1, n2) != tuple(cfg.networks.nodes) or naux != len(AUX):
            raise RuntimeError(f"sampled library sizes ({n1}, {n2}, {naux}) differ from the configuration's "
                               f"({cfg.networks.nodes}, {len(AUX)} logged signals)")
        self.n1, self.n2 = n1, n2
        self.T = 1.0 / self.rate
        # the controller's states: plain structs, aligned as doubles are
        self._s = np.zeros(nbytes // 8 + 1)
        self._scratch = np.zeros_like(self._s)
        self.p = np.ascontiguousarray(cfg.packed["pp"], dtype=float)
        self.d_printed = 1.0 if cfg.plant.d_variant == "printed" else 0.0
        sim = cfg.simulation
        self.bounds = np.array([sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3], dtype=float)
        self.reset()

    def reset(self, x0=None) -> None:
        """Start at sample 0 from the plant state ``x0`` (q, dq; default the configuration's):
        ``heli_ctrl_init_period`` with the period ``1 / rate``."""
        self.x = np.array(self.cfg.initial_state[:6] if x0 is None else x0, dtype=float)
        self.k = 0
        self.lib.heli_ctrl_init_period(self._sp, self.x.ctypes.data_as(_D), self.T)
        if self.lib.heli_ctrl_period(self._sp) != self.T:
            raise RuntimeError("the embedded controller did not take the sample period")

    @property
    def _sp(self):
        return self._s.ctypes.data_as(ctypes.c_void_p)

    def advance(self, n_samples: int, log_every: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Run ``n_samples`` samples; return (status 0 ok / 1 diverged, the logged t, xp (n x 7), aux)."""
        cap = n_samples // log_every + 2
        lt, lxp, laux = np.empty(cap), np.empty((cap, N_XP)), np.empty((cap, len(AUX)))
        counts = np.zeros(2, dtype=np.int64)
        code = self.lib.heli_sampled_run(self._sp, self.x.ctypes.data_as(_D), self.k, n_samples, self.substeps,
                                         self.p.ctypes.data_as(_D), self.d_printed, self.bounds.ctypes.data_as(_D),
                                         log_every, cap, lt.ctypes.data_as(_D), lxp.ctypes.data_as(_D),
                                         laux.ctypes.data_as(_D), counts.ctypes.data_as(_LL))
        self.k += int(counts[0])
        n = int(counts[1])
        return int(code), lt[:n].copy(), lxp[:n].copy(), laux[:n].copy()

    def peek(self) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray]:
        """The controller's view at the current sample without advancing: (status, the filter
        state xf, the logged signals (order AUX; NaN if the controller refused the state), W1, W2)."""
        xf = ctypes.c_double(np.nan)
        aux = np.full(len(AUX), np.nan)
        w1, w2 = np.empty(self.n1), np.empty(self.n2)
        code = self.lib.heli_sampled_peek(self._sp, self._scratch.ctypes.data_as(ctypes.c_void_p),
                                          self.x.ctypes.data_as(_D), ctypes.byref(xf), aux.ctypes.data_as(_D),
                                          w1.ctypes.data_as(_D), w2.ctypes.data_as(_D))
        return int(code), float(xf.value), aux, w1, w2

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the weights the controller used at its last sample (the initial ones before any)."""
        out = []
        for n, size in ((0, self.n1), (1, self.n2)):
            ptr = self.lib.heli_ctrl_weights(self._sp, n)
            out.append(np.ctypeslib.as_array(ptr, shape=(size,)).copy() if size else np.zeros(0))
        return out[0], out[1]


def _signatures(lib) -> None:
    vp, i, d, ll = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_longlong
    set_plant_signatures(lib)
    for name, res, args in (
            ("heli_sampled_sizes", None, [_LL]), ("heli_ctrl_period", d, [vp]),
            ("heli_sampled_run", i, [vp, _D, ll, ll, i, _D, d, _D, ll, ll, _D, _D, _D, _LL]),
            ("heli_sampled_peek", i, [vp, vp, _D, _D, _D, _D, _D]),
            ("heli_ctrl_init_period", None, [vp, _D, d]), ("heli_ctrl_weights", _D, [vp, i])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args


_Y = [AUX.index("y1"), AUX.index("y2")]


def _sample_edges(n_total: int, every: float, rate: float):
    """The chunk ends in samples: round(j every rate), j = 1, 2, ..., the last n_total."""
    j, last = 1, 0
    while last < n_total:
        b = min(n_total, max(last + 1, round(j * every * rate)))
        yield last, b
        last, j = b, j + 1


def run_sampled(cfg, rate_hz: float, t_final: float | None = None, knowledge=None, substeps: int | None = None,
                progress=None, sink=None):
    """Simulate the sampled-data closed loop of ``cfg``: the embedded controller sampled at
    ``rate_hz`` (Hz), its inputs held on the plant between samples (module docstring).

    Returns a :class:`~heli_sym.sim.results.Result` (or what ``sink`` returns, e.g. a
    :class:`~heli_sym.sim.results.FileSink`'s ``StreamedRun``) with ``backend = "embedded"``,
    ``steps`` the samples taken, the rate and substeps in ``build``. Never raises on divergence:
    a plant state not finite or outside ``simulation.max_abs_q1/q2/dq3``, or a weight beyond
    ``simulation.max_abs_w``, ends the run with status ``"diverged"``.

    ``t_final`` (s; default ``simulation.t_final``) is reached at the first sample at or after
    it (``ceil(t_final rate)`` samples). The samples are logged every ``simulation.log_dt``
    (rounded to whole samples, at least one), the weight history every
    ``simulation.weight_log_dt`` (likewise) and at the end; ``xp`` is the measured plant state
    with the controller's filter state, ``aux`` the controller's signals at that sample.
    ``knowledge`` (``W1``, ``W2``): the stored ``W_bar`` of ``controller.kind = "learned"``
    (required there, refused otherwise). ``substeps``: the plant's RK4 substeps per sample
    (default :func:`default_substeps`). ``progress``: True for a progress bar on a terminal, or a
    callable ``progress(t, t_final)`` called after every chunk.

    Raises ConfigError for a rate that is not a positive number, bad substeps or t_final, or a
    controller kind the embedded controller does not have (model-based).
    """
    rate = validate_rate(rate_hz)
    sim = cfg.simulation
    tf = sim.t_final if t_final is None else t_final
    if isinstance(tf, bool) or not isinstance(tf, Real) or not (math.isfinite(tf) and tf > 0):
        raise ConfigError(f"t_final: must be a positive number of seconds, got {t_final!r}")
    kind = cfg.controller.kind
    if kind == "learned" and knowledge is None:
        raise ConfigError("knowledge: required by controller.kind = 'learned' (a Knowledge from heli_sym.learn)")
    if kind != "learned" and knowledge is not None:
        raise ConfigError("knowledge: only used with controller.kind = 'learned'")
    tf = float(tf)
    loop = SampledLoop(cfg, rate, knowledge, substeps)
    T = loop.T
    n_total = max(1, math.ceil(tf * rate * (1 - 1e-12)))
    log_every = max(1, round(sim.log_dt * rate))
    spec = cfg.networks
    info = dict(loop.info) | {"rate_hz": rate, "period_s": T, "substeps": loop.substeps, "samples": n_total,
                              "log_every": log_every}
    sink = MemorySink() if sink is None else sink
    sink.open(RunInfo(cfg=cfg, backend="embedded", t_final=tf, build=info, compile_s=float(info["compile_s"]),
                      knowledge=knowledge_provenance(knowledge) if kind == "learned" else None))
    bar = _bar(tf, progress)
    status, reason, wall = "ok", "", 0.0
    W1, W2 = loop.weights()

    def full(xf, w1, w2):
        x = np.empty(spec.n_state)
        x[:6], x[6] = loop.x, xf
        x[spec.weights(0)], x[spec.weights(1)] = w1, w2
        return x

    try:
        sink.chunk(np.zeros(0), np.zeros((0, N_XP)), np.zeros((0, 2)), np.zeros((0, len(AUX))), (0.0, W1, W2))
        x_full = full(loop.x[5], W1, W2)
        sink.progress(0.0, 0, 0, x_full, 0.0)
        for a, b in _sample_edges(n_total, sim.weight_log_dt, rate):
            t0 = time.perf_counter()
            code, t, xp, aux = loop.advance(b - a, log_every)
            _, xf, _, W1, W2 = loop.peek()
            wall += time.perf_counter() - t0
            weights = None
            if code != 0:
                status, reason = "diverged", (f"plant state not finite or outside its bound at t = {loop.k * T:.6g} s "
                                              f"(sampled at {rate:g} Hz)")
            else:
                wmax = max(float(np.max(np.abs(W1), initial=0.0)), float(np.max(np.abs(W2), initial=0.0)))
                if not wmax <= sim.max_abs_w:
                    status = "diverged"
                    reason = f"a network weight reached {wmax:.3g} (bound simulation.max_abs_w = {sim.max_abs_w:g})"
                else:
                    weights = (loop.k * T, W1, W2)
            sink.chunk(t, xp, aux[:, _Y], aux, weights)
            x_full = full(xf, W1, W2)
            if status != "ok":
                break
            sink.progress(loop.k * T, loop.k, 0, x_full, wall)
            if callable(progress):
                progress(loop.k * T, tf)
            elif bar is not None:
                bar.update(b * T - a * T)
        if bar is not None:
            bar.close()
        t_end = loop.k * T
        # the final sample at the end state, as the controller sees it there
        code, xf, aux, _, _ = loop.peek()
        if np.all(np.isfinite(loop.x)):
            xp_end = np.append(loop.x, xf)[None, :]
            sink.chunk(np.array([t_end]), xp_end, aux[None, _Y], aux[None, :])
    except BaseException as exc:
        if bar is not None:
            bar.close()
        sink.abort(exc)
        raise
    return sink.close(RunEnd(status=status, reason=reason, t_reached=t_end, steps=loop.k, rejected=0, wall_s=wall,
                             x_final=x_full))


def _bar(tf: float, progress):
    import sys

    if progress is not True or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=tf, unit="s(sim)", desc="simulate [embedded]", file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s [{elapsed}<{remaining}]")


__all__ = ["LIBRARY_RATE", "MAX_SUBSTEP", "SampledLoop", "default_substeps", "run_sampled", "sampled_library",
           "write_sampled"]


def stability_limit(cfg, t_final: float, knowledge=None, tol: float = 1.05) -> dict:
    """The lowest sample rate (Hz) at which the sampled-data loop of ``cfg`` (``run_sampled``)
    reaches ``t_final`` within its bounds, bisected from around the estimate ``minimum_rate``:
    ``{"estimate_hz", "lambda", "stable_hz", "unstable_hz", "trials"}``."""
    from .rate import lowest_passing_rate, minimum_rate

    f_est, lam = minimum_rate(cfg)
    lo, hi, trials = lowest_passing_rate(
        lambda r: run_sampled(cfg, r, t_final=t_final, knowledge=knowledge).status == "ok", f_est / 2, f_est * 2, tol)
    return {"estimate_hz": f_est, "lambda": lam, "stable_hz": hi, "unstable_hz": lo, "trials": trials}
