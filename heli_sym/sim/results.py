"""A closed-loop run's result: its arrays, its summary, and the results files.

``DIR/results.h5`` (HDF5) and ``DIR/summary.json`` are written as a pair, each atomically;
the format is in docs/results.md.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..version import __version__
from ..control.vectors import AUX, N_XP
from ..errors import DataError
from ..io import atomic_path, atomic_write_text
from .metrics import error_metrics, finite_or_none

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


def git_commit() -> str:
    """The git commit of the package's checkout, or 'unknown' (an installed copy)."""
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

    def sig(self, name: str) -> np.ndarray:
        """One logged signal by its ``AUX`` name (e.g. ``"e1"``, m)."""
        return self.aux[:, AUX.index(name)]

    @property
    def config(self):
        """The run's :class:`heli_sym.Config`."""
        return self.cfg

    @cached_property
    def signals(self) -> dict[str, np.ndarray]:
        """The arrays of ``results.h5`` by dataset name (``t``, ``q``, ``e``, ``tau``, ``weights/W1``, ...)."""
        out = {"t": self.t}
        for name, (cols, _unit) in _XP_COLUMNS.items():
            out[name] = self.xp[:, cols]
        for name, (cols, _unit) in _AUX_COLUMNS.items():
            out[name] = self.sig(cols[0]) if len(cols) == 1 else np.column_stack([self.sig(c) for c in cols])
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
        """Read a run back from ``DIR/results.h5`` (or the file itself); DataError (exit 6) if
        it is missing, corrupt, or not a heli-sym results file."""
        return _load(Path(out))


def _summary(res: Result) -> dict:
    e1, e2 = res.sig("e1"), res.sig("e2")
    return {
        "status": res.status, "reason": res.reason, "backend": res.backend, "t_final": res.t_final,
        "t_reached": res.t_reached, "steps": res.steps, "rejected_steps": res.rejected, "wall_s": res.wall_s,
        "compile_s": res.compile_s,
        "metrics": {"e1": error_metrics(res.t, e1) | {"rms_all": error_metrics(res.t, e1, 0.0)["rms"]},
                    "e2": error_metrics(res.t, e2) | {"rms_all": error_metrics(res.t, e2, 0.0)["rms"]}},
        "final": {"dq3": float(res.xp[-1, 5]) if res.xp.size else float("nan"),
                  "q": [float(v) for v in res.xp[-1, :3]] if res.xp.size else []},
        "controller": res.cfg.controller.kind, "config_hash": res.cfg.hash,
        "version": __version__, "samples": int(res.t.size),
    }


def write_results(res: Result, out: Path) -> dict:
    """Write DIR/results.h5 and DIR/summary.json atomically, as a pair (a lock in DIR); return
    the summary."""
    import h5py

    out.mkdir(parents=True, exist_ok=True)
    doc = res.summary

    def write(tmp: Path):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = "heli-sym results"
            f.attrs["format_version"] = 1
            f.attrs["heli_sym_version"] = __version__
            f.attrs["git_commit"] = git_commit()
            f.attrs["config"] = json.dumps(res.cfg.to_dict(), sort_keys=True)
            f.attrs["config_hash"] = res.cfg.hash
            f.attrs["status"] = res.status
            f.attrs["backend"] = res.backend
            units = {"t": "s", "weights/t": "s", "weights/W1": "1", "weights/W2": "1"}
            units |= {k: u for k, (_c, u) in (_XP_COLUMNS | _AUX_COLUMNS).items()}
            for name, unit in units.items():
                arr = np.asarray(res.signals[name])
                d = f.create_dataset(name, data=arr, compression="gzip" if arr.size > 10000 else None)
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


def _load(path: Path) -> Result:
    import h5py

    from ..config import Config

    if path.is_dir():
        path = path / "results.h5"
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != "heli-sym results":
                raise DataError(f"results file '{path}': not a heli-sym results file")
            data = {k: f[k][()] for k in ("t", "q", "dq", "filter_state", "weights/t", "weights/W1", "weights/W2",
                                          "final_state", *_AUX_COLUMNS) if k in f}
            cfg = Config.from_dict(json.loads(f.attrs["config"]))
            doc = json.loads(f.attrs["summary"])
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"results file '{path}': cannot be read ({exc.__class__.__name__})") from None
    n = data["t"].size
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
                  W1=data["weights/W1"], W2=data["weights/W2"], x_final=data["final_state"], reason=doc["reason"])
