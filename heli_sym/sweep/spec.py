"""The sweep file (docs/sweep.md): reading and validating it into a :class:`Sweep`, its
``[[param]]`` entries (:class:`Param`) and the configuration fields they set (:class:`Target`).

Every problem is a ConfigError (exit status 2) of one line naming the file and the key.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError

MODES = ("grid", "monte-carlo")
DISTRIBUTIONS = ("uniform", "normal")
TOP_KEYS = ("name", "description", "config", "t_final", "mode", "seed", "samples", "steady_from", "knowledge",
            "fixed", "converged", "param")
PARAM_KEYS = ("field", "fields", "exclude", "values", "range", "relative", "num", "distribution", "std", "cross",
              "scaled")
DEFAULT_CONVERGED = {"e1": 1e-3, "e2": 1e-2}   # max |e1| (m), max |e2| (rad) over the steady window
_FIELD_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.(\*|[A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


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
    """A checked sweep file (``t_final`` and ``steady_from`` in s)."""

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


def in_file(sweep_path: Path, what: str) -> str:
    """A message about the sweep file: ``sweep file 'PATH': WHAT``."""
    return f"sweep file '{sweep_path}': {what}"


def deep_merge(base: dict, over: dict) -> dict:
    """A copy of ``base`` with the tables of ``over`` merged in (``over`` wins)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def _number(path: Path, name: str, v: Any, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError(in_file(path, f"{name}: must be a finite number, got {v!r}"))
    if positive and not v > 0:
        raise ConfigError(in_file(path, f"{name}: must be positive, got {v!r}"))
    return float(v)


def _integer(path: Path, name: str, v: Any, *, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(in_file(path, f"{name}: must be an integer, got {v!r}"))
    if v < minimum:
        raise ConfigError(in_file(path, f"{name}: must be at least {minimum}, got {v!r}"))
    return v


def _flag(path: Path, name: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(in_file(path, f"{name}: must be true or false"))
    return v


def _bare_sets(sets: list[str] | None) -> list[str]:
    """``m11=7.2`` means ``plant.m11=7.2`` (as for the other commands)."""
    return [s if "." in s.split("=", 1)[0] else f"plant.{s}" for s in (sets or [])]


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


# --- field targets -----------------------------------------------------------------------
def _known_fields(base: dict, section: str) -> list[str]:
    return list(base[section]) if section in base and isinstance(base[section], dict) else []


def _wildcard_targets(path: Path, where: str, spec: str, sec: str, idx: str | None, exclude: list,
                      base: dict) -> list[Target]:
    """``plant.*``: every plant constant (the printed disturbance's only with d_variant printed)."""
    from ..model.plant import PARAMETERS

    if sec != "plant" or idx is not None:
        raise ConfigError(in_file(path, f"{where}: field '{spec}': a wildcard is only supported as plant.* "
                                        "(every plant constant)"))
    names = [k for k in PARAMETERS if base["plant"].get("d_variant") == "printed" or k not in ("d_amp", "d_freq")]
    for e in exclude:
        e2 = e.split(".", 1)[1] if isinstance(e, str) and e.startswith("plant.") else e
        if e2 not in PARAMETERS:
            raise ConfigError(in_file(path, f"{where}: exclude '{e}': unknown plant constant "
                                            f"(known: {', '.join(PARAMETERS)})"))
        names = [k for k in names if k != e2]
    if not names:
        raise ConfigError(in_file(path, f"{where}: field '{spec}': every plant constant is excluded"))
    return [Target("plant", k) for k in names]


def _field_target(path: Path, where: str, spec: str, sec: str, name: str, idx: str | None, base: dict) -> Target:
    known = _known_fields(base, sec)
    if name not in known:
        raise ConfigError(in_file(path, f"{where}: field '{spec}': unknown field "
                                        f"(known in [{sec}]: {', '.join(known)})"))
    if idx is None:
        return Target(sec, name)
    val = base[sec][name]
    if not isinstance(val, list):
        raise ConfigError(in_file(path, f"{where}: field '{spec}': {sec}.{name} is not a list"))
    if int(idx) >= len(val):
        raise ConfigError(in_file(path, f"{where}: field '{spec}': index {idx} out of range "
                                        f"({sec}.{name} has {len(val)} elements)"))
    return Target(sec, name, int(idx))


def _targets(path: Path, number: int, spec: Any, exclude: list, base: dict) -> list[Target]:
    """Parse a field spec ("plant.m11", "initial.q[0]", "plant.*") against the base configuration."""
    where = f"[[param]] {number}"
    if not isinstance(spec, str):
        raise ConfigError(in_file(path, f"{where}: field must be a string like 'plant.m11', got {spec!r}"))
    m = _FIELD_RE.match(spec.strip())
    if not m:
        raise ConfigError(in_file(path, f"{where}: field '{spec}': expected section.field, section.field[i] "
                                        "or plant.*"))
    sec, name, idx = m.group(1), m.group(2), m.group(3)
    sections = [k for k in base if isinstance(base[k], dict)]
    if sec not in sections:
        raise ConfigError(in_file(path, f"{where}: field '{spec}': unknown section '{sec}' "
                                        f"(known: {', '.join(sections)})"))
    if name == "*":
        return _wildcard_targets(path, where, spec, sec, idx, exclude, base)
    if exclude:
        raise ConfigError(in_file(path, f"{where}: exclude: only with field = 'plant.*'"))
    return [_field_target(path, where, spec, sec, name, idx, base)]


def value_of(cfg: dict, t: Target):
    """The value of target ``t`` in the configuration dict ``cfg``."""
    v = cfg[t.section][t.name]
    return v[t.index] if t.index is not None else v


# --- one [[param]] -----------------------------------------------------------------------
def _pair(path: Path, where: str, key: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise ConfigError(in_file(path, f"{where}: {key}: must be a [lo, hi] pair, got {v!r}"))
    lo, hi = (_number(path, f"{where}: {key}", x) for x in v)
    if not lo < hi:
        raise ConfigError(in_file(path, f"{where}: {key}: empty range (lo {lo:g} >= hi {hi:g})"))
    return lo, hi


def _param_targets(path: Path, number: int, raw: dict, base: dict) -> tuple[str, list[Target]]:
    """The fields of a ``[[param]]`` as written, and their targets."""
    where = f"[[param]] {number}"
    if ("field" in raw) == ("fields" in raw):
        raise ConfigError(in_file(path, f"{where}: field: give exactly one of 'field' or 'fields'"))
    exclude = raw.get("exclude", [])
    if not isinstance(exclude, list):
        raise ConfigError(in_file(path, f"{where}: exclude: must be a list of plant constant names"))
    if "field" in raw:
        return str(raw["field"]), _targets(path, number, raw["field"], exclude, base)
    specs = raw["fields"]
    if not isinstance(specs, list) or not specs:
        raise ConfigError(in_file(path, f"{where}: fields: must be a non-empty list of field names"))
    targets = [t for s in specs for t in _targets(path, number, s, [], base)]
    return ", ".join(map(str, specs)), targets


def _param_points(path: Path, where: str, raw: dict, p: Param) -> None:
    """The values, range or relative range of ``p``."""
    kinds = [k for k in ("values", "range", "relative") if k in raw]
    if len(kinds) != 1:
        raise ConfigError(in_file(path, f"{where}: give exactly one of values, range or relative"))
    if "values" in raw:
        v = raw["values"]
        if not isinstance(v, list):
            raise ConfigError(in_file(path, f"{where}: values: must be a list"))
        if not v:
            raise ConfigError(in_file(path, f"{where}: values: empty"))
        if len(p.targets) != 1:
            raise ConfigError(in_file(path, f"{where}: values: only for a single field "
                                            "(several fields take 'relative')"))
        p.values = list(v)
        return
    key = kinds[0]
    p.lo, p.hi = _pair(path, where, key, raw[key])
    p.relative = key == "relative"
    if not p.relative and len(p.targets) != 1:
        raise ConfigError(in_file(path, f"{where}: range: only for a single field (several fields take 'relative')"))
    for t, nom in zip(p.targets, p.nominal):
        if isinstance(nom, bool) or not isinstance(nom, (int, float)):
            raise ConfigError(in_file(path, f"{where}: {key}: {t.label} is not a number ({nom!r}); use values"))
        if p.relative and nom == 0:
            raise ConfigError(in_file(path, f"{where}: relative: {t.label} is 0 in the base configuration; "
                                            "use range"))


def _grid_options(path: Path, where: str, raw: dict, p: Param) -> None:
    for k in ("distribution", "std", "cross", "scaled"):
        if k in raw:
            raise ConfigError(in_file(path, f"{where}: {k}: only for mode = 'monte-carlo'"))
    if p.values is None:
        if "num" not in raw:
            raise ConfigError(in_file(path, f"{where}: num: missing "
                                            "(a grid over a range needs its number of points)"))
        p.num = _integer(path, f"{where}: num", raw["num"], minimum=1)
    elif "num" in raw:
        raise ConfigError(in_file(path, f"{where}: num: only with range or relative"))


def _monte_carlo_options(path: Path, where: str, raw: dict, p: Param) -> None:
    if "num" in raw:
        raise ConfigError(in_file(path, f"{where}: num: only for mode = 'grid' (Monte Carlo takes samples)"))
    if "cross" in raw:
        p.cross = _flag(path, f"{where}: cross", raw["cross"])
        if p.cross and p.values is None:
            raise ConfigError(in_file(path, f"{where}: cross: only with values"))
    if "distribution" in raw:
        d = raw["distribution"]
        if d not in DISTRIBUTIONS:
            raise ConfigError(in_file(path, f"{where}: distribution: must be 'uniform' or 'normal', got {d!r}"))
        if p.values is not None:
            raise ConfigError(in_file(path, f"{where}: distribution: only with range or relative "
                                            "(values are drawn with equal probability)"))
        p.distribution = d
    if "scaled" in raw:
        p.scaled = _flag(path, f"{where}: scaled", raw["scaled"])
        if p.scaled and not p.relative:
            raise ConfigError(in_file(path, f"{where}: scaled: only with relative"))
    if "std" in raw:
        if p.distribution != "normal":
            raise ConfigError(in_file(path, f"{where}: std: only with distribution = 'normal'"))
        p.std = _number(path, f"{where}: std", raw["std"], positive=True)


def _param(path: Path, number: int, raw: Any, mode: str, base: dict) -> Param:
    if not isinstance(raw, dict):
        raise ConfigError(in_file(path, f"[[param]] {number}: must be a table"))
    for k in raw:
        if k not in PARAM_KEYS:
            raise ConfigError(in_file(path, f"[[param]] {number}: unknown key '{k}' "
                                            f"(known: {', '.join(PARAM_KEYS)})"))
    spec, targets = _param_targets(path, number, raw, base)
    where = f"[[param]] {number} ({spec})"
    p = Param(number=number, spec=spec, targets=targets, nominal=[value_of(base, t) for t in targets])
    _param_points(path, where, raw, p)
    (_grid_options if mode == "grid" else _monte_carlo_options)(path, where, raw, p)
    return p


# --- the whole file ----------------------------------------------------------------------
def _read_toml(path: Path) -> dict:
    from ..config import _load_toml

    raw = _load_toml(path, "sweep file")
    for k in raw:
        if k not in TOP_KEYS:
            raise ConfigError(in_file(path, f"unknown key '{k}' (known: {', '.join(TOP_KEYS)})"))
    return raw


def _sampling(path: Path, raw: dict) -> tuple[str, int | None, int | None]:
    """``mode``, ``seed`` and ``samples``."""
    mode = raw.get("mode", "grid")
    if mode not in MODES:
        raise ConfigError(in_file(path, f"mode: must be 'grid' or 'monte-carlo', got {mode!r}"))
    seed = samples = None
    if mode == "monte-carlo":
        if "seed" not in raw:
            raise ConfigError(in_file(path, "seed: missing (a Monte Carlo sweep needs an integer seed)"))
        seed = _integer(path, "seed", raw["seed"], minimum=0)
        if "samples" not in raw:
            raise ConfigError(in_file(path, "samples: missing (the number of Monte Carlo samples)"))
        samples = _integer(path, "samples", raw["samples"], minimum=1)
    else:
        if "samples" in raw:
            raise ConfigError(in_file(path, "samples: only for mode = 'monte-carlo' (a grid's size is its axes')"))
        if "seed" in raw:
            seed = _integer(path, "seed", raw["seed"], minimum=0)  # unused by a grid, still checked
    return mode, seed, samples


def _t_final(path: Path, raw: dict, t_final: float | None) -> float | None:
    """The command line's ``--t-final`` (s) first, then the file's ``t_final``."""
    if t_final is None:
        return _number(path, "t_final", raw["t_final"], positive=True) if "t_final" in raw else None
    if isinstance(t_final, bool) or not isinstance(t_final, (int, float)) or not math.isfinite(t_final) \
            or t_final <= 0:
        raise ConfigError(f"--t-final: must be a positive number of seconds, got {t_final!r}")
    return float(t_final)


def _converged(path: Path, raw: dict) -> dict:
    conv = raw.get("converged", {})
    if not isinstance(conv, dict):
        raise ConfigError(in_file(path, "converged: must be a table with e1 and e2"))
    for k in conv:
        if k not in DEFAULT_CONVERGED:
            raise ConfigError(in_file(path, f"converged.{k}: unknown key (known: e1, e2)"))
    return {k: _number(path, f"converged.{k}", conv.get(k, v), positive=True) for k, v in DEFAULT_CONVERGED.items()}


def _knowledge(path: Path, raw: dict) -> Path | None:
    """The knowledge file, relative to the sweep file."""
    kn = raw.get("knowledge")
    if kn is None:
        return None
    if not isinstance(kn, str) or not kn:
        raise ConfigError(in_file(path, f"knowledge: must be a file path, got {kn!r}"))
    kp = Path(kn).expanduser()
    kn = kp if kp.is_absolute() else path.parent / kp
    if not kn.is_file():
        raise ConfigError(in_file(path, f"knowledge: '{kn}' not found"))
    return kn


def _check_overlaps(path: Path, params: list[Param], fixed: dict, sets: list[str]) -> None:
    """No field is swept twice (a list and one of its elements count as the same) or also fixed."""
    seen: dict[str, int] = {}
    for p in params:
        for t in p.targets:
            for other, num in seen.items():
                if other == t.label or other.split("[")[0] == t.label or t.label.split("[")[0] == other:
                    raise ConfigError(in_file(path, f"[[param]] {p.number}: {t.label} is also swept by "
                                                    f"[[param]] {num}"))
            seen[t.label] = p.number
    fixed_labels = set(_flat(fixed)) | {s.split("=", 1)[0].strip() for s in sets}
    for lab, num in seen.items():
        if lab.split("[")[0] in fixed_labels:
            raise ConfigError(in_file(path, f"[[param]] {num}: {lab} is also fixed (by [fixed] or --set)"))


def load_sweep(path: Path | str, config: str | None = None, sets: list[str] | None = None,
               t_final: float | None = None) -> Sweep:
    """Read and check a sweep file; ``config``, ``sets`` and ``t_final`` (s) (the command-line
    options) take precedence over the file's base configuration and ``t_final``."""
    from ..config import load_config
    from ..sim.metrics import STEADY_T   # here, not at module level: it imports casadi

    path = Path(path)
    raw = _read_toml(path)
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(in_file(path, f"name: must be a non-empty string, got {name!r}"))
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(in_file(path, "description: must be a string"))
    mode, seed, samples = _sampling(path, raw)
    base_name = config if config is not None else raw.get("config", "default")
    if not isinstance(base_name, str) or not base_name:
        raise ConfigError(in_file(path, f"config: must be a configuration name or file, got {base_name!r}"))
    base_name = _resolve_config(base_name, path.parent) if config is None else base_name
    fixed = raw.get("fixed", {})
    if not isinstance(fixed, dict) or any(not isinstance(v, dict) for v in fixed.values()):
        raise ConfigError(in_file(path, "fixed: must be a table of section.field = value"))
    t_final = _t_final(path, raw, t_final)
    overrides = deep_merge(fixed, {"simulation": {"t_final": t_final}} if t_final is not None else {})
    sets = _bare_sets(sets)
    try:
        base = load_config(base_name, overrides, sets=sets).to_dict()
    except ConfigError as exc:
        raise ConfigError(in_file(path, f"base configuration: {exc}")) from None
    steady_from = _number(path, "steady_from", raw.get("steady_from", STEADY_T))
    if steady_from < 0:
        raise ConfigError(in_file(path, f"steady_from: must be non-negative, got {steady_from:g}"))
    converged = _converged(path, raw)
    kn = _knowledge(path, raw)
    plist = raw.get("param", [])
    if not isinstance(plist, list):
        raise ConfigError(in_file(path, "param: must be an array of tables ([[param]])"))
    params = [_param(path, i + 1, p, mode, base) for i, p in enumerate(plist)]
    _check_overlaps(path, params, fixed, sets)
    return Sweep(path=path, name=name, description=description, config=base_name,
                 t_final=float(base["simulation"]["t_final"]), mode=mode, seed=seed, samples=samples,
                 steady_from=steady_from, knowledge=kn, fixed=fixed, converged=converged, params=params, base=base,
                 overrides=overrides, sets=sets)
