"""The planned runs of a sweep: each assignment made into a validated Config, keyed by its hash
(:func:`run_key`), with the knowledge file a learned controller needs loaded and attached."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError, HeliSymError
from .expand import Assignment, assignments
from .spec import Param, Sweep, deep_merge, in_file


@dataclass
class PlannedRun:
    """One run of the plan and what its result file and index row record about it."""

    index: int                       # position in the plan (0-based)
    key: str                         # file name of its result: the configuration hash
    cfg: Any                         # its validated heli_sym.config.Config
    inputs: dict[str, Any]           # swept field label -> value
    relative: dict[str, float]       # field label -> relative deviation (fields swept relatively)
    plant_error: float               # max |p / p_base - 1| over the plant constants
    knowledge: Path | None = None
    knowledge_data: Any = None


def _overrides(base: dict, assign: list[Assignment]) -> dict:
    over: dict[str, dict] = {}
    for t, v, _ in assign:
        sec = over.setdefault(t.section, {})
        if t.index is None:
            sec[t.name] = v
        else:
            lst = sec.get(t.name)
            if lst is None:
                lst = sec[t.name] = list(base[t.section][t.name])
            lst[t.index] = v
    return over


def _plant_error(cfg, base: dict) -> float:
    err = 0.0
    for k, v0 in base["plant"].items():
        v = getattr(cfg.plant, k)
        if isinstance(v0, (int, float)) and not isinstance(v0, bool) and v0 != 0:
            err = max(err, abs(v / v0 - 1))
    return err


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_key(cfg, knowledge_sha: str | None = None) -> str:
    """The key of a run: its configuration hash (``Config.hash``), mixed with the knowledge
    file's SHA-256 for the learned controller (whose result also depends on the stored weights)."""
    h = cfg.hash
    if cfg.controller.kind == "learned" and knowledge_sha:
        h = hashlib.sha256(f"{h}+knowledge:{knowledge_sha}".encode()).hexdigest()
    return h


def _short(inputs: dict, n: int = 4) -> str:
    items = list(inputs.items())
    return ", ".join(f"{k}={v!r}" for k, v in items[:n]) + (", ..." if len(items) > n else "")


def _run_config(sweep: Sweep, i: int, assign: list[Assignment]):
    """The validated Config of run ``i`` (ConfigError naming the run)."""
    from ..config import load_config

    over = deep_merge(sweep.overrides, _overrides(sweep.base, assign))
    try:
        cfg = load_config(sweep.config, over, sets=sweep.sets)
    except ConfigError as exc:
        desc = _short({t.label: v for t, v, _ in assign})
        raise ConfigError(in_file(sweep.path, f"run {i + 1} ({desc}): {exc}")) from None
    return dataclasses.replace(cfg, name=f"{sweep.name}-{i}")


def plan(sweep: Sweep, load_knowledge: bool = True) -> list[PlannedRun]:
    """Every run of the sweep with its validated configuration (ConfigError naming the field
    and the run if one is invalid). Runs with the same configuration appear once."""
    ksha = _sha256_file(sweep.knowledge) if sweep.knowledge else None
    runs: list[PlannedRun] = []
    seen: set[str] = set()
    for i, assign in enumerate(assignments(sweep)):
        cfg = _run_config(sweep, i, assign)
        learned = cfg.controller.kind == "learned"
        if learned and sweep.knowledge is None:
            raise ConfigError(in_file(sweep.path, "knowledge: required by controller.kind = 'learned' "
                                                  "(a knowledge file written by heli-sym learn)"))
        key = run_key(cfg, ksha)
        if key in seen:
            continue
        seen.add(key)
        runs.append(PlannedRun(index=len(runs), key=key, cfg=cfg,
                               inputs={t.label: v for t, v, _ in assign},
                               relative={t.label: float(rel) for t, _, rel in assign if rel is not None},
                               plant_error=_plant_error(cfg, sweep.base),
                               knowledge=sweep.knowledge if learned else None))
    if load_knowledge:
        _attach_knowledge(runs)
    return runs


def _attach_knowledge(runs: list[PlannedRun]) -> None:
    learned = [r for r in runs if r.knowledge is not None]
    if not learned:
        return
    try:
        from .. import knowledge as kn
    except ImportError:
        raise ConfigError("knowledge: this heli-sym has no learned controller yet "
                          "(heli_sym.knowledge is missing)") from None
    cache: dict[str, Any] = {}
    for r in learned:
        # checked against every run's configuration; one copy kept per distinct network section
        try:
            data = kn.load(Path(r.knowledge), r.cfg)
        except HeliSymError as exc:   # name the run; keep the class (and so the exit status)
            raise type(exc)(f"run {r.index + 1} ({_short(r.inputs)}): {exc}") from None
        r.knowledge_data = cache.setdefault(json.dumps(r.cfg.to_dict()["network"], sort_keys=True), data)


def describe_inputs(inputs: dict, relative: dict, params: list[Param]) -> str:
    """The swept values of a run, compact: ``plant.* +10.0 %`` when every constant of a
    parameter moved by the same factor, else each field with its value or relative change."""
    parts, used = [], set()
    for p in params:
        labels = [t.label for t in p.targets if t.label in inputs]
        used |= set(labels)
        if not labels:
            continue
        if p.relative:
            parts.append(_describe_relative(p, labels, relative))
        else:
            for k in labels:
                v = inputs[k]
                parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    for k, v in inputs.items():   # fields not in the sweep's params (should not happen)
        if k not in used:
            parts.append(f"{k}={v}")
    return "; ".join(parts) if parts else "(base configuration)"


def _describe_relative(p: Param, labels: list[str], relative: dict) -> str:
    rels = [relative.get(k, float("nan")) for k in labels]
    if len(labels) > 1 and max(rels) - min(rels) < 1e-12:
        return f"{p.spec} {100 * rels[0]:+.1f} %"
    short = (lambda k: k.split(".", 1)[1]) if all(k.startswith("plant.") for k in labels) else str
    return (("plant " if short is not str else "")
            + ", ".join(f"{short(k)} {100 * r:+.1f} %" for k, r in zip(labels, rels)))
