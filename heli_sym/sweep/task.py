"""The task a dask worker runs: one closed loop through :func:`heli_sym.sim.run.run` on the
worker process's C backend (loaded once, reused for all its runs), returned as a record."""

from __future__ import annotations

import os
import socket
import time
import traceback
from typing import Any

from ..errors import HeliSymError

_BACKEND: dict = {}   # NetworkSpec -> CBackend: one per specification per worker process, reused for its runs


def one_line(exc: BaseException) -> str:
    """An exception as one line of at most 500 characters: ``Type: message``."""
    text = f"{type(exc).__name__}: {exc}".strip()
    return (text.splitlines() or [type(exc).__name__])[0][:500]


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _worker_backend(spec):
    """This worker's C backend of the networks' specification ``spec`` (built or loaded once)."""
    if spec not in _BACKEND:
        from ..errors import BuildError
        from ..sim.c_backend import CBackend

        try:
            _BACKEND[spec] = CBackend(spec)
        except HeliSymError:
            raise
        except Exception as exc:
            raise BuildError(f"worker {worker_name()} cannot load the C library ({one_line(exc)})") from None
    return _BACKEND[spec]


def _steady(res, cfg, steady_from: float) -> dict:
    """Error metrics of e1, e2 from ``steady_from`` (s), or from half the run if it is shorter."""
    from ..sim.metrics import error_metrics

    tf = float(cfg.simulation.t_final)
    t_from = steady_from if steady_from < tf else 0.5 * tf
    steady = {"from": t_from}
    for e in ("e1", "e2"):
        steady[e] = error_metrics(res.t, res.sig(e), t_from)
    return steady


def run_task(task: dict) -> dict:
    """Run one closed loop and return its record (never raises for a failing run).

    ``task`` holds ``key``, ``cfg`` (a Config), ``steady_from`` (s) and ``knowledge`` (the
    stored weights for the learned controller, or None). Times in the record are in s.
    """
    from ..sim.metrics import finite_or_none
    from ..sim.run import run
    from ..version import __version__

    t0 = time.perf_counter()
    rec: dict[str, Any] = {"key": task["key"], "status": "failed", "reason": "", "summary": None, "steady": None,
                           "run_wall_s": None, "worker": worker_name(), "heli_sym_version": __version__}
    be = _worker_backend(task["cfg"].networks)   # a missing compiler or a corrupt library is the worker's fault: raise
    cpu0 = time.process_time()
    try:
        res = run(task["cfg"], be, knowledge=task.get("knowledge"))
        doc = res.summary
        steady = _steady(res, task["cfg"], task["steady_from"])
        rec.update(status=res.status, reason=res.reason, summary=doc,
                   steady=finite_or_none(steady), run_wall_s=res.wall_s, library=res.build.get("key"))
    except Exception as exc:  # a run that raises is a recorded result, not a crash of the sweep
        rec.update(status="failed", reason=one_line(exc), traceback=traceback.format_exc(limit=8))
    rec["task_wall_s"] = time.perf_counter() - t0
    rec["task_cpu_s"] = time.process_time() - cpu0   # < task_wall_s when the core was shared
    return rec
