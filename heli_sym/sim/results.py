"""A closed-loop run's result: its arrays, its summary, and the results files.

A run hands its samples chunk by chunk to a sink (:func:`heli_sym.sim.run.run`):
:class:`MemorySink` (the default) gathers them into a :class:`Result`, whose :meth:`Result.save`
writes ``DIR/results.h5`` (HDF5) and ``DIR/summary.json`` as a pair, each atomically;
:class:`FileSink` streams them to the same two files as the run goes, in constant memory
(``results.h5`` flushed and ``summary.json`` replaced atomically at every flush, so a run
killed at any moment leaves both readable up to the last flush). The format is in
docs/results.md; :meth:`Result.load` reads either, complete or partial.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from ..version import __version__
from ..control.networks import NetworkSpec
from ..control.vectors import AUX, N_XP
from ..errors import ConfigError, DataError
from ..io import atomic_path, atomic_write_text
from .metrics import ErrorMetrics, error_metrics, finite_or_none

# summary.json "status": how a run ended ("running" while a streamed run goes on)
STATUSES = ("ok", "diverged", "step_underflow", "step_budget", "running", "interrupted", "failed")

# results.h5 dataset -> (the AUX signals or plant-state columns it holds, units)
_AUX_COLUMNS = {
    "q_d": (("q1d", "q2d"), "m, rad"), "dq_d": (("dq1d", "dq2d"), "m/s, rad/s"),
    "ddq_d": (("ddq1d", "ddq2d"), "m/s^2, rad/s^2"), "e": (("e1", "e2"), "m, rad"),
    "s": (("s1", "s2"), "m/s, rad/s"), "tau": (("tau1", "tau2"), "1 (collective inputs)"),
    "v1": (("v1",), "1"), "v2": (("v2",), "1"), "nn1": (("y1",), "1 (W1^T S1)"), "nn2": (("y2",), "1 (W2^T S2)"),
    "ddq3_hat": (("ddq3_hat",), "rad/s^2 (filtered)"),
}
_XP_COLUMNS = {"q": (slice(0, 3), "m, rad, rad"), "dq": (slice(3, 6), "m/s, rad/s, rad/s"),
               "filter_state": (6, "rad/s")}
_UNITS = {"t": "s"} | {k: u for k, (_c, u) in (_XP_COLUMNS | _AUX_COLUMNS).items()}
_WEIGHT_UNITS = {"weights/t": "s", "weights/W1": "1", "weights/W2": "1"}
_FINAL_UNITS = "m, rad, rad, m/s, rad/s, rad/s, rad/s, 1 (weights)"


def _final_layout(spec: NetworkSpec) -> str:
    """The ``layout`` attribute of ``final_state``: ``"q1, ..., filter state, W1 (2187), W2 (19683)"``."""
    return f"q1, q2, q3, q1', q2', q3', filter state, W1 ({spec.nodes[0]}), W2 ({spec.nodes[1]})"


def _row_arrays(t: np.ndarray, xp: np.ndarray, aux: np.ndarray) -> dict[str, np.ndarray]:
    """The per-sample datasets of results.h5 (``t``, ``q``, ``e``, ...) of samples ``t``, ``xp``, ``aux``."""
    out = {"t": t}
    for name, (cols, _unit) in _XP_COLUMNS.items():
        out[name] = xp[:, cols]
    for name, (cols, _unit) in _AUX_COLUMNS.items():
        idx = [AUX.index(c) for c in cols]
        out[name] = aux[:, idx[0]] if len(idx) == 1 else aux[:, idx]
    return out


@lru_cache(maxsize=1)
def git_commit() -> str:
    """The git commit of the package's checkout, or 'unknown' (an installed copy); looked up
    once per process."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@dataclass
class Result:
    """Everything a closed-loop run produced, in SI units (docs/results.md).

    ``t`` (s) and ``xp`` (n x 7: q, q', filter state) are the logged samples, ``aux`` their
    signals in the order ``control.vectors.AUX``, ``w_t`` (s), ``W1``, ``W2`` the weight history,
    ``x_final`` the full final state. ``signals`` names the arrays as ``results.h5`` does,
    ``summary`` is the document of ``summary.json``.

    Examples
    --------
    >>> import heli_sym
    >>> res = heli_sym.simulate(heli_sym.load_config(), t_final=0.05, backend="numpy")
    >>> res.status, sorted(res.signals)[:3]
    ('ok', ['ddq3_hat', 'ddq_d', 'dq'])
    >>> res.signals["e"].shape[1]
    2
    """

    cfg: object  # heli_sym.config.Config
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
    knowledge: dict | None = None  # a learned run's knowledge file: path, sha256, learned_config_hash

    def sig(self, name: str) -> np.ndarray:
        """One logged signal by its ``AUX`` name (e.g. ``"e1"``, m)."""
        return self.aux[:, AUX.index(name)]

    @property
    def config(self):
        """The run's :class:`heli_sym.Config`."""
        return self.cfg

    @property
    def networks(self):
        """The run's networks' specification (``cfg.networks``): what sizes ``W1``, ``W2`` and
        ``x_final``; stored in ``results.h5`` as its ``network_spec`` attribute."""
        return self.cfg.networks

    @cached_property
    def signals(self) -> dict[str, np.ndarray]:
        """The arrays of ``results.h5`` by dataset name (``t``, ``q``, ``e``, ``tau``, ``weights/W1``, ...)."""
        out = _row_arrays(self.t, self.xp, self.aux)
        out |= {"weights/t": self.w_t, "weights/W1": self.W1, "weights/W2": self.W2, "final_state": self.x_final}
        return out

    @cached_property
    def summary(self) -> dict:
        """The ``summary.json`` document (NaN and inf as null)."""
        return finite_or_none(_summary(self))

    def save(self, out: Path | str) -> dict:
        """Write ``DIR/results.h5`` and ``DIR/summary.json`` atomically, as a pair; return the summary."""
        return write_results(self, Path(out))

    @classmethod
    def load(cls, out: Path | str) -> "Result":
        """Read a run back from ``DIR/results.h5`` (or the file itself), written whole or streamed
        (a streamed run still going, killed or interrupted reads up to its last flush: ``status``
        ``"running"`` or ``"interrupted"``, ``t_reached`` that of the flush); DataError (exit 6)
        if it is missing, corrupt, or not a heli-sym results file."""
        return _load(Path(out))


def _summary_doc(*, cfg, backend: str, status: str, reason: str, t_final: float, t_reached: float, steps: int,
                 rejected: int, wall_s: float, compile_s: float, metrics: dict, last_xp, samples: int,
                 knowledge: dict | None) -> dict:
    """The summary.json document (before NaN/inf become null); ``last_xp`` the last sample's plant state."""
    return {
        "status": status, "reason": reason, "backend": backend, "t_final": t_final,
        "t_reached": t_reached, "steps": steps, "rejected_steps": rejected, "wall_s": wall_s,
        "compile_s": compile_s, "metrics": metrics,
        "final": {"dq3": float(last_xp[5]) if last_xp is not None else float("nan"),
                  "q": [float(v) for v in last_xp[:3]] if last_xp is not None else []},
        "controller": cfg.controller.kind, "config_hash": cfg.hash,
        "version": __version__, "samples": samples, "knowledge": knowledge,
    }


def _summary(res: Result) -> dict:
    e1, e2 = res.sig("e1"), res.sig("e2")
    metrics = {"e1": error_metrics(res.t, e1) | {"rms_all": error_metrics(res.t, e1, 0.0)["rms"]},
               "e2": error_metrics(res.t, e2) | {"rms_all": error_metrics(res.t, e2, 0.0)["rms"]}}
    return _summary_doc(cfg=res.cfg, backend=res.backend, status=res.status, reason=res.reason,
                        t_final=res.t_final, t_reached=res.t_reached, steps=res.steps, rejected=res.rejected,
                        wall_s=res.wall_s, compile_s=res.compile_s, metrics=metrics,
                        last_xp=res.xp[-1] if res.xp.size else None, samples=int(res.t.size),
                        knowledge=res.knowledge)


def _file_attrs(f, cfg, backend: str, knowledge: dict | None) -> None:
    f.attrs["format"] = "heli-sym results"
    f.attrs["format_version"] = 1
    f.attrs["heli_sym_version"] = __version__
    f.attrs["git_commit"] = git_commit()
    f.attrs["config"] = json.dumps(cfg.to_dict(), sort_keys=True)
    f.attrs["config_hash"] = cfg.hash
    spec = cfg.networks
    f.attrs["network_spec"] = json.dumps(spec.to_dict(), sort_keys=True)
    f.attrs["nodes1"], f.attrs["nodes2"] = spec.nodes
    f.attrs["backend"] = backend
    for k, v in (knowledge or {}).items():
        f.attrs[f"knowledge_{k}"] = "" if v is None else str(v)


def write_results(res: Result, out: Path) -> dict:
    """Write DIR/results.h5 and DIR/summary.json atomically, as a pair (a lock in DIR); return
    the summary."""
    import h5py

    out.mkdir(parents=True, exist_ok=True)
    doc = res.summary

    def write(tmp: Path):
        with h5py.File(tmp, "w") as f:
            _file_attrs(f, res.cfg, res.backend, res.knowledge)
            f.attrs["status"] = res.status
            for name, unit in (_UNITS | _WEIGHT_UNITS).items():
                arr = np.asarray(res.signals[name])
                d = f.create_dataset(name, data=arr, compression="gzip" if arr.size > 10000 else None)
                d.attrs["units"] = unit
            fs = f.create_dataset("final_state", data=res.x_final)
            fs.attrs["units"] = _FINAL_UNITS
            fs.attrs["layout"] = _final_layout(res.cfg.networks)
            f.attrs["summary"] = json.dumps(doc)

    from filelock import FileLock

    # each file lands atomically; the lock keeps the pair from one run when two share DIR
    with FileLock(str(out / ".heli-sym-results.lock"), timeout=600):
        atomic_path(out / "results.h5", write)
        atomic_write_text(out / "summary.json", json.dumps(doc, indent=2) + "\n")
    return doc


# --- sinks: where a run's chunks go --------------------------------------------------------------
@dataclass
class RunInfo:
    """What a sink is told when a run starts (times in s)."""

    cfg: object
    backend: str
    t_final: float
    build: dict
    compile_s: float
    knowledge: dict | None = None


@dataclass
class RunEnd:
    """How a run ended: status (one of STATUSES), the integration's counters and wall time (s),
    and the full state ``x_final`` at ``t_reached``."""

    status: str
    reason: str
    t_reached: float
    steps: int
    rejected: int
    wall_s: float
    x_final: np.ndarray


class MemorySink:
    """Gathers a run's chunks in memory and returns a :class:`Result` (short runs: the API, the
    paper reproduction, the studies and sweeps)."""

    def open(self, info: RunInfo) -> None:
        self.info = info
        self.rows: list = []
        self.w: list = []

    def chunk(self, t, xp, y, aux, weights=None) -> None:
        """Logged samples ``t`` (n), ``xp`` (n x 7), ``y`` (n x 2), ``aux`` (n x AUX), and
        optionally one weight-history sample ``(t, W1, W2)`` (copies: kept as given)."""
        self.rows.append((t, xp, y, aux))
        if weights is not None:
            self.w.append(weights)

    def progress(self, t_reached: float, steps: int, rejected: int, x: np.ndarray, wall_s: float) -> None:
        pass

    def abort(self, exc: BaseException) -> None:
        pass

    def close(self, end: RunEnd) -> Result:
        i = self.info
        cat = (lambda k, shape: np.concatenate([r[k] for r in self.rows]) if self.rows else np.zeros(shape))  # noqa: E731
        return Result(cfg=i.cfg, backend=i.backend, status=end.status, t_final=i.t_final, t_reached=end.t_reached,
                      steps=end.steps, rejected=end.rejected, wall_s=end.wall_s, compile_s=i.compile_s,
                      t=cat(0, (0,)), xp=cat(1, (0, N_XP)), y=cat(2, (0, 2)), aux=cat(3, (0, len(AUX))),
                      w_t=np.array([w[0] for w in self.w]), W1=np.array([w[1] for w in self.w]),
                      W2=np.array([w[2] for w in self.w]), x_final=end.x_final.copy(), reason=end.reason,
                      build=dict(i.build), knowledge=i.knowledge)


@dataclass
class StreamedRun:
    """What a :class:`FileSink` run returns: its directory and final summary (``summary.json``);
    :meth:`load` reads the whole run back as a :class:`Result`."""

    out: Path
    summary: dict

    status = property(lambda self: self.summary["status"])
    reason = property(lambda self: self.summary["reason"])
    t_reached = property(lambda self: self.summary["t_reached"])
    steps = property(lambda self: self.summary["steps"])

    def load(self) -> Result:
        """The run's arrays, read from ``results.h5``."""
        return Result.load(self.out)


class FileSink:
    """Streams a run to ``DIR/results.h5`` and ``DIR/summary.json`` as it goes, in memory
    independent of the run's length.

    The samples are buffered and written every ``flush_s`` s of wall time (or when
    ``max_buffer_mb`` is buffered) to chunked, extendable datasets; then the file is flushed and
    ``summary.json`` replaced atomically with ``"status": "running"``, the time reached and the
    metrics so far (accumulated, :class:`~heli_sym.sim.metrics.ErrorMetrics`). The HDF5 metadata
    cache keeps its changes until the flush, so the file on disk is always that of the last
    flush (a reader, or a run killed at any moment, finds it whole up to there). At the end the
    last samples, the final state and the final status. The lock file of :func:`write_results`
    is held for the whole run: a second run into the same DIR is refused.
    """

    ROWS_PER_CHUNK = 8192       # HDF5 chunk of the per-sample datasets (82 s at log_dt = 0.01 s)
    WEIGHT_ROWS_PER_CHUNK = 8   # HDF5 chunk of weights/W1, weights/W2 (1.3 MB of W2)
    REOPEN_EVERY = 500          # flushes; reopening empties the metadata cache (bounded memory)

    def __init__(self, out: Path | str, flush_s: float = 1.0, max_buffer_mb: float = 32.0):
        self.out = Path(out)
        self.flush_s = float(flush_s)
        self.max_buffer = max_buffer_mb * 1e6

    # -- the file --------------------------------------------------------------------------
    def _open_file(self, path: Path, mode: str):
        import h5py

        f = h5py.File(path, mode, rdcc_nbytes=16 * 2**20)
        c = f.id.get_mdc_config()   # dirty metadata stays in memory until the flush
        c.evictions_enabled, c.incr_mode, c.decr_mode, c.flash_incr_mode = False, 0, 0, 0
        f.id.set_mdc_config(c)
        return f

    def open(self, info: RunInfo) -> None:
        from filelock import FileLock, Timeout

        self.info = info
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = FileLock(str(self.out / ".heli-sym-results.lock"))
        try:
            self.lock.acquire(timeout=0)
        except Timeout:
            raise ConfigError(f"--out {self.out}: another heli-sym run is writing its results there") from None
        self.path = self.out / "results.h5"
        self.t0 = time.perf_counter()
        self.io_s = 0.0
        self.buf: list = []
        self.wbuf: list = []
        self.buf_bytes = 0
        self.flushes = 0
        self.last_flush = time.perf_counter()
        self.rows = 0
        self.last_xp = None
        self.acc = {e: (ErrorMetrics(), ErrorMetrics(0.0)) for e in ("e1", "e2")}
        self.state = dict(t_reached=0.0, steps=0, rejected=0, wall_s=0.0)
        spec = info.cfg.networks
        self.x_last = np.full(spec.n_state, np.nan)
        tmp = self.out / f".results.h5.{os.getpid()}.tmp"
        f = self._open_file(tmp, "w")
        try:
            _file_attrs(f, info.cfg, info.backend, info.knowledge)
            for name, unit in _UNITS.items():
                width = _width(name)
                d = f.create_dataset(name, shape=(0, *width), maxshape=(None, *width), dtype="f8",
                                     chunks=(self.ROWS_PER_CHUNK, *width))
                d.attrs["units"] = unit
            d = f.create_dataset("weights/t", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
            d.attrs["units"] = "s"
            for k, n in zip(("W1", "W2"), spec.nodes):
                d = f.create_dataset(f"weights/{k}", shape=(0, n), maxshape=(None, n), dtype="f8",
                                     chunks=(self.WEIGHT_ROWS_PER_CHUNK, n))
                d.attrs["units"] = "1"
            fs = f.create_dataset("final_state", data=np.full(spec.n_state, np.nan))
            fs.attrs["units"] = _FINAL_UNITS
            fs.attrs["layout"] = _final_layout(spec) + " (while running: the state at t_reached)"
            self._mark(f, "running", "")
            f.flush()
            os.replace(tmp, self.path)   # an earlier run's results.h5 is replaced whole
        except BaseException:
            f.close()
            tmp.unlink(missing_ok=True)
            self.lock.release()
            raise
        self.f = f
        atomic_write_text(self.out / "summary.json", json.dumps(self.doc, indent=2) + "\n")

    def _mark(self, f, status: str, reason: str) -> None:
        s = self.state
        metrics = {e: a.result() | {"rms_all": b.result()["rms"]} for e, (a, b) in self.acc.items()}
        i = self.info
        self.doc = finite_or_none(_summary_doc(
            cfg=i.cfg, backend=i.backend, status=status, reason=reason, t_final=i.t_final,
            t_reached=s["t_reached"], steps=s["steps"], rejected=s["rejected"], wall_s=s["wall_s"],
            compile_s=i.compile_s, metrics=metrics, last_xp=self.last_xp, samples=self.rows,
            knowledge=i.knowledge) | {"io_s": self.io_s, "flushes": self.flushes})
        f.attrs["status"] = status
        f.attrs["summary"] = json.dumps(self.doc)

    # -- the chunks --------------------------------------------------------------------------
    def chunk(self, t, xp, y, aux, weights=None) -> None:
        t0 = time.perf_counter()
        if t.size:
            self.buf.append(_row_arrays(t, xp, aux))
            self.buf_bytes += 8 * t.size * (1 + xp.shape[1] + aux.shape[1])
            self.last_xp = xp[-1].copy()
            for e, (a, b) in self.acc.items():
                a.add(t, aux[:, AUX.index(e)])
                b.add(t, aux[:, AUX.index(e)])
        if weights is not None:
            self.wbuf.append(weights)
            self.buf_bytes += 8 * (1 + weights[1].size + weights[2].size)
        self.io_s += time.perf_counter() - t0

    def progress(self, t_reached: float, steps: int, rejected: int, x: np.ndarray, wall_s: float) -> None:
        self.state = dict(t_reached=float(t_reached), steps=int(steps), rejected=int(rejected), wall_s=wall_s)
        np.copyto(self.x_last, x)   # the state at t_reached, for abort()
        if time.perf_counter() - self.last_flush >= self.flush_s or self.buf_bytes >= self.max_buffer:
            self._flush(x, "running", "")

    def _write_buffers(self) -> None:
        f = self.f
        if self.buf:
            n = sum(b["t"].size for b in self.buf)
            for name in _UNITS:
                d = f[name]
                d.resize(self.rows + n, axis=0)
                d[self.rows:self.rows + n] = np.concatenate([b[name] for b in self.buf])
            self.rows += n
        if self.wbuf:
            m0, m = f["weights/t"].shape[0], len(self.wbuf)
            for k, j in (("t", 0), ("W1", 1), ("W2", 2)):
                d = f[f"weights/{k}"]
                d.resize(m0 + m, axis=0)
                d[m0:m0 + m] = np.array([w[j] for w in self.wbuf])
        self.buf, self.wbuf, self.buf_bytes = [], [], 0

    def _flush(self, x: np.ndarray, status: str, reason: str) -> None:
        t0 = time.perf_counter()
        self._write_buffers()
        self.f["final_state"][...] = x
        self.flushes += 1
        self._mark(self.f, status, reason)
        self.f.flush()
        if status == "running" and self.flushes % self.REOPEN_EVERY == 0:
            self.f.close()
            self.f = self._open_file(self.path, "r+")
        atomic_write_text(self.out / "summary.json", json.dumps(self.doc, indent=2) + "\n")
        self.last_flush = time.perf_counter()
        self.io_s += self.last_flush - t0

    def _finish(self, x, status: str, reason: str) -> StreamedRun:
        try:
            self._flush(x, status, reason)
        finally:
            try:
                self.f.close()
            finally:
                self.lock.release()
        return StreamedRun(self.out, self.doc)

    def abort(self, exc: BaseException) -> None:
        """The run stopped by an exception: what was buffered is written, with status
        ``"interrupted"`` (Ctrl-C) or ``"failed"``."""
        if getattr(self, "f", None) is None or not self.f.id.valid:
            return
        status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        reason = "interrupted" if status == "interrupted" else f"{type(exc).__name__}: {exc}".splitlines()[0]
        self._finish(self.x_last, status, reason)

    def close(self, end: RunEnd) -> StreamedRun:
        self.state = dict(t_reached=end.t_reached, steps=end.steps, rejected=end.rejected, wall_s=end.wall_s)
        return self._finish(end.x_final, end.status, end.reason)


def _width(name: str) -> tuple:
    """The shape of one row of a per-sample dataset: () for one column, (k,) for k."""
    if name == "t":
        return ()
    if name in _XP_COLUMNS:
        cols = _XP_COLUMNS[name][0]
        return (cols.stop - cols.start,) if isinstance(cols, slice) else ()
    n = len(_AUX_COLUMNS[name][0])
    return (n,) if n > 1 else ()


def _stored_spec(attrs) -> NetworkSpec | None:
    """The ``network_spec`` attribute of a results file as a NetworkSpec, or None in a file
    written before the networks were a specification (its configuration then says it)."""
    if "network_spec" not in attrs:
        return None
    spec = NetworkSpec.from_dict(json.loads(attrs["network_spec"]))
    for n, key in enumerate(("nodes1", "nodes2")):
        if key in attrs and int(attrs[key]) != spec.nodes[n]:
            raise ValueError(f"{key} {int(attrs[key])} contradicts network_spec ({spec.nodes[n]})")
    return spec


def _check_spec(path: Path, stored: NetworkSpec | None, cfg, data: dict) -> None:
    """DataError unless the stored specification, the stored configuration's and the weights'
    shapes agree."""
    spec = cfg.networks
    if stored is not None and (field := spec.difference(stored)) is not None:
        raise DataError(f"results file '{path}': its network_spec attribute contradicts its configuration ({field})")
    for n, k in enumerate(("weights/W1", "weights/W2")):
        w = data[k]
        if w.size and (w.ndim != 2 or w.shape[1] != spec.nodes[n]):
            raise DataError(f"results file '{path}': {k} has shape {w.shape}, the networks have "
                            f"{spec.nodes[0]:,} + {spec.nodes[1]:,} weights")
    if data["final_state"].shape != (spec.n_state,):
        raise DataError(f"results file '{path}': final_state has shape {data['final_state'].shape}, "
                        f"the networks' full state {spec.n_state:,}")


def _load(path: Path) -> Result:
    import h5py

    from ..config import Config, upgrade_stored

    if path.is_dir():
        path = path / "results.h5"
    try:
        # locking=False: a streamed run still writing holds the file's lock; what is on disk
        # is its last flush
        with h5py.File(path, "r", locking=False) as f:
            if f.attrs.get("format") != "heli-sym results":
                raise DataError(f"results file '{path}': not a heli-sym results file")
            rows = [k for k in ("t", "q", "dq", "filter_state", *_AUX_COLUMNS) if k in f]
            n = min(f[k].shape[0] for k in rows)          # a streamed file: all the same after a flush
            m = min(f[k].shape[0] for k in ("weights/t", "weights/W1", "weights/W2"))
            data = {k: f[k][:n] for k in rows} | {k: f[k][:m] for k in ("weights/t", "weights/W1", "weights/W2")}
            data["final_state"] = f["final_state"][()]
            cfg = Config.from_dict(upgrade_stored(json.loads(f.attrs["config"])))
            doc = json.loads(f.attrs["summary"])
            stored = _stored_spec(f.attrs)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise DataError(f"results file '{path}': cannot be read ({exc.__class__.__name__})") from None
    _check_spec(path, stored, cfg, data)
    aux = np.full((n, len(AUX)), np.nan)
    for name, (cols, _unit) in _AUX_COLUMNS.items():
        if name in data:  # files written before ddq_d existed lack it: those columns stay NaN
            vals = data[name].reshape(n, -1)
            for j, c in enumerate(cols):
                aux[:, AUX.index(c)] = vals[:, j]
    xp = np.column_stack([data["q"], data["dq"], data["filter_state"]]) if n else np.zeros((0, N_XP))
    num = lambda v: float("nan") if v is None else float(v)  # noqa: E731
    return Result(cfg=cfg, backend=doc["backend"], status=doc["status"], t_final=num(doc["t_final"]),
                  t_reached=num(doc["t_reached"]), steps=int(doc["steps"]), rejected=int(doc["rejected_steps"]),
                  wall_s=num(doc["wall_s"]), compile_s=num(doc["compile_s"]), t=data["t"], xp=xp,
                  y=aux[:, [AUX.index("y1"), AUX.index("y2")]], aux=aux, w_t=data["weights/t"],
                  W1=data["weights/W1"], W2=data["weights/W2"], x_final=data["final_state"], reason=doc["reason"],
                  knowledge=doc.get("knowledge"))
