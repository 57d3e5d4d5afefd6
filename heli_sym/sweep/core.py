"""Parameter and initial-condition sweeps of the closed loop on dask.distributed (issue 5).

``heli-sym sweep SWEEP.toml --out DIR`` expands a sweep file (a grid or a seeded Monte Carlo
over any configuration fields, see docs/sweep.md) into runs, each an effective, validated
configuration keyed by its hash, and runs the ones not done yet on a dask cluster: a
LocalCluster of worker processes by default, an existing cluster with ``--scheduler``.

Results are never lost: every finished run is written at once, atomically, to
``DIR/runs/<key>.json`` (the key is the configuration hash); a rerun skips the runs that
have a file, so a sweep killed at any moment loses at most the runs in flight. A run that
diverges or raises is a recorded result with its status and reason; a worker that dies is
restarted by its nanny and the run retried. ``DIR/index.csv`` (one row per run: inputs,
status, metrics) is rebuilt from the run files, and ``DIR/report.md`` summarizes them with
plots.

The generated C library does not depend on the configuration: it is built (or found in the
cache) once by the parent before the workers start, and each worker process loads it once
and reuses it for all its runs.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import time
import tomllib
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError, HeliSymError

FORMAT = "heli-sym sweep run"
FORMAT_VERSION = 1
MODES = ("grid", "monte-carlo")
DISTRIBUTIONS = ("uniform", "normal")
TOP_KEYS = ("name", "description", "config", "t_final", "mode", "seed", "samples", "steady_from", "knowledge",
            "fixed", "converged", "param")
PARAM_KEYS = ("field", "fields", "exclude", "values", "range", "relative", "num", "distribution", "std", "cross",
              "scaled")
DEFAULT_STEADY_FROM = 10.0          # s, as simulate.STEADY_T
DEFAULT_CONVERGED = {"e1": 1e-3, "e2": 1e-2}   # max |e1| (m), max |e2| (rad) over the steady window
CONNECT_TIMEOUT_S = 8.0             # an unreachable --scheduler fails within 10 s in all
WORKER_WAIT_S = 10.0                # an existing cluster must show a worker within this time
MAX_RUNS = 1_000_000
INDEX_EVERY_S = 5.0                 # the index is also refreshed at most this often during a sweep
_FIELD_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.(\*|[A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


class SweepError(HeliSymError):
    """The cluster went away in the middle of a sweep (exit status 1); rerun to resume."""

    exit_status = 1


# --- the sweep file ---------------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    """One configuration field a parameter sets: section, field, optional list index."""

    section: str
    name: str
    index: int | None = None

    @property
    def label(self) -> str:
        return f"{self.section}.{self.name}" + (f"[{self.index}]" if self.index is not None else "")


@dataclass
class Param:
    """One ``[[param]]`` entry."""

    number: int                      # 1-based position in the file (for messages)
    spec: str                        # the field as written ("plant.*", "initial.q[0]")
    targets: list[Target]
    nominal: list[Any]               # the base configuration's value of each target
    values: list | None = None
    lo: float | None = None
    hi: float | None = None
    relative: bool = False
    num: int | None = None
    distribution: str = "uniform"
    std: float | None = None
    cross: bool = False
    scaled: bool = False


@dataclass
class Sweep:
    path: Path
    name: str
    description: str
    config: str                      # base configuration: a name or a file path
    t_final: float
    mode: str
    seed: int | None
    samples: int | None
    steady_from: float
    knowledge: Path | None
    fixed: dict
    converged: dict
    params: list[Param]
    base: dict                       # the validated base configuration (fixed, --set, t_final applied)
    overrides: dict                  # what was merged over the base configuration file
    sets: list[str]


@dataclass
class PlannedRun:
    index: int                       # position in the plan (0-based)
    key: str                         # file name of its result: the configuration hash
    cfg: Any                         # its validated heli_sym.config.Config
    inputs: dict[str, Any]           # swept field label -> value
    relative: dict[str, float]       # field label -> relative deviation (fields swept relatively)
    plant_error: float               # max |p / p_base - 1| over the plant constants
    knowledge: Path | None = None
    knowledge_data: Any = None


def _where(sweep_path: Path, what: str) -> str:
    return f"sweep file '{sweep_path}': {what}"


def _number(path: Path, name: str, v: Any, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError(_where(path, f"{name}: must be a finite number, got {v!r}"))
    if positive and not v > 0:
        raise ConfigError(_where(path, f"{name}: must be positive, got {v!r}"))
    return float(v)


def _integer(path: Path, name: str, v: Any, *, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(_where(path, f"{name}: must be an integer, got {v!r}"))
    if v < minimum:
        raise ConfigError(_where(path, f"{name}: must be at least {minimum}, got {v!r}"))
    return v


def _bare_sets(sets: list[str] | None) -> list[str]:
    """``m11=7.2`` means ``plant.m11=7.2`` (as for the other commands)."""
    return [s if "." in s.split("=", 1)[0] else f"plant.{s}" for s in (sets or [])]


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _resolve_config(name: str, sweep_dir: Path) -> str:
    from ..config import NAMED

    if name in NAMED:
        return name
    p = Path(name).expanduser()
    if not p.is_absolute() and (sweep_dir / p).exists():
        p = sweep_dir / p     # relative to the sweep file first, then to the working directory
    return str(p)


def _known_fields(base: dict, section: str) -> list[str]:
    return list(base[section]) if section in base and isinstance(base[section], dict) else []


def _targets(path: Path, number: int, spec: Any, exclude: list, base: dict) -> list[Target]:
    """Parse a field spec ("plant.m11", "initial.q[0]", "plant.*") against the base configuration."""
    from ..model.plant import PARAMETERS

    where = f"[[param]] {number}"
    if not isinstance(spec, str):
        raise ConfigError(_where(path, f"{where}: field must be a string like 'plant.m11', got {spec!r}"))
    m = _FIELD_RE.match(spec.strip())
    if not m:
        raise ConfigError(_where(path, f"{where}: field '{spec}': expected section.field, section.field[i] or plant.*"))
    sec, name, idx = m.group(1), m.group(2), m.group(3)
    sections = [k for k in base if isinstance(base[k], dict)]
    if sec not in sections:
        raise ConfigError(_where(path, f"{where}: field '{spec}': unknown section '{sec}' "
                                       f"(known: {', '.join(sections)})"))
    if name == "*":
        if sec != "plant" or idx is not None:
            raise ConfigError(_where(path, f"{where}: field '{spec}': a wildcard is only supported as plant.* "
                                           "(every plant constant)"))
        names = [k for k in PARAMETERS if base["plant"].get("d_variant") == "printed" or k not in ("d_amp", "d_freq")]
        for e in exclude:
            e2 = e.split(".", 1)[1] if isinstance(e, str) and e.startswith("plant.") else e
            if e2 not in PARAMETERS:
                raise ConfigError(_where(path, f"{where}: exclude '{e}': unknown plant constant "
                                               f"(known: {', '.join(PARAMETERS)})"))
            names = [k for k in names if k != e2]
        if not names:
            raise ConfigError(_where(path, f"{where}: field '{spec}': every plant constant is excluded"))
        return [Target("plant", k) for k in names]
    if exclude:
        raise ConfigError(_where(path, f"{where}: exclude: only with field = 'plant.*'"))
    known = _known_fields(base, sec)
    if name not in known:
        raise ConfigError(_where(path, f"{where}: field '{spec}': unknown field "
                                       f"(known in [{sec}]: {', '.join(known)})"))
    if idx is not None:
        val = base[sec][name]
        if not isinstance(val, list):
            raise ConfigError(_where(path, f"{where}: field '{spec}': {sec}.{name} is not a list"))
        if int(idx) >= len(val):
            raise ConfigError(_where(path, f"{where}: field '{spec}': index {idx} out of range "
                                           f"({sec}.{name} has {len(val)} elements)"))
        return [Target(sec, name, int(idx))]
    return [Target(sec, name)]


def _value_of(cfg: dict, t: Target):
    v = cfg[t.section][t.name]
    return v[t.index] if t.index is not None else v


def _pair(path: Path, where: str, key: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise ConfigError(_where(path, f"{where}: {key}: must be a [lo, hi] pair, got {v!r}"))
    lo, hi = (_number(path, f"{where}: {key}", x) for x in v)
    if not lo < hi:
        raise ConfigError(_where(path, f"{where}: {key}: empty range (lo {lo:g} >= hi {hi:g})"))
    return lo, hi


def _param(path: Path, number: int, raw: Any, mode: str, base: dict) -> Param:
    where = f"[[param]] {number}"
    if not isinstance(raw, dict):
        raise ConfigError(_where(path, f"{where}: must be a table"))
    for k in raw:
        if k not in PARAM_KEYS:
            raise ConfigError(_where(path, f"{where}: unknown key '{k}' (known: {', '.join(PARAM_KEYS)})"))
    if ("field" in raw) == ("fields" in raw):
        raise ConfigError(_where(path, f"{where}: field: give exactly one of 'field' or 'fields'"))
    exclude = raw.get("exclude", [])
    if not isinstance(exclude, list):
        raise ConfigError(_where(path, f"{where}: exclude: must be a list of plant constant names"))
    if "field" in raw:
        specs, targets = raw["field"], _targets(path, number, raw["field"], exclude, base)
    else:
        specs = raw["fields"]
        if not isinstance(specs, list) or not specs:
            raise ConfigError(_where(path, f"{where}: fields: must be a non-empty list of field names"))
        targets = [t for s in specs for t in _targets(path, number, s, [], base)]
        specs = ", ".join(map(str, specs))
    where = f"[[param]] {number} ({specs})"
    kinds = [k for k in ("values", "range", "relative") if k in raw]
    if len(kinds) != 1:
        raise ConfigError(_where(path, f"{where}: give exactly one of values, range or relative"))
    p = Param(number=number, spec=str(specs), targets=targets, nominal=[_value_of(base, t) for t in targets])
    if "values" in raw:
        v = raw["values"]
        if not isinstance(v, list):
            raise ConfigError(_where(path, f"{where}: values: must be a list"))
        if not v:
            raise ConfigError(_where(path, f"{where}: values: empty"))
        if len(targets) != 1:
            raise ConfigError(_where(path, f"{where}: values: only for a single field "
                                           "(several fields take 'relative')"))
        p.values = list(v)
    else:
        key = kinds[0]
        p.lo, p.hi = _pair(path, where, key, raw[key])
        p.relative = key == "relative"
        if not p.relative and len(targets) != 1:
            raise ConfigError(_where(path, f"{where}: range: only for a single field (several fields take 'relative')"))
        for t, nom in zip(targets, p.nominal):
            if isinstance(nom, bool) or not isinstance(nom, (int, float)):
                raise ConfigError(_where(path, f"{where}: {key}: {t.label} is not a number ({nom!r}); use values"))
            if p.relative and nom == 0:
                raise ConfigError(_where(path, f"{where}: relative: {t.label} is 0 in the base configuration; "
                                               "use range"))
    if mode == "grid":
        for k in ("distribution", "std", "cross", "scaled"):
            if k in raw:
                raise ConfigError(_where(path, f"{where}: {k}: only for mode = 'monte-carlo'"))
        if p.values is None:
            if "num" not in raw:
                raise ConfigError(_where(path, f"{where}: num: missing "
                                               "(a grid over a range needs its number of points)"))
            p.num = _integer(path, f"{where}: num", raw["num"], minimum=1)
        elif "num" in raw:
            raise ConfigError(_where(path, f"{where}: num: only with range or relative"))
    else:
        if "num" in raw:
            raise ConfigError(_where(path, f"{where}: num: only for mode = 'grid' (Monte Carlo takes samples)"))
        if "cross" in raw:
            if not isinstance(raw["cross"], bool):
                raise ConfigError(_where(path, f"{where}: cross: must be true or false"))
            if raw["cross"] and p.values is None:
                raise ConfigError(_where(path, f"{where}: cross: only with values"))
            p.cross = raw["cross"]
        if "distribution" in raw:
            d = raw["distribution"]
            if d not in DISTRIBUTIONS:
                raise ConfigError(_where(path, f"{where}: distribution: must be 'uniform' or 'normal', got {d!r}"))
            if p.values is not None:
                raise ConfigError(_where(path, f"{where}: distribution: only with range or relative "
                                               "(values are drawn with equal probability)"))
            p.distribution = d
        if "scaled" in raw:
            if not isinstance(raw["scaled"], bool):
                raise ConfigError(_where(path, f"{where}: scaled: must be true or false"))
            if raw["scaled"] and not p.relative:
                raise ConfigError(_where(path, f"{where}: scaled: only with relative"))
            p.scaled = raw["scaled"]
        if "std" in raw:
            if p.distribution != "normal":
                raise ConfigError(_where(path, f"{where}: std: only with distribution = 'normal'"))
            p.std = _number(path, f"{where}: std", raw["std"], positive=True)
    return p


def load_sweep(path: Path | str, config: str | None = None, sets: list[str] | None = None,
               t_final: float | None = None) -> Sweep:
    """Read and check a sweep file; ``config``, ``sets`` and ``t_final`` (the command-line
    options) take precedence over the file's base configuration and ``t_final``."""
    from ..config import load_config

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"sweep file '{path}': not found") from None
    except IsADirectoryError:
        raise ConfigError(f"sweep file '{path}': is a directory") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"sweep file '{path}': not valid TOML ({exc})") from None
    for k in raw:
        if k not in TOP_KEYS:
            raise ConfigError(_where(path, f"unknown key '{k}' (known: {', '.join(TOP_KEYS)})"))
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(_where(path, f"name: must be a non-empty string, got {name!r}"))
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(_where(path, "description: must be a string"))
    mode = raw.get("mode", "grid")
    if mode not in MODES:
        raise ConfigError(_where(path, f"mode: must be 'grid' or 'monte-carlo', got {mode!r}"))
    seed = samples = None
    if mode == "monte-carlo":
        if "seed" not in raw:
            raise ConfigError(_where(path, "seed: missing (a Monte Carlo sweep needs an integer seed)"))
        seed = _integer(path, "seed", raw["seed"], minimum=0)
        if "samples" not in raw:
            raise ConfigError(_where(path, "samples: missing (the number of Monte Carlo samples)"))
        samples = _integer(path, "samples", raw["samples"], minimum=1)
    else:
        if "samples" in raw:
            raise ConfigError(_where(path, "samples: only for mode = 'monte-carlo' (a grid's size is its axes')"))
        if "seed" in raw:
            seed = _integer(path, "seed", raw["seed"], minimum=0)  # unused by a grid, still checked
    base_name = config if config is not None else raw.get("config", "default")
    if not isinstance(base_name, str) or not base_name:
        raise ConfigError(_where(path, f"config: must be a configuration name or file, got {base_name!r}"))
    base_name = _resolve_config(base_name, path.parent) if config is None else base_name
    fixed = raw.get("fixed", {})
    if not isinstance(fixed, dict) or any(not isinstance(v, dict) for v in fixed.values()):
        raise ConfigError(_where(path, "fixed: must be a table of section.field = value"))
    if t_final is None and "t_final" in raw:
        t_final = _number(path, "t_final", raw["t_final"], positive=True)
    elif t_final is not None:
        if isinstance(t_final, bool) or not isinstance(t_final, (int, float)) or not math.isfinite(t_final) \
                or t_final <= 0:
            raise ConfigError(f"--t-final: must be a positive number of seconds, got {t_final!r}")
        t_final = float(t_final)
    overrides = _merge(fixed, {"simulation": {"t_final": t_final}} if t_final is not None else {})
    sets = _bare_sets(sets)
    try:
        base = load_config(base_name, overrides, sets=sets).to_dict()
    except ConfigError as exc:
        raise ConfigError(_where(path, f"base configuration: {exc}")) from None
    steady_from = _number(path, "steady_from", raw.get("steady_from", DEFAULT_STEADY_FROM))
    if steady_from < 0:
        raise ConfigError(_where(path, f"steady_from: must be non-negative, got {steady_from:g}"))
    conv = raw.get("converged", {})
    if not isinstance(conv, dict):
        raise ConfigError(_where(path, "converged: must be a table with e1 and e2"))
    for k in conv:
        if k not in DEFAULT_CONVERGED:
            raise ConfigError(_where(path, f"converged.{k}: unknown key (known: e1, e2)"))
    converged = {k: _number(path, f"converged.{k}", conv.get(k, v), positive=True)
                 for k, v in DEFAULT_CONVERGED.items()}
    kn = raw.get("knowledge")
    if kn is not None:
        if not isinstance(kn, str) or not kn:
            raise ConfigError(_where(path, f"knowledge: must be a file path, got {kn!r}"))
        kp = Path(kn).expanduser()
        kn = kp if kp.is_absolute() else path.parent / kp
        if not kn.is_file():
            raise ConfigError(_where(path, f"knowledge: '{kn}' not found"))
    plist = raw.get("param", [])
    if not isinstance(plist, list):
        raise ConfigError(_where(path, "param: must be an array of tables ([[param]])"))
    params = [_param(path, i + 1, p, mode, base) for i, p in enumerate(plist)]
    seen: dict[str, int] = {}
    for p in params:
        for t in p.targets:
            for other, num in seen.items():
                if other == t.label or other.split("[")[0] == t.label or t.label.split("[")[0] == other:
                    raise ConfigError(_where(path, f"[[param]] {p.number}: {t.label} is also swept by [[param]] {num}"))
            seen[t.label] = p.number
    fixed_labels = set(_flat(fixed)) | {s.split("=", 1)[0].strip() for s in sets}
    for lab, num in seen.items():
        if lab.split("[")[0] in fixed_labels:
            raise ConfigError(_where(path, f"[[param]] {num}: {lab} is also fixed (by [fixed] or --set)"))
    return Sweep(path=path, name=name, description=description, config=base_name,
                 t_final=float(base["simulation"]["t_final"]), mode=mode, seed=seed, samples=samples,
                 steady_from=steady_from, knowledge=kn, fixed=fixed, converged=converged, params=params, base=base,
                 overrides=overrides, sets=sets)


# --- expansion into runs -----------------------------------------------------------------
Assignment = tuple  # (Target, value, relative deviation or None)


def _cast(nominal, v):
    """Keep an integer field an integer."""
    if isinstance(nominal, int) and not isinstance(nominal, bool):
        return int(round(v))
    return float(v)


def _linspace(lo: float, hi: float, num: int) -> list[float]:
    if num == 1:
        return [0.5 * (lo + hi)]
    return [lo + (hi - lo) * i / (num - 1) for i in range(num)]


def _grid_axis(p: Param) -> list[list[Assignment]]:
    if p.values is not None:
        return [[(p.targets[0], v, None)] for v in p.values]
    out = []
    for x in _linspace(p.lo, p.hi, p.num):
        if p.relative:
            out.append([(t, _cast(n, n * (1 + x)), x) for t, n in zip(p.targets, p.nominal)])
        else:
            out.append([(p.targets[0], _cast(p.nominal[0], x), None)])
    return out


def _draw(rng, p: Param) -> float:
    if p.distribution == "uniform":
        return float(rng.uniform(p.lo, p.hi))
    mean, std = 0.5 * (p.lo + p.hi), p.std if p.std is not None else (p.hi - p.lo) / 4
    for _ in range(10_000):   # truncated to [lo, hi] by rejection
        x = float(rng.normal(mean, std))
        if p.lo <= x <= p.hi:
            return x
    return min(max(x, p.lo), p.hi)


def _mc_sample(rng, p: Param) -> list[Assignment]:
    if p.values is not None:
        return [(p.targets[0], p.values[int(rng.integers(len(p.values)))], None)]
    out = []
    size = float(rng.uniform(0.0, 1.0)) if p.scaled else 1.0
    for t, n in zip(p.targets, p.nominal):
        x = size * _draw(rng, p)
        out.append((t, _cast(n, n * (1 + x)), x) if p.relative else (t, _cast(n, x), None))
    return out


def assignments(sweep: Sweep) -> list[list[Assignment]]:
    """The runs of a sweep as lists of (target, value, relative) in plan order.

    Grid: the Cartesian product of the axes, first parameter slowest. Monte Carlo: sample s
    draws every non-crossed parameter in file order from ``numpy.random.default_rng([seed, s])``
    (so adding samples keeps the earlier ones), then is combined with every point of the
    crossed parameters.
    """
    if sweep.mode == "grid":
        axes = [_grid_axis(p) for p in sweep.params]
        n = math.prod(len(a) for a in axes)
        if n > MAX_RUNS:
            raise ConfigError(_where(sweep.path, f"the grid has {n} runs (more than {MAX_RUNS})"))
        return [sum(combo, []) for combo in itertools.product(*axes)]
    import numpy as np

    crossed = [_grid_axis(p) for p in sweep.params if p.cross]
    n = sweep.samples * math.prod(len(a) for a in crossed)
    if n > MAX_RUNS:
        raise ConfigError(_where(sweep.path, f"samples x crossed values give {n} runs (more than {MAX_RUNS})"))
    out = []
    for s in range(sweep.samples):
        rng = np.random.default_rng([sweep.seed, s])
        drawn = sum((_mc_sample(rng, p) for p in sweep.params if not p.cross), [])
        for combo in itertools.product(*crossed):
            out.append(drawn + sum(combo, []))
    return out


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


def plan(sweep: Sweep, load_knowledge: bool = True) -> list[PlannedRun]:
    """Every run of the sweep with its validated configuration (ConfigError naming the field
    and the run if one is invalid). Runs with the same configuration appear once."""
    import dataclasses

    from ..config import load_config

    ksha = _sha256_file(sweep.knowledge) if sweep.knowledge else None
    runs: list[PlannedRun] = []
    seen: set[str] = set()
    raw_over_base = sweep.overrides
    for i, assign in enumerate(assignments(sweep)):
        over = _merge(raw_over_base, _overrides(sweep.base, assign))
        try:
            cfg = load_config(sweep.config, over, sets=sweep.sets)
        except ConfigError as exc:
            desc = _short({t.label: v for t, v, _ in assign})
            raise ConfigError(_where(sweep.path, f"run {i + 1} ({desc}): {exc}")) from None
        cfg = dataclasses.replace(cfg, name=f"{sweep.name}-{i}")
        learned = cfg.controller.kind == "learned"
        if learned and sweep.knowledge is None:
            raise ConfigError(_where(sweep.path, "knowledge: required by controller.kind = 'learned' "
                                                 "(a knowledge file written by heli-sym learn)"))
        key = run_key(cfg, ksha)
        if key in seen:
            continue
        seen.add(key)
        r = PlannedRun(index=len(runs), key=key, cfg=cfg,
                       inputs={t.label: v for t, v, _ in assign},
                       relative={t.label: float(rel) for t, _, rel in assign if rel is not None},
                       plant_error=_plant_error(cfg, sweep.base), knowledge=sweep.knowledge if learned else None)
        runs.append(r)
    if load_knowledge:
        _attach_knowledge(runs)
    return runs


def _short(inputs: dict, n: int = 4) -> str:
    items = list(inputs.items())
    return ", ".join(f"{k}={v!r}" for k, v in items[:n]) + (", ..." if len(items) > n else "")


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


# --- a run, on a worker ------------------------------------------------------------------
_BACKEND = None     # one CBackend per worker process, reused for all its runs


def _worker_backend():
    global _BACKEND
    if _BACKEND is None:
        from ..errors import BuildError
        from ..sim.c_backend import CBackend

        try:
            _BACKEND = CBackend()
        except HeliSymError:
            raise
        except Exception as exc:
            raise BuildError(f"worker {socket.gethostname()}:{os.getpid()} cannot load the C library "
                             f"({_one_line(exc)})") from None
    return _BACKEND


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return (text.splitlines() or [type(exc).__name__])[0][:500]


def run_task(task: dict) -> dict:
    """Run one closed loop and return its record (never raises for a failing run)."""
    from .. import __version__
    from ..sim.metrics import error_metrics, finite_or_none
    from ..sim.run import run

    t0 = time.perf_counter()
    rec: dict[str, Any] = {"key": task["key"], "status": "failed", "reason": "", "summary": None, "steady": None,
                           "run_wall_s": None, "worker": f"{socket.gethostname()}:{os.getpid()}",
                           "heli_sym_version": __version__}
    be = _worker_backend()   # a missing compiler or a corrupt library is the worker's fault: raise
    cpu0 = time.process_time()
    try:
        res = run(task["cfg"], be, knowledge=task.get("knowledge"))
        doc = res.summary
        tf = float(task["cfg"].simulation.t_final)
        t_from = task["steady_from"] if task["steady_from"] < tf else 0.5 * tf
        steady = {"from": t_from}
        for e in ("e1", "e2"):
            steady[e] = error_metrics(res.t, res.sig(e), t_from)
        rec.update(status=res.status, reason=res.reason, summary=doc,
                   steady=finite_or_none(steady), run_wall_s=res.wall_s, library=res.build.get("key"))
    except Exception as exc:  # a run that raises is a recorded result, not a crash of the sweep
        rec.update(status="failed", reason=_one_line(exc), traceback=traceback.format_exc(limit=8))
    rec["task_wall_s"] = time.perf_counter() - t0
    rec["task_cpu_s"] = time.process_time() - cpu0   # < task_wall_s when the core was shared
    return rec


# --- results on disk ---------------------------------------------------------------------
def run_path(out: Path, key: str) -> Path:
    return out / "runs" / f"{key}.json"


def _record_doc(run: PlannedRun, sweep: Sweep, rec: dict) -> dict:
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


def write_run(out: Path, doc: dict) -> Path:
    from ..io import atomic_write_text

    return atomic_write_text(run_path(out, doc["key"]), json.dumps(doc, indent=1, sort_keys=True) + "\n")


def _nan(v) -> float:
    return float("nan") if v is None else float(v)


def converged(doc: dict, thresholds: dict) -> bool:
    """ok, and max |e1|, max |e2| over the steady window within the sweep's thresholds."""
    if doc.get("status") != "ok" or not doc.get("steady"):
        return False
    e1 = _nan(doc["steady"]["e1"]["max_abs_steady"])
    e2 = _nan(doc["steady"]["e2"]["max_abs_steady"])
    return bool(e1 <= thresholds["e1"] and e2 <= thresholds["e2"])


INDEX_METRICS = ("e1_rms", "e1_max_abs", "e1_iae", "e2_rms", "e2_max_abs", "e2_iae")


def index_rows(runs: list[PlannedRun], docs: dict[str, dict], sweep: Sweep) -> tuple[list[str], list[dict]]:
    """Columns and rows of the index table (planned runs that have a result)."""
    labels: list[str] = []
    for r in runs:
        for k in r.inputs:
            if k not in labels:
                labels.append(k)
    cols = ["index", "key", "status", "converged", "reason", "controller", *labels, "plant_error", "model_error",
            "t_final", "t_reached", "steps", "steady_from", *INDEX_METRICS, "final_dq3", "run_wall_s",
            "task_wall_s", "worker"]
    rows = []
    for r in runs:
        d = docs.get(r.key)
        if d is None:
            continue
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
        rows.append(row)
    return cols, rows


def write_index(out: Path, runs: list[PlannedRun], docs: dict[str, dict], sweep: Sweep) -> Path:
    """DIR/index.csv (csv module: no extra dependency), written atomically."""
    from ..io import atomic_write_text

    cols, rows = index_rows(runs, docs, sweep)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return atomic_write_text(out / "index.csv", buf.getvalue())


def _plan_doc(sweep: Sweep, runs: list[PlannedRun]) -> dict:
    return {"format": "heli-sym sweep plan", "format_version": FORMAT_VERSION, "name": sweep.name,
            "sweep_file": str(sweep.path), "mode": sweep.mode, "seed": sweep.seed, "samples": sweep.samples,
            "config": sweep.config, "sets": sweep.sets, "fixed": sweep.fixed, "t_final": sweep.t_final,
            "steady_from": sweep.steady_from, "converged": sweep.converged,
            "knowledge": str(sweep.knowledge) if sweep.knowledge else None,
            "params": [{"field": p.spec, "targets": [t.label for t in p.targets]} for p in sweep.params],
            "runs": [{"index": r.index, "key": r.key, "inputs": r.inputs} for r in runs]}


# --- the cluster -------------------------------------------------------------------------
def worker_env() -> dict[str, str]:
    """Environment of LocalCluster workers: one BLAS/OpenMP thread, the parent's cache."""
    from ..codegen import cache_dir

    return {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "HELI_SYM_CACHE": str(cache_dir()), "MPLBACKEND": "Agg"}


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler_address(address: str) -> None:
    """ConfigError unless ``address`` is a dask address (tcp://host:port, host:port, tls://...)."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import backends

        scheme, loc = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown protocol '{scheme}' (known: {', '.join(sorted(backends))})")
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {address}: not a scheduler address such as tcp://host:8786 "
                          f"({_one_line(exc)})") from None


def _probe(address: str) -> None:
    """Open and close one connection to the scheduler (with the dask handshake), so that an
    unreachable or wrong address fails within CONNECT_TIMEOUT_S with one clear line, before a
    Client exists (a Client that failed to start can hang the interpreter's exit)."""
    import asyncio

    from distributed.comm import connect as comm_connect

    async def once():
        comm = await comm_connect(address, timeout=CONNECT_TIMEOUT_S)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(once(), CONNECT_TIMEOUT_S + 1))
    except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach the scheduler within {CONNECT_TIMEOUT_S:g} s "
                          f"({_one_line(exc)})") from None
    except Exception as exc:  # something answers, but not a dask scheduler
        raise ConfigError(f"--scheduler {address}: not a dask scheduler ({_one_line(exc)})") from None


@contextlib.contextmanager
def connect(scheduler: str | None, workers: int):
    """A dask Client: to ``scheduler`` if given (ConfigError within ~8 s if unreachable),
    else to a new LocalCluster of ``workers`` single-threaded processes."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    # no dashboard is served, so the workers' statistical profiler would only cost CPU
    with dask.config.set({"distributed.worker.daemon": True, "distributed.admin.tick.limit": "30s",
                          "distributed.worker.profile.enabled": False}):
        if scheduler:
            _probe(scheduler)
            try:
                client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s", set_as_default=False)
            except Exception as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect to the scheduler "
                                  f"({_one_line(exc)})") from None
            try:
                try:
                    client.wait_for_workers(1, timeout=WORKER_WAIT_S)
                except (TimeoutError, OSError):
                    raise ConfigError(f"--scheduler {scheduler}: the scheduler has no workers "
                                      f"(none joined within {WORKER_WAIT_S:g} s)") from None
                yield client
            finally:
                client.close()
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR, env=worker_env(), preload=[__name__])
            try:
                client = Client(cluster, set_as_default=False)
                try:
                    yield client
                finally:
                    client.close()
            finally:
                cluster.close()


def dask_setup(worker) -> None:
    """Preload of the LocalCluster's worker processes (dask calls it at worker start, in the
    process's main thread): Ctrl-C at a terminal reaches the whole process group, and the
    ``heli-sym sweep`` process shuts the workers down itself, so they ignore SIGINT instead of
    each printing a KeyboardInterrupt traceback."""
    with contextlib.suppress(ValueError):   # not the main thread: leave it
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def n_workers(client) -> int:
    try:
        return len(client.scheduler_info(n_workers=-1)["workers"])
    except TypeError:
        return len(client.scheduler_info()["workers"])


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


@dataclass
class Outcome:
    """What a sweep did."""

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


def _failed_record(run: PlannedRun, reason: str) -> dict:
    return {"key": run.key, "status": "failed", "reason": reason, "summary": None, "steady": None,
            "run_wall_s": None, "task_wall_s": None, "worker": None}


def execute(sweep: Sweep, out: Path, scheduler: str | None = None, workers: int | None = None,
            quiet: bool = False, retry_failed: bool = False, limit: int | None = None,
            task_fn: Callable[[dict], dict] = run_task, report: bool = True, log=print) -> Outcome:
    """Run every planned run of ``sweep`` that has no result in ``out`` yet; write the index
    and the report. ``limit`` keeps only the first runs of the plan (benchmarks)."""
    from ..io import atomic_write_text

    t_start = time.perf_counter()
    if scheduler:
        check_scheduler_address(scheduler)
    out = Path(out)
    runs = plan(sweep)
    if limit is not None:
        runs = runs[:limit]
    (out / "runs").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "sweep.json", json.dumps(_plan_doc(sweep, runs), indent=1) + "\n")
    docs: dict[str, dict] = {}
    for r in runs:
        d = read_run(run_path(out, r.key))
        if d is not None and not (retry_failed and d.get("status") == "failed"):
            docs[r.key] = d
    todo = [r for r in runs if r.key not in docs]
    skipped = len(runs) - len(todo)
    workers = workers or default_workers()
    say = (lambda *a: None) if quiet else log
    n_w = 0
    phases = {"plan_s": time.perf_counter() - t_start, "start_s": 0.0, "runs_s": 0.0}
    if todo:
        where = f"scheduler {scheduler}" if scheduler else f"{workers} local worker{'s' * (workers != 1)}"
        say(f"sweep '{sweep.name}': {len(runs)} runs, {skipped} done, {len(todo)} to run on {where}")
        if not scheduler:
            from ..codegen import build_library

            build_library()   # once, before the workers start; they find it in the shared cache
        progress = _Progress(len(todo), f"sweep {sweep.name}", not quiet)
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
    else:
        say(f"sweep '{sweep.name}': all {len(runs)} runs already done (nothing to run)")
    # the index and the report from the run files (the record of truth)
    docs = {r.key: d for r in runs if (d := read_run(run_path(out, r.key))) is not None}
    index = write_index(out, runs, docs, sweep)
    counts = {"ok": 0, "diverged": 0, "failed": 0}
    for d in docs.values():
        counts[d["status"]] = counts.get(d["status"], 0) + 1
    n_conv = sum(converged(d, sweep.converged) for d in docs.values())
    rep = write_report(out, sweep, runs, docs) if report else None
    wall = time.perf_counter() - t_start
    phases["finish_s"] = wall - sum(phases.values())   # cluster shut-down, index, report
    say(f"{len(docs)} of {len(runs)} runs: {counts['ok']} ok ({n_conv} converged), {counts['diverged']} diverged, "
        f"{counts['failed']} failed; ran {len(todo)} in {wall:.1f} s -> {index}" + (f", {rep}" if rep else ""))
    return Outcome(out=out, planned=len(runs), skipped=skipped, ran=len(todo), counts=counts, converged=n_conv,
                   wall_s=wall, workers=n_w, index=index, report=rep, docs=docs, phases=phases)


def expected_cost(cfg) -> float:
    """Rough relative cost of a run: its length, times ~10 for the adaptive controller, whose
    21,870 weights evolve (learned and model-based keep them constant)."""
    return float(cfg.simulation.t_final) * (1.0 if cfg.controller.kind == "adaptive" else 0.1)


def _submit_and_collect(client, sweep, out, runs, todo, docs, progress, task_fn) -> None:
    from distributed import as_completed

    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - older layouts
        from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:8]
    # Longest expected runs first, so that the last runs in flight are short ones and no worker
    # idles long at the end (the weight updates of the adaptive controller are most of a run's cost).
    todo = sorted(todo, key=lambda r: -expected_cost(r.cfg))
    by_key = {r.key: r for r in todo}
    shipped: dict[int, Any] = {}   # each distinct knowledge object goes to the cluster once
    for r in todo:
        if r.knowledge_data is not None and id(r.knowledge_data) not in shipped:
            shipped[id(r.knowledge_data)] = client.scatter([r.knowledge_data])[0]
    tasks = [{"key": r.key, "cfg": r.cfg, "steady_from": sweep.steady_from,
              "knowledge": shipped.get(id(r.knowledge_data)) if r.knowledge_data is not None else None}
             for r in todo]
    futures = client.map(task_fn, tasks, key=[f"heli-run-{r.key[:20]}-{token}" for r in todo], retries=2, pure=False)
    fut_run = {f.key: by_key[t["key"]] for f, t in zip(futures, tasks)}
    last_index = time.monotonic()
    lost = []
    for fut in as_completed(futures, loop=client.loop):
        run = fut_run[fut.key]
        try:
            rec = fut.result()
        except KilledWorker as exc:
            rec = _failed_record(run, f"its worker died on every attempt ({_one_line(exc)})")
        except HeliSymError:
            raise   # the worker cannot run anything (no C compiler, corrupt library): not a result
        except Exception as exc:
            if fut.status == "cancelled" or type(exc).__name__ in ("CancelledError", "CommClosedError",
                                                                   "FutureCancelledError"):
                lost.append(run)
                continue
            rec = _failed_record(run, _one_line(exc))
        fut.release()
        doc = _record_doc(run, sweep, rec)
        write_run(out, doc)
        docs[run.key] = doc
        progress.update(doc["status"])
        if time.monotonic() - last_index > INDEX_EVERY_S:
            write_index(out, runs, docs, sweep)
            last_index = time.monotonic()
    if lost:
        raise SweepError(f"lost the cluster: {len(lost)} runs did not finish; the same command resumes the sweep")


# --- the report --------------------------------------------------------------------------
KIND_ORDER = ("adaptive", "learned", "model-based")


def _fmt(v, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.3g}{(' ' + unit) if unit else ''}"


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _badness(d: dict, thr: dict) -> tuple:
    """Sort key, worst first: failed, diverged (earliest), then steady error over threshold."""
    if d["status"] == "failed":
        return (0, 0.0)
    if d["status"] == "diverged":
        return (1, _nan((d.get("summary") or {}).get("t_reached")))
    st = d.get("steady") or {}
    r1 = _nan((st.get("e1") or {}).get("max_abs_steady")) / thr["e1"]
    r2 = _nan((st.get("e2") or {}).get("max_abs_steady")) / thr["e2"]
    worst = max((x for x in (r1, r2) if math.isfinite(x)), default=float("inf"))
    return (2, -worst)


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
            rels = [relative.get(k, float("nan")) for k in labels]
            if len(labels) > 1 and max(rels) - min(rels) < 1e-12:
                parts.append(f"{p.spec} {100 * rels[0]:+.1f} %")
            else:
                short = (lambda k: k.split(".", 1)[1]) if all(k.startswith("plant.") for k in labels) else str
                parts.append(("plant " if short is not str else "")
                             + ", ".join(f"{short(k)} {100 * r:+.1f} %" for k, r in zip(labels, rels)))
        else:
            for k in labels:
                v = inputs[k]
                parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    for k, v in inputs.items():   # fields not in the sweep's params (should not happen)
        if k not in used:
            parts.append(f"{k}={v}")
    return "; ".join(parts) if parts else "(base configuration)"


def write_report(out: Path, sweep: Sweep, runs: list[PlannedRun], docs: dict[str, dict]) -> Path:
    """DIR/report.md with its PNG figures (converged share against parameter error, steady
    error distributions, controller kinds compared, the worst cases)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import numpy as np

    from ..io import atomic_write_text

    thr = sweep.converged
    rows = []
    for r in runs:
        d = docs.get(r.key)
        if d is None:
            continue
        st = d.get("steady") or {}
        rows.append({"run": r, "doc": d, "kind": r.cfg.controller.kind, "status": d["status"],
                     "conv": converged(d, thr), "perr": r.plant_error,
                     "merr": abs(r.cfg.controller.model_error),
                     "e1": _nan((st.get("e1") or {}).get("max_abs_steady")),
                     "e2": _nan((st.get("e2") or {}).get("max_abs_steady")),
                     "e1rms": _nan((st.get("e1") or {}).get("rms")), "e2rms": _nan((st.get("e2") or {}).get("rms")),
                     "from": st.get("from"), "wall": _nan(d.get("run_wall_s"))})
    kinds = [k for k in KIND_ORDER if any(x["kind"] == k for x in rows)]
    steady_from = sorted({x["from"] for x in rows if x["from"] is not None})
    sf = ", ".join(f"{v:g}" for v in steady_from) or f"{sweep.steady_from:g}"
    L = [f"# Sweep '{sweep.name}'", ""]
    if sweep.description:
        L += [sweep.description, ""]
    L += [f"Sweep file `{sweep.path}`, base configuration `{sweep.config}`"
          + (f" with `--set {' '.join(sweep.sets)}`" if sweep.sets else "") + f", mode {sweep.mode}"
          + (f" (seed {sweep.seed}, {sweep.samples} samples)" if sweep.mode == "monte-carlo" else "")
          + f", t_final {sweep.t_final:g} s.",
          f"{len(rows)} of {len(runs)} planned runs have a result; the runs: `runs/<key>.json`, "
          "one row per run: `index.csv`.", "",
          f"**Converged** means status ok and, over the steady window t >= {sf} s, max |e1| <= {thr['e1']:g} m "
          f"and max |e2| <= {thr['e2']:g} rad (the sweep file's `[converged]`).", "",
          "Swept: " + ("; ".join(f"`{p.spec}` ({_param_text(p)})" for p in sweep.params) or "nothing") + ".", ""]
    # comparison by controller kind
    L += ["## Controller kinds compared", "",
          "| controller | runs | ok | diverged | failed | converged | median max\\|e1\\| (m) | worst max\\|e1\\| (m) "
          "| median max\\|e2\\| (rad) | worst max\\|e2\\| (rad) | median rms e2 (rad) | median run wall (s) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in kinds:
        xs = [x for x in rows if x["kind"] == k]
        ok = [x for x in xs if x["status"] == "ok"]

        def med(key, pool=ok):
            v = [x[key] for x in pool if math.isfinite(x[key])]
            return float(np.median(v)) if v else None

        def worst(key, pool=ok):
            v = [x[key] for x in pool if math.isfinite(x[key])]
            return max(v) if v else None
        n_conv = sum(x["conv"] for x in xs)
        L.append(f"| {k} | {len(xs)} | {len(ok)} | {sum(x['status'] == 'diverged' for x in xs)} | "
                 f"{sum(x['status'] == 'failed' for x in xs)} | {n_conv} ({100 * n_conv / len(xs):.0f} %) | "
                 f"{_fmt(med('e1'))} | {_fmt(worst('e1'))} | {_fmt(med('e2'))} | {_fmt(worst('e2'))} | "
                 f"{_fmt(med('e2rms'))} | {_fmt(med('wall', xs))} |")
    L.append("")
    if rows:
        _plot_kinds(out / "by_controller.png", rows, kinds, thr)
        L += ["![steady-state errors by controller kind](by_controller.png)", ""]
    # converged share against the parameter error
    L += ["## Converged share against the parameter error", ""]
    perr = [x["perr"] for x in rows]
    merr = [x["merr"] for x in rows if x["kind"] == "model-based"]
    if rows and max(perr) > 0:
        bins = _plot_convergence(out / "convergence.png", rows, kinds)
        L += ["The parameter error of a run is the largest relative deviation of a plant constant from the base "
              "configuration, max_k |p_k / p_k,base - 1|. The model-based controller's own model is the "
              "true (perturbed) plant with `controller.model_error` applied"
              + (" (its share against |model_error| is the right panel)" if merr and max(merr) > 0 else "") + ".", "",
              "![converged share against parameter error](convergence.png)", "",
              "| parameter error | " + " | ".join(f"{k}: converged / runs" for k in kinds) + " |",
              "|---|" + "---|" * len(kinds)]
        for (lo, hi), cells in bins:
            L.append(f"| {100 * lo:.1f} - {100 * hi:.1f} % | " + " | ".join(cells) + " |")
        L.append("")
    else:
        L += ["The sweep does not change the plant constants (every run has parameter error 0).", ""]
    # steady errors
    L += ["## Distribution of the steady-state errors", ""]
    ok_rows = [x for x in rows if x["status"] == "ok"]
    if ok_rows and any(math.isfinite(x["e1"]) for x in ok_rows):
        _plot_steady(out / "steady_errors.png", ok_rows, kinds, thr)
        q = lambda key: np.nanpercentile([x[key] for x in ok_rows], [0, 50, 90, 100])  # noqa: E731
        L += [f"Max |e| and rms e over the steady window of the {len(ok_rows)} runs that ended ok "
              "(dashed: the converged thresholds). With the paper's reference (jumps at 12, 30, 48, 66 s) "
              "max |e2| is set by the jumps; the rms shows the tracking between them.", "",
              "![distribution of steady-state errors](steady_errors.png)", "",
              "| error | min | median | 90 % | max |", "|---|---|---|---|---|",
              "| max\\|e1\\| (m) | " + " | ".join(_fmt(float(v)) for v in q("e1")) + " |",
              "| max\\|e2\\| (rad) | " + " | ".join(_fmt(float(v)) for v in q("e2")) + " |",
              "| rms e1 (m) | " + " | ".join(_fmt(float(v)) for v in q("e1rms")) + " |",
              "| rms e2 (rad) | " + " | ".join(_fmt(float(v)) for v in q("e2rms")) + " |", ""]
    else:
        L += ["No run ended ok with a steady window, so there is no distribution to show.", ""]
    # worst cases
    L += ["## Worst cases", "",
          "Failed first, then diverged (earliest first), then the largest steady error relative to its threshold. "
          "The full effective configuration of each is in `runs/<key>.json` (field `config`).", "",
          "| # | run | controller | status | max\\|e1\\| (m) | max\\|e2\\| (rad) | t reached (s) | configuration "
          "(swept fields) | reason |", "|---|---|---|---|---|---|---|---|---|"]
    worst_rows = sorted(rows, key=lambda x: _badness(x["doc"], thr))[:10]
    for x in worst_rows:
        d = x["doc"]
        L.append(f"| {x['run'].index} | [`{d['key'][:12]}`](runs/{d['key']}.json) | {x['kind']} | {d['status']} | "
                 f"{_fmt(x['e1'])} | {_fmt(x['e2'])} | {_fmt((d.get('summary') or {}).get('t_reached'))} | "
                 f"{_md_escape(describe_inputs(d.get('inputs') or {}, d.get('relative') or {}, sweep.params))} | "
                 f"{_md_escape(d.get('reason') or '')} |")
    L.append("")
    return atomic_write_text(out / "report.md", "\n".join(L))


def _param_text(p: Param) -> str:
    if p.values is not None:
        return "values " + ", ".join(map(str, p.values)) + (" (crossed)" if p.cross else "")
    rng = f"{100 * p.lo:+g} % to {100 * p.hi:+g} %" if p.relative else f"{p.lo:g} to {p.hi:g}"
    how = f", {p.num} points" if p.num else f", {p.distribution}"
    if p.scaled:
        how += ", scaled by a size uniform in [0, 1]"
    many = f", {len(p.targets)} fields" if len(p.targets) > 1 else ""
    return f"{'relative ' if p.relative else ''}{rng}{how}{many}"


def _scale_axis(ax, which: str, values) -> bool:
    """Log scale when the values span a decade or more, else linear; plain-text tick labels
    (1e-05), since mathtext labels cost most of the report's time. True if logarithmic."""
    from matplotlib.ticker import LogFormatter

    v = [x for x in values if x > 0 and math.isfinite(x)]
    log = bool(v) and max(v) >= 10 * min(v)
    axis = ax.xaxis if which == "x" else ax.yaxis
    if log:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        axis.set_major_formatter(LogFormatter())
        axis.set_minor_formatter(LogFormatter())   # labels some minor ticks when little of a decade shows
    else:
        axis.get_major_formatter().set_powerlimits((-2, 3))
    return log


def _colors(kinds):
    return {k: f"C{i}" for i, k in enumerate(kinds)}


def _plot_convergence(path: Path, rows: list[dict], kinds: list[str]):
    import matplotlib.pyplot as plt
    import numpy as np

    from ..reports.figures import savefig_atomic

    col = _colors(kinds)
    merr = [x["merr"] for x in rows if x["kind"] == "model-based"]
    two = bool(merr) and max(merr) > 0
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(11 if two else 6.5, 4.2), squeeze=False)
    hi = max(x["perr"] for x in rows)
    nb = max(1, min(6, len(rows) // max(4 * len(kinds), 1)))
    edges = np.linspace(0, hi, nb + 1)
    table = []
    for b in range(nb):
        lo_, hi_ = edges[b], edges[b + 1]
        inb = [x for x in rows if (lo_ <= x["perr"] <= hi_ if b == nb - 1 else lo_ <= x["perr"] < hi_)]
        cells = []
        for k in kinds:
            xs = [x for x in inb if x["kind"] == k]
            cells.append(f"{sum(x['conv'] for x in xs)} / {len(xs)}")
        table.append(((lo_, hi_), cells))
    centres = 0.5 * (edges[:-1] + edges[1:])
    w = (edges[1] - edges[0]) / (len(kinds) + 1) if nb else 0.1
    ax = axes[0, 0]
    for j, k in enumerate(kinds):
        share, n = [], []
        for b in range(nb):
            lo_, hi_ = edges[b], edges[b + 1]
            xs = [x for x in rows if x["kind"] == k
                  and (lo_ <= x["perr"] <= hi_ if b == nb - 1 else lo_ <= x["perr"] < hi_)]
            share.append(100 * sum(x["conv"] for x in xs) / len(xs) if xs else np.nan)
            n.append(len(xs))
        pos = 100 * (centres + (j - (len(kinds) - 1) / 2) * w)
        ax.bar(pos, share, width=100 * w * 0.9, color=col[k], label=k)
        for p_, s_, n_ in zip(pos, share, n):
            if n_:
                ax.text(p_, (0 if np.isnan(s_) else s_) + 1.5, str(n_), ha="center", fontsize=7)
    ax.set_xlabel("parameter error max_k |p_k/p_k,base - 1| (%)")
    ax.set_ylabel("converged runs (%)")
    ax.set_ylim(0, 110)
    ax.set_title("Converged share (bar labels: runs per bin)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    if two:
        ax = axes[0, 1]
        mb = [x for x in rows if x["kind"] == "model-based"]
        e = np.linspace(0, max(merr), nb + 1)
        share, n = [], []
        for b in range(nb):
            xs = [x for x in mb if (e[b] <= x["merr"] <= e[b + 1] if b == nb - 1 else e[b] <= x["merr"] < e[b + 1])]
            share.append(100 * sum(x["conv"] for x in xs) / len(xs) if xs else np.nan)
            n.append(len(xs))
        c = 100 * 0.5 * (e[:-1] + e[1:])
        ax.bar(c, share, width=100 * (e[1] - e[0]) * 0.8, color=col["model-based"])
        for p_, s_, n_ in zip(c, share, n):
            if n_:
                ax.text(p_, (0 if np.isnan(s_) else s_) + 1.5, str(n_), ha="center", fontsize=7)
        ax.set_xlabel("model-based: |controller.model_error| (%)")
        ax.set_ylim(0, 110)
        ax.set_title("Model-based controller against its model error")
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    savefig_atomic(fig, path)
    return table


def _plot_steady(path: Path, rows: list[dict], kinds: list[str], thr: dict):
    import matplotlib.pyplot as plt
    import numpy as np

    from ..reports.figures import savefig_atomic

    col = _colors(kinds)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.0))
    panels = ((axes[0, 0], "e1", "max |e1|", "m", thr["e1"]), (axes[0, 1], "e2", "max |e2|", "rad", thr["e2"]),
              (axes[1, 0], "e1rms", "rms e1", "m", None), (axes[1, 1], "e2rms", "rms e2", "rad", None))
    for ax, key, what, unit, line in panels:
        allv = np.array([x[key] for x in rows if math.isfinite(x[key]) and x[key] > 0])
        if allv.size == 0:
            ax.set_visible(False)
            continue
        ends = [allv.min(), max(allv.max(), line or 0)]
        if _scale_axis(ax, "x", ends):
            bins = np.logspace(np.log10(ends[0]), np.log10(ends[1]), 25)
        else:
            pad = 0.05 * (ends[1] - ends[0]) or 0.05 * ends[1]
            bins = np.linspace(ends[0] - pad, ends[1] + pad, 25)
        for k in kinds:
            v = [x[key] for x in rows if x["kind"] == k and math.isfinite(x[key]) and x[key] > 0]
            if v:
                ax.hist(v, bins=bins, alpha=0.55, color=col[k], label=f"{k} ({len(v)})")
        if line:
            ax.axvline(line, color="k", ls="--", lw=1, label="converged threshold")
        ax.set_xlabel(f"{what} over the steady window ({unit})")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("Steady-state tracking errors (runs that ended ok)")
    fig.tight_layout()
    savefig_atomic(fig, path)


def _plot_kinds(path: Path, rows: list[dict], kinds: list[str], thr: dict):
    import matplotlib.pyplot as plt

    from ..reports.figures import savefig_atomic

    col = _colors(kinds)
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.0))
    ax = axes[0]
    bottom = [0] * len(kinds)
    for st, c in (("ok", "C2"), ("diverged", "C3"), ("failed", "0.4")):
        n = [sum(1 for x in rows if x["kind"] == k and x["status"] == st) for k in kinds]
        ax.bar(kinds, n, bottom=bottom, color=c, label=st)
        bottom = [a + b for a, b in zip(bottom, n)]
    n_conv = [sum(1 for x in rows if x["kind"] == k and x["conv"]) for k in kinds]
    ax.plot(kinds, n_conv, "k_", ms=40, mew=2.5, label="converged")
    ax.set_ylim(0, 1.3 * max(bottom + [1]))
    ax.set_ylabel("runs")
    ax.set_title("Outcome by controller kind")
    ax.legend(fontsize=8, ncol=2, loc="upper center", markerscale=0.3)
    for ax, key, what, unit, line in ((axes[1], "e1", "max |e1|", "m", thr["e1"]),
                                      (axes[2], "e2", "max |e2|", "rad", thr["e2"]),
                                      (axes[3], "e2rms", "rms e2", "rad", None)):
        data = [[x[key] for x in rows
                 if x["kind"] == k and x["status"] == "ok" and math.isfinite(x[key]) and x[key] > 0] for k in kinds]
        if not any(data):
            ax.set_visible(False)
            continue
        pos = [i for i, d in enumerate(data) if d]
        bp = ax.boxplot([data[i] for i in pos], positions=pos, widths=0.5, patch_artist=True)
        for patch, i in zip(bp["boxes"], pos):
            patch.set_facecolor(col[kinds[i]])
            patch.set_alpha(0.6)
        ax.set_xticks(range(len(kinds)), kinds)
        if line:
            ax.axhline(line, color="k", ls="--", lw=1)
        _scale_axis(ax, "y", [v for d in data for v in d] + ([line] if line else []))
        ax.set_ylabel(f"{what}, steady window ({unit})")
        ax.set_title(f"{what} by controller kind")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    savefig_atomic(fig, path)


# --- command line ------------------------------------------------------------------------
_HELP = "run a grid or seeded Monte Carlo sweep of closed-loop runs on dask; write DIR/runs, index.csv, report.md"
_DESCRIPTION = """Expand SWEEP.toml (a grid or a seeded Monte Carlo over any configuration fields: plant
constants, initial state, gains, controller kind; format in docs/sweep.md) into closed-loop
runs and run the ones not done yet on dask.distributed: a LocalCluster of --workers
single-threaded processes, or the cluster of --scheduler. Every finished run is written at
once to DIR/runs/<config hash>.json; the same command again skips them, so an interrupted
sweep resumes. Writes DIR/index.csv (one row per run) and DIR/report.md with plots."""


def default_out(sweep_file: str) -> Path:
    return Path("sweep-results") / Path(sweep_file).stem


def register(subparsers, add_config_args) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser("sweep", help=_HELP, description=_DESCRIPTION,
                              epilog="Exit status: 0 every run has a result (diverged and failed runs included), "
                                     "2 bad sweep file, option or unreachable scheduler, 5 C toolchain, "
                                     "6 bad knowledge file, 130 interrupted (finished runs are kept).")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file (docs/sweep.md)")
    p.add_argument("--out", metavar="DIR", help="output directory (default sweep-results/<sweep file name>)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of an existing dask scheduler (tcp://host:8786); default: a new LocalCluster")
    p.add_argument("--workers", metavar="N",
                   help="worker processes of the LocalCluster (default: the number of cores)")
    add_config_args(p)
    p.set_defaults(config=None)  # None: the base configuration named in the sweep file
    for action in p._actions:
        if action.dest == "config":
            action.help = "base configuration of every run, instead of the sweep file's 'config'"
        elif action.dest == "set":
            action.help = ("set one field in every run, e.g. --set simulation.rtol=1e-6 (repeatable; a bare "
                           "name such as m11=7.2 means plant.m11; not a field the sweep varies)")
    p.add_argument("--t-final", metavar="T", help="end time of every run in s (default: the sweep file's t_final)")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed")
    p.add_argument("--dry-run", action="store_true", help="check the sweep file and print the plan; run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")
    p.set_defaults(func=cmd_sweep)
    return p


def _positive_int(name: str, v: str | None) -> int | None:
    if v is None:
        return None
    try:
        n = int(v)
    except ValueError:
        raise ConfigError(f"{name}: must be a positive integer, got {v!r}") from None
    if n < 1:
        raise ConfigError(f"{name}: must be a positive integer, got {v!r}")
    return n


def cmd_sweep(args) -> int:
    workers = _positive_int("--workers", args.workers)
    if not args.dry_run:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise SweepError("heli-sym sweep needs dask.distributed (a dependency of heli-sym): reinstall with pip install .") from None
    if workers is not None and args.scheduler:
        raise ConfigError("--workers: only for a LocalCluster (the cluster of --scheduler has its own workers)")
    t_final = None
    if args.t_final is not None:
        try:
            t_final = float(args.t_final)
        except ValueError:
            raise ConfigError(f"--t-final: must be a positive number of seconds, got {args.t_final!r}") from None
    sweep = load_sweep(args.sweep_file, config=args.config, sets=args.set, t_final=t_final)
    out = Path(args.out) if args.out else default_out(args.sweep_file)
    if not args.dry_run:
        from ..io import output_dir

        output_dir(out)
    if args.dry_run:
        runs = plan(sweep, load_knowledge=True)
        done = sum(1 for r in runs if read_run(run_path(out, r.key)) is not None)
        print(f"sweep '{sweep.name}': {len(runs)} runs ({sweep.mode}), {done} already done in {out}")
        for r in runs[:20]:
            print(f"  {r.index:4d} {r.key[:12]}  {describe_inputs(r.inputs, r.relative, sweep.params)}")
        if len(runs) > 20:
            print(f"  ... {len(runs) - 20} more")
        return 0
    execute(sweep, out, scheduler=args.scheduler, workers=workers, quiet=args.quiet, retry_failed=args.retry_failed)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``heli-sym sweep ARGS`` (argv without the word 'sweep'); returns the exit status."""
    from ..cli import main as cli_main

    return cli_main(["sweep", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
