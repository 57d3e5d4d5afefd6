"""The generated closed loop, compiled and loaded with ctypes: the fast backend.

The library of one network specification (``CBackend(spec)``); its C runtime is reentrant
(driver.h: a ``heli_work`` per backend, the inputs as ``heli_params``/``heli_control``/``heli_log``
structs), so one process may hold the libraries of several specifications and run them
interleaved.
"""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from ..control.vectors import AUX, CTRL, N_XP, REF
from ..errors import DataError
from ..model.plant import PARAMETERS
from .backend import Log

_D = ctypes.POINTER(ctypes.c_double)


class Params(ctypes.Structure):
    """driver.h's heli_params: the numeric inputs of the generated closed loop."""

    _fields_ = [("pp", _D), ("pc", _D), ("lat1", _D), ("lat2", _D), ("pm", _D)]


class Control(ctypes.Structure):
    """driver.h's heli_control: how heli_advance integrates."""

    _fields_ = [("atol", _D), ("rtol", ctypes.c_double), ("h_max", ctypes.c_double), ("h_restart", ctypes.c_double),
                ("breaks", _D), ("n_breaks", ctypes.c_int), ("bounds", _D), ("max_steps", ctypes.c_longlong)]


class LogBuffer(ctypes.Structure):
    """driver.h's heli_log: the thinned log heli_advance fills."""

    _fields_ = [("dt", ctypes.c_double), ("last", ctypes.c_double), ("cap", ctypes.c_int), ("n", ctypes.c_int),
                ("t", _D), ("xp", _D), ("y", _D)]


def _p(a: np.ndarray):
    return a.ctypes.data_as(_D)


def _signatures(lib) -> None:
    vp, P = ctypes.c_void_p, ctypes.POINTER(Params)
    lib.heli_work_new.restype = vp
    lib.heli_work_free.argtypes = [vp]
    lib.heli_advance.restype = ctypes.c_int
    lib.heli_advance.argtypes = [vp, P, ctypes.POINTER(Control), ctypes.c_double, ctypes.c_double, _D, _D,
                                 ctypes.POINTER(LogBuffer), _D]
    lib.heli_rhs_eval.argtypes = [vp, P, ctypes.c_double, _D, _D, _D]
    lib.heli_aux_series.argtypes = [vp, P, ctypes.c_int, _D, _D, _D, _D]
    lib.heli_step_full.argtypes = [vp, P, ctypes.c_double, ctypes.c_double, _D, _D, ctypes.c_double, _D, _D, _D]
    lib.heli_sizes.argtypes = [ctypes.POINTER(ctypes.c_longlong)]
    lib.heli_spec_tag.restype = ctypes.c_char_p
    # the test hooks (driver.h)
    i, d = ctypes.c_int, ctypes.c_double
    for name, res, args in (("heli_contract_net", d, [vp, i, _D, _D, _D]), ("heli_gauss_net", i, [vp, i, _D, _D, _D]),
                            ("heli_switch_net", d, [vp, i, _D, _D, _D]), ("heli_factors_net", i, [vp, i, _D, _D, _D]),
                            ("heli_driver_counts", None, [vp, ctypes.POINTER(ctypes.c_longlong)]),
                            ("heli_eps_max", d, [vp, _D, _D, _D, i, i]),
                            ("heli_stage_refs_net", i, [vp, P, d, d, _D]),
                            ("heli_attempt_gram_check", d, [vp, P, d, d, _D, _D, d]),
                            ("heli_bgram_net", None, [i, _D, _D]),
                            ("heli_error_scan_net", d, [vp, i, _D, _D, _D, _D])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args


class CBackend:
    """The generated closed loop of a network specification, compiled and loaded with ctypes."""

    name = "c"

    def __init__(self, spec=None, path: Path | None = None):
        """Build (or take from the cache) the library of ``spec`` (a ``NetworkSpec``; default: the
        default configuration's), or load ``path``, a library built from its sources otherwise
        (e.g. by ``make -C generated libheli.so``). DataError if the library's sizes are not the
        specification's."""
        from ..codegen import build_library

        if spec is None:
            from ..config import load_config

            spec = load_config("default").networks
        self.spec = spec
        t0 = time.perf_counter()
        self.path, self.info = (Path(path), {"path": str(path)}) if path is not None else build_library(spec)
        self.lib = ctypes.CDLL(str(self.path))
        _signatures(self.lib)
        sizes = (ctypes.c_longlong * 10)()
        self.lib.heli_sizes(sizes)
        want = (spec.n_state, N_XP, *spec.nodes, *spec.dims, len(PARAMETERS), len(CTRL), len(AUX), len(REF))
        tag = self.lib.heli_spec_tag().decode()
        if tuple(sizes) != want or tag != spec.tag():
            raise DataError(f"library {self.path} was generated for other networks or another model (sizes "
                            f"{tuple(sizes)}, network tag {tag}; expected {want}, tag {spec.tag()}); regenerate it")
        self._work = self.lib.heli_work_new()
        if not self._work:
            raise MemoryError("heli_work_new: out of memory")
        self.info["load_s"] = time.perf_counter() - t0

    def __del__(self):
        work, lib = getattr(self, "_work", None), getattr(self, "lib", None)
        if work and lib is not None:
            lib.heli_work_free(work)
            self._work = None

    def hook(self, name: str, *args):
        """Call the driver's test hook ``name`` (driver.h) with this backend's workspace first
        where it takes one; numpy arrays are passed as pointers, a dict ``inp`` as heli_params."""
        keep, conv = [], []
        for a in args:
            if isinstance(a, dict):
                par, arrs = self._params(a)
                keep += [par, arrs]
                conv.append(ctypes.byref(par))
            elif isinstance(a, np.ndarray) and a.dtype == np.int64:
                keep.append(a)
                conv.append(a.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)))
            elif isinstance(a, np.ndarray):
                arr = np.ascontiguousarray(a, dtype=float)
                keep.append(arr)
                conv.append(_p(arr))
            else:
                conv.append(a)
        fn = getattr(self.lib, name)
        takes_work = fn.argtypes and fn.argtypes[0] is ctypes.c_void_p
        return fn(*([self._work] if takes_work else []), *conv)

    def _params(self, inp) -> tuple[Params, list]:
        """heli_params of ``inp`` and the arrays it points into (kept alive by the caller)."""
        # lattices are column-major in CasADi
        arrs = [np.ascontiguousarray(inp[k].T.ravel() if inp[k].ndim == 2 else inp[k], dtype=float)
                for k in ("pp", "pc", "lat1", "lat2", "pm")]
        return Params(*map(_p, arrs)), arrs

    def rhs(self, t: float, x: np.ndarray, inp: dict) -> tuple[np.ndarray, np.ndarray]:
        """Full right-hand side xdot and network outputs y at (t, x)."""
        x = np.ascontiguousarray(x, dtype=float)
        xdot, y = np.zeros(self.spec.n_state), np.zeros(2)
        par, _keep = self._params(inp)
        if self.lib.heli_rhs_eval(self._work, ctypes.byref(par), t, _p(x), _p(xdot), _p(y)):
            raise RuntimeError("heli_rhs_eval failed")
        return xdot, y

    def aux(self, t: np.ndarray, xp: np.ndarray, y: np.ndarray, inp: dict) -> np.ndarray:
        """The logged signals (controller.AUX) of logged samples, in C (as :func:`aux_signals`)."""
        t, xp, y = (np.ascontiguousarray(a, dtype=float) for a in (t, xp, y))
        out = np.zeros((t.size, len(AUX)))
        par, _keep = self._params(inp)
        if t.size and self.lib.heli_aux_series(self._work, ctypes.byref(par), t.size, _p(t), _p(xp), _p(y), _p(out)):
            raise RuntimeError("heli_aux_series failed")
        return out

    def step(self, t: float, h: float, x: np.ndarray, inp: dict, atol: np.ndarray, rtol: float):
        """One ROS34PW2 step (for tests): returns (x_new, scaled error, y at t)."""
        x = np.ascontiguousarray(x, dtype=float)
        n = self.spec.n_state
        xn, err, y = np.zeros(n), np.zeros(1), np.zeros(2)
        par, _keep = self._params(inp)
        atol = np.ascontiguousarray(atol, dtype=float)
        self.lib.heli_step_full(self._work, ctypes.byref(par), t, h, _p(x), _p(atol), rtol, _p(xn), _p(err), _p(y))
        return xn, float(err[0]), y

    def advance(self, t0, t1, x, h, inp, atol, rtol, h_max, h_restart, breaks, bounds, max_steps,
                log_dt, log: Log, stats: np.ndarray):
        """Integrate x in place from t0 to t1; returns (status code, next step size). ``stats``:
        six doubles, driver.h's heli_stats."""
        par, _keep = self._params(inp)
        cap = int(min((t1 - t0) / log_dt + 4, 400_000))  # thinned log; the C side stops logging when full
        lt, lx, ly = np.zeros(cap), np.zeros((cap, N_XP)), np.zeros((cap, 2))
        hh = np.array([h])
        br = np.ascontiguousarray(breaks, dtype=float) if len(breaks) else np.zeros(1)
        bd = np.ascontiguousarray(bounds, dtype=float)
        atol = np.ascontiguousarray(atol, dtype=float)
        ctl = Control(_p(atol), rtol, h_max, h_restart, _p(br), len(breaks), _p(bd), int(max_steps))
        buf = LogBuffer(log_dt, log.last, cap, 0, _p(lt), _p(lx), _p(ly))
        assert stats.dtype == np.float64 and stats.size == 6 and stats.flags.c_contiguous
        status = self.lib.heli_advance(self._work, ctypes.byref(par), ctypes.byref(ctl), t0, t1, _p(x), _p(hh),
                                       ctypes.byref(buf), _p(stats))
        if status < 0:
            raise MemoryError("heli_advance: out of memory")
        n = buf.n
        log.t.append(lt[:n].copy())
        log.xp.append(lx[:n].copy())
        log.y.append(ly[:n].copy())
        log.last = float(buf.last)
        return status, float(hh[0])
