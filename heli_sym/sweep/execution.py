"""Execution of a sweep: the runs without a result are submitted to the cluster, each result is
written the moment it arrives, and the index is rebuilt from the run files. Ctrl-C and SIGTERM
keep what finished; a lost cluster is a :class:`SweepError`. The report is written by the
caller (``heli_sym.reports.sweep.write_report``) from the :class:`Outcome`.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import HeliSymError
from .cluster import check_scheduler_address, connect, default_workers, n_workers
from .planning import PlannedRun, plan
from .spec import Sweep
from .store import converged, read_runs, record_doc, write_index, write_plan, write_run
from .task import one_line, run_task

INDEX_EVERY_S = 5.0                 # the index is also refreshed at most this often during a sweep


class SweepError(HeliSymError):
    """The cluster went away in the middle of a sweep (exit status 1); rerun to resume."""

    exit_status = 1


@dataclass
class Outcome:
    """What a sweep did (times in s)."""

    out: Path
    planned: int
    skipped: int
    ran: int
    counts: dict
    converged: int
    wall_s: float
    workers: int
    index: Path
    report: Path | None
    docs: dict = field(default_factory=dict)
    phases: dict = field(default_factory=dict)   # plan_s, start_s (cluster), runs_s, finish_s (s)
    runs: list = field(default_factory=list)     # the planned runs, in plan order
    started: float = field(default=0.0, repr=False)   # time.perf_counter() when execute began

    def finish(self, report: Path | None = None) -> "Outcome":
        """Record the end of the sweep: the report, if one was written, then ``wall_s`` since
        execute began and ``phases['finish_s']`` (cluster shut-down, index and report)."""
        if report is not None:
            self.report = report
        self.wall_s = time.perf_counter() - self.started
        self.phases["finish_s"] = self.wall_s - sum(v for k, v in self.phases.items() if k != "finish_s")
        return self

    @property
    def summary(self) -> str:
        """The closing line of ``heli-sym sweep``."""
        c = self.counts
        return (f"{len(self.docs)} of {self.planned} runs: {c['ok']} ok ({self.converged} converged), "
                f"{c['diverged']} diverged, {c['failed']} failed; ran {self.ran} in {self.wall_s:.1f} s -> "
                f"{self.index}" + (f", {self.report}" if self.report else ""))


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends a sweep like Ctrl-C: the cluster is shut down, finished runs are kept."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class _Progress:
    """tqdm over the runs on a terminal; nothing otherwise."""

    def __init__(self, total: int, desc: str, enabled: bool):
        self.bar = None
        self.counts = {"ok": 0, "diverged": 0, "failed": 0}
        if enabled and total and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", desc=desc, file=sys.stderr, dynamic_ncols=True)

    def update(self, status: str):
        self.counts[status] = self.counts.get(status, 0) + 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(self.counts)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _done_runs(out: Path, runs: list[PlannedRun], retry_failed: bool) -> dict[str, dict]:
    """The runs that need not run again: a readable file (and not failed, with ``retry_failed``)."""
    return {k: d for k, d in read_runs(out, runs).items() if not (retry_failed and d.get("status") == "failed")}


def execute(sweep: Sweep, out: Path, scheduler: str | None = None, workers: int | None = None,
            quiet: bool = False, retry_failed: bool = False, limit: int | None = None,
            task_fn: Callable[[dict], dict] = run_task, log=print) -> Outcome:
    """Run every planned run of ``sweep`` that has no result in ``out`` yet and write the index.

    ``workers`` LocalCluster processes (default one per core) unless ``scheduler`` is given;
    ``limit`` keeps only the first runs of the plan (benchmarks). Unless ``quiet``, ``log``
    gets the opening line; the caller writes the report (``heli_sym.reports.sweep``), then
    ``Outcome.finish(report)`` and prints ``Outcome.summary``.
    """
    t_start = time.perf_counter()
    if scheduler:
        check_scheduler_address(scheduler)
    out = Path(out)
    runs = plan(sweep)
    if limit is not None:
        runs = runs[:limit]
    write_plan(out, sweep, runs)
    docs = _done_runs(out, runs, retry_failed)
    todo = [r for r in runs if r.key not in docs]
    workers = workers or default_workers()
    say = (lambda *a: None) if quiet else log
    n_w = 0
    phases = {"plan_s": time.perf_counter() - t_start, "start_s": 0.0, "runs_s": 0.0}
    if todo:
        where = f"scheduler {scheduler}" if scheduler else f"{workers} local worker{'s' * (workers != 1)}"
        say(f"sweep '{sweep.name}': {len(runs)} runs, {len(runs) - len(todo)} done, {len(todo)} to run on {where}")
        n_w = _run_on_cluster(sweep, out, runs, todo, docs, scheduler, workers, quiet, task_fn, phases)
    else:
        say(f"sweep '{sweep.name}': all {len(runs)} runs already done (nothing to run)")
    docs = read_runs(out, runs)   # the run files are the record of truth
    index = write_index(out, runs, docs, sweep)
    counts = {"ok": 0, "diverged": 0, "failed": 0}
    for d in docs.values():
        counts[d["status"]] = counts.get(d["status"], 0) + 1
    n_conv = sum(converged(d, sweep.converged) for d in docs.values())
    res = Outcome(out=out, planned=len(runs), skipped=len(runs) - len(todo), ran=len(todo), counts=counts,
                  converged=n_conv, wall_s=0.0, workers=n_w, index=index, report=None, docs=docs, phases=phases,
                  runs=runs, started=t_start)
    return res.finish()


def _run_on_cluster(sweep: Sweep, out: Path, runs: list[PlannedRun], todo: list[PlannedRun], docs: dict,
                    scheduler: str | None, workers: int, quiet: bool, task_fn, phases: dict) -> int:
    """Run ``todo`` on the cluster, adding each result to ``docs``; the number of workers seen.
    On Ctrl-C or SIGTERM the index is written and KeyboardInterrupt raised again."""
    if not scheduler:
        from ..codegen import build_library

        for spec in {r.cfg.networks for r in todo}:
            build_library(spec)   # once, before the workers start; they find it in the shared cache
    progress = _Progress(len(todo), f"sweep {sweep.name}", not quiet)
    n_w = 0
    try:
        t0 = time.perf_counter()
        with _sigterm_as_interrupt(), connect(scheduler, workers) as client:
            n_w = n_workers(client)
            t1 = time.perf_counter()
            phases["start_s"] = t1 - t0
            _submit_and_collect(client, sweep, out, runs, todo, docs, progress, task_fn)
            phases["runs_s"] = time.perf_counter() - t1
    except KeyboardInterrupt:
        progress.close()
        done = sum(1 for r in runs if r.key in docs)
        write_index(out, runs, docs, sweep)
        print(f"heli-sym: sweep interrupted with {done} of {len(runs)} runs done; "
              f"the same command resumes it", file=sys.stderr)
        raise
    finally:
        progress.close()
    return n_w


def expected_cost(cfg) -> float:
    """Rough relative cost of a run: its length, times ~10 for the adaptive controller, whose
    21,870 weights evolve (learned and model-based keep them constant)."""
    return float(cfg.simulation.t_final) * (1.0 if cfg.controller.kind == "adaptive" else 0.1)


def _failed_record(run: PlannedRun, reason: str) -> dict:
    return {"key": run.key, "status": "failed", "reason": reason, "summary": None, "steady": None,
            "run_wall_s": None, "task_wall_s": None, "worker": None}


def _submit(client, sweep: Sweep, todo: list[PlannedRun], task_fn) -> tuple[list, dict[str, PlannedRun]]:
    """Map ``task_fn`` over ``todo`` on the cluster: the futures, and the run of each future's key."""
    token = uuid.uuid4().hex[:8]
    # Longest expected runs first, so that the last runs in flight are short ones and no worker
    # idles long at the end (the weight updates of the adaptive controller are most of a run's cost).
    todo = sorted(todo, key=lambda r: -expected_cost(r.cfg))
    shipped: dict[int, Any] = {}   # each distinct knowledge object goes to the cluster once
    for r in todo:
        if r.knowledge_data is not None and id(r.knowledge_data) not in shipped:
            shipped[id(r.knowledge_data)] = client.scatter([r.knowledge_data])[0]
    tasks = [{"key": r.key, "cfg": r.cfg, "steady_from": sweep.steady_from,
              "knowledge": shipped.get(id(r.knowledge_data)) if r.knowledge_data is not None else None}
             for r in todo]
    futures = client.map(task_fn, tasks, key=[f"heli-run-{r.key[:20]}-{token}" for r in todo], retries=2, pure=False)
    return futures, {f.key: r for f, r in zip(futures, todo)}


def _collect(fut, run: PlannedRun) -> dict | None:
    """The record of a finished future; None if the cluster lost it (cancelled, comm closed)."""
    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - older layouts
        from distributed.scheduler import KilledWorker

    try:
        return fut.result()
    except KilledWorker as exc:
        return _failed_record(run, f"its worker died on every attempt ({one_line(exc)})")
    except HeliSymError:
        raise   # the worker cannot run anything (no C compiler, corrupt library): not a result
    except Exception as exc:
        if fut.status == "cancelled" or type(exc).__name__ in ("CancelledError", "CommClosedError",
                                                               "FutureCancelledError"):
            return None
        return _failed_record(run, one_line(exc))


def _submit_and_collect(client, sweep, out, runs, todo, docs, progress, task_fn) -> None:
    from distributed import as_completed

    futures, fut_run = _submit(client, sweep, todo, task_fn)
    last_index = time.monotonic()
    lost = []
    for fut in as_completed(futures, loop=client.loop):
        run = fut_run[fut.key]
        rec = _collect(fut, run)
        if rec is None:
            lost.append(run)
            continue
        fut.release()
        doc = record_doc(run, sweep, rec)
        write_run(out, doc)
        docs[run.key] = doc
        progress.update(doc["status"])
        if time.monotonic() - last_index > INDEX_EVERY_S:
            write_index(out, runs, docs, sweep)
            last_index = time.monotonic()
    if lost:
        raise SweepError(f"lost the cluster: {len(lost)} runs did not finish; the same command resumes the sweep")
