"""The generated closed loop, compiled and loaded with ctypes: the fast backend."""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from ..control.vectors import AUX, N_STATE, N_XP
from ..errors import DataError
from .backend import Log

_D = ctypes.POINTER(ctypes.c_double)


def _p(a: np.ndarray):
    return a.ctypes.data_as(_D)


class CBackend:
    """The generated closed loop, compiled and loaded with ctypes."""

    name = "c"

    def __init__(self, path: Path | None = None):
        """Build (or take from the cache) the library of the current sources, or load ``path``,
        a library built from them otherwise (e.g. by ``make -C generated libheli.so``)."""
        from ..codegen import build_library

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
