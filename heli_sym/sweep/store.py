"""A sweep's files on disk (docs/sweep.md): one atomically written ``runs/<key>.json`` per
finished run (the record of truth), the plan ``sweep.json``, and ``index.csv`` rebuilt from the
run files; :func:`converged` judges a run against the sweep's thresholds."""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

from ..io import atomic_write_text
from .planning import PlannedRun
from .spec import Sweep

FORMAT = "heli-sym sweep run"
FORMAT_VERSION = 1
INDEX_METRICS = ("e1_rms", "e1_max_abs", "e1_iae", "e2_rms", "e2_max_abs", "e2_iae")


def run_path(out: Path, key: str) -> Path:
    """``out/runs/<key>.json``."""
    return out / "runs" / f"{key}.json"


def record_doc(run: PlannedRun, sweep: Sweep, rec: dict) -> dict:
    """The run file's document: the planned run, the worker's record ``rec`` and the full
    configuration (non-finite numbers as null)."""
    from ..sim.metrics import finite_or_none

    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "key": run.key, "sweep": sweep.name,
           "index": run.index, "inputs": run.inputs, "relative": run.relative, "plant_error": run.plant_error,
           "controller": run.cfg.controller.kind,
           "knowledge": str(run.knowledge) if run.knowledge else None} | rec
    doc["key"] = run.key
    doc["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    doc["config"] = run.cfg.to_dict()
    return finite_or_none(doc)


def read_run(path: Path) -> dict | None:
    """A run file, or None if it is missing or unreadable (then the run is done again)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("key") != path.stem:
        return None
    return doc


def read_runs(out: Path, runs: list[PlannedRun]) -> dict[str, dict]:
    """The readable run files of ``runs`` by key."""
    return {r.key: d for r in runs if (d := read_run(run_path(out, r.key))) is not None}


def write_run(out: Path, doc: dict) -> Path:
    """Write a run file atomically."""
    return atomic_write_text(run_path(out, doc["key"]), json.dumps(doc, indent=1, sort_keys=True) + "\n")


def float_or_nan(v) -> float:
    """``v`` as a float, NaN for None (a null in a run file)."""
    return float("nan") if v is None else float(v)


def converged(doc: dict, thresholds: dict) -> bool:
    """ok, and max |e1| (m), max |e2| (rad) over the steady window within the sweep's thresholds."""
    if doc.get("status") != "ok" or not doc.get("steady"):
        return False
    e1 = float_or_nan(doc["steady"]["e1"]["max_abs_steady"])
    e2 = float_or_nan(doc["steady"]["e2"]["max_abs_steady"])
    return bool(e1 <= thresholds["e1"] and e2 <= thresholds["e2"])


def _swept_labels(runs: list[PlannedRun]) -> list[str]:
    labels: list[str] = []
    for r in runs:
        for k in r.inputs:
            if k not in labels:
                labels.append(k)
    return labels


def _index_row(r: PlannedRun, d: dict, sweep: Sweep, labels: list[str]) -> dict:
    s, st = d.get("summary") or {}, d.get("steady") or {}
    row = {"index": r.index, "key": r.key, "status": d["status"], "converged": converged(d, sweep.converged),
           "reason": d.get("reason", ""), "controller": r.cfg.controller.kind,
           "plant_error": r.plant_error, "model_error": r.cfg.controller.model_error,
           "t_final": r.cfg.simulation.t_final, "t_reached": s.get("t_reached"), "steps": s.get("steps"),
           "steady_from": st.get("from"), "final_dq3": (s.get("final") or {}).get("dq3"),
           "run_wall_s": d.get("run_wall_s"), "task_wall_s": d.get("task_wall_s"), "worker": d.get("worker")}
    for e in ("e1", "e2"):
        m = st.get(e) or {}
        row |= {f"{e}_rms": m.get("rms"), f"{e}_max_abs": m.get("max_abs_steady"), f"{e}_iae": m.get("iae")}
    for k in labels:
        v = r.inputs.get(k)
        row[k] = json.dumps(v) if isinstance(v, (list, dict)) else v
    return row


def index_rows(runs: list[PlannedRun], docs: dict[str, dict], sweep: Sweep) -> tuple[list[str], list[dict]]:
    """Columns and rows of the index table (planned runs that have a result)."""
    labels = _swept_labels(runs)
    cols = ["index", "key", "status", "converged", "reason", "controller", *labels, "plant_error", "model_error",
            "t_final", "t_reached", "steps", "steady_from", *INDEX_METRICS, "final_dq3", "run_wall_s",
            "task_wall_s", "worker"]
    rows = [_index_row(r, docs[r.key], sweep, labels) for r in runs if r.key in docs]
    return cols, rows


def write_index(out: Path, runs: list[PlannedRun], docs: dict[str, dict], sweep: Sweep) -> Path:
    """DIR/index.csv (csv module: no extra dependency), written atomically."""
    cols, rows = index_rows(runs, docs, sweep)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return atomic_write_text(out / "index.csv", buf.getvalue())


def plan_doc(sweep: Sweep, runs: list[PlannedRun]) -> dict:
    """The document of ``sweep.json``: the sweep's settings and every run's key and inputs."""
    return {"format": "heli-sym sweep plan", "format_version": FORMAT_VERSION, "name": sweep.name,
            "sweep_file": str(sweep.path), "mode": sweep.mode, "seed": sweep.seed, "samples": sweep.samples,
            "config": sweep.config, "sets": sweep.sets, "fixed": sweep.fixed, "t_final": sweep.t_final,
            "steady_from": sweep.steady_from, "converged": sweep.converged,
            "knowledge": str(sweep.knowledge) if sweep.knowledge else None,
            "params": [{"field": p.spec, "targets": [t.label for t in p.targets]} for p in sweep.params],
            "runs": [{"index": r.index, "key": r.key, "inputs": r.inputs} for r in runs]}


def write_plan(out: Path, sweep: Sweep, runs: list[PlannedRun]) -> Path:
    """Create ``out/runs`` and write ``out/sweep.json`` atomically."""
    (out / "runs").mkdir(parents=True, exist_ok=True)
    return atomic_write_text(out / "sweep.json", json.dumps(plan_doc(sweep, runs), indent=1) + "\n")
