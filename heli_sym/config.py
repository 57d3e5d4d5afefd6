"""The one validated configuration object: plant, controller, lattices, reference, initial
state and simulation settings. Loaded from TOML (a named configuration or a file) and
overridden with ``--set section.field=value``. See docs/configuration.md for every field.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .model import D_VARIANTS, PARAMETERS, default_parameters, validate_parameters

CONFIG_DIR = Path(__file__).parent / "configs"
NAMED = ("default", "printed")

Z1 = ("q1", "dq1", "dq3", "ddq3", "q1d", "dq1d", "ddq1d")
Z2 = ("tau1", "q2", "dq2", "dq2d", "ddq2d", "q2d", "q3", "dq3", "ddq3")

# section -> field -> (type, check, description). Types: float, int, str, list.
_POS = ("positive", lambda v: v > 0)
_NONNEG = ("non-negative", lambda v: v >= 0)
SCHEMA: dict[str, dict[str, tuple]] = {
    "controller": {
        "kind": (str, ("one of adaptive, learned, model-based", lambda v: v in ("adaptive", "learned", "model-based")),
                 "controller: adaptive (eqs. 25, 43), learned (eq. 60), model-based (SPEC 6)"),
        "k1": (float, _POS, "feedback gain of tau1 (Remark 3: > 1/2)"),
        "k2": (float, _POS, "feedback gain of tau2 (Remark 3: > 1/2)"),
        "gamma1": (float, _POS, "filtered-error slope of s1 (1/s)"),
        "gamma2": (float, _POS, "filtered-error slope of s2 (1/s)"),
        "Gamma1": (float, _POS, "adaptation gain of W1 (scalar times identity)"),
        "Gamma2": (float, _POS, "adaptation gain of W2"),
        "sigma1": (float, _NONNEG, "sigma-modification leakage of W1"),
        "sigma2": (float, _NONNEG, "sigma-modification leakage of W2"),
        "f1U": (float, _POS, "bound f1U of |f1| used by the robust term"),
        "f2U": (float, _POS, "bound f2U of |f2| used by the robust term"),
        "omega1": (float, _POS, "smoothing omega1 of the robust term tanh"),
        "omega2": (float, _POS, "smoothing omega2 of the robust term tanh"),
        "r11": (float, _POS, "switching inner radius of network 1 (half-widths)"),
        "r12": (float, _POS, "switching outer radius of network 1 (half-widths)"),
        "r21": (float, _POS, "switching inner radius of network 2 (half-widths)"),
        "r22": (float, _POS, "switching outer radius of network 2 (half-widths)"),
        "weight_law": (str, ("'stable' or 'printed'", lambda v: v in ("stable", "printed")),
                       "sign of the weight law: stable W' = Gamma(s v S - sigma W) or the printed opposite"),
        "remark3_strict": (bool, ("true or false", lambda v: True),
                           "enforce Remark 3 (k_i > 1/2); false allows the gain study below it"),
        "model_error": (float, ("in (-1, 1)", lambda v: -1 < v < 1), "model-based controller: relative error of its nominal model (+ on inertias, gravity, friction; - on input gains)"),
    },
    "network": {
        "width1": (float, _POS, "Gaussian width of network 1"),
        "width2": (float, _POS, "Gaussian width of network 2"),
        "width_units": (str, ("'lattice' or 'raw'", lambda v: v in ("lattice", "raw")),
                        "lattice: width in units of the centre spacing; raw: in the input's own units (as printed)"),
        "q3_input": (str, ("'phase' or 'raw'", lambda v: v in ("phase", "raw")),
                     "q3 enters z2 as cos(2 m22_k q3) (phase) or raw"),
        "ranges1": (list, ("7 [lo, hi] pairs", None), "lattice ranges of z1 = " + ", ".join(Z1)),
        "ranges2": (list, ("9 [lo, hi] pairs", None), "lattice ranges of z2 = " + ", ".join(Z2)),
    },
    "filter": {
        "tau_f": (float, _POS, "time constant of the q3'' derivative filter (s)"),
    },
    "reference": {
        "variant": (str, ("'paper' or 'smoothed'", lambda v: v in ("paper", "smoothed")),
                    "eq. 63 as printed, or with its jumps at t = 12, 30, 48, 66 s smoothed"),
        "q2d_scale": (float, ("finite", lambda v: True), "scale factor on q2d (similar trajectory)"),
        "q1d_phase": (float, ("finite", lambda v: True), "phase shift (rad) of the cosine of q1d"),
        "smooth_width": (float, _POS, "smoothing time of the 'smoothed' variant (s)"),
    },
    "initial": {
        "q": (list, ("3 numbers", None), "q(0) = [q1 (m), q2 (rad), q3 (rad)]"),
        "dq": (list, ("3 numbers", None), "q'(0) (m/s, rad/s, rad/s)"),
    },
    "simulation": {
        "t_final": (float, _POS, "end time (s)"),
        "rtol": (float, _POS, "relative tolerance of the step-size control (plant states)"),
        "atol": (float, _POS, "absolute tolerance of the step-size control on the plant states"),
        "atol_dq": (float, _POS, "absolute tolerance on the velocities q1', q2' (m/s, rad/s)"),
        "atol_w": (float, _POS, "absolute tolerance on the network weights (their error is controlled in absolute terms)"),
        "h_max": (float, _POS, "largest step (s)"),
        "h0": (float, _POS, "first step (s)"),
        "log_dt": (float, _POS, "sample interval of the logged time series (s)"),
        "weight_log_dt": (float, _POS, "sample interval of the logged weight history (s)"),
        "max_abs_q1": (float, _POS, "divergence bound on |q1| (m)"),
        "max_abs_q2": (float, _POS, "divergence bound on |q2| (rad)"),
        "max_abs_dq3": (float, _POS, "divergence bound on |q3'| (rad/s)"),
        "max_abs_w": (float, _POS, "divergence bound on any network weight, checked every weight_log_dt (default runs stay near 1e-5)"),
        "max_steps": (int, _POS, "step budget before the run is declared diverged"),
    },
}


def _load_toml(path: Path, what: str = "configuration file") -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what} '{path}': not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} '{path}': not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} '{path}': not valid TOML (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(f"{what} '{path}': cannot be read ({exc.strerror or exc.__class__.__name__})") from None


def _merge(base: dict, over: dict, where: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, f"{where}{k}.")
        else:
            out[k] = v
    return out


def _check_number(name: str, v: Any, typ) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{name}: not a number ({v!r})")
    if not math.isfinite(float(v)):
        raise ConfigError(f"{name}: not finite ({v!r})")
    if typ is int:
        if float(v) != int(v):
            raise ConfigError(f"{name}: not an integer ({v!r})")
        return int(v)
    return float(v)


def _check_pairs(name: str, v: Any, n: int) -> list[list[float]]:
    if not isinstance(v, list) or len(v) != n:
        raise ConfigError(f"{name}: must be a list of {n} [lo, hi] pairs")
    out = []
    for j, pair in enumerate(v):
        if not isinstance(pair, list) or len(pair) != 2:
            raise ConfigError(f"{name}[{j}]: must be a [lo, hi] pair")
        lo, hi = (_check_number(f"{name}[{j}]", x, float) for x in pair)
        if not lo < hi:
            raise ConfigError(f"{name}[{j}]: empty range (lo {lo} >= hi {hi})")
        out.append([lo, hi])
    return out


def validate(raw: dict) -> dict:
    """Check every section and field; return a normalized configuration dict.

    Raises ConfigError with the dotted field name and the reason.
    """
    cfg: dict[str, Any] = {}
    for sec in raw:
        if sec not in SCHEMA and sec not in ("plant", "name"):
            raise ConfigError(f"{sec}: unknown section (known: plant, {', '.join(SCHEMA)})")
    cfg["name"] = str(raw.get("name", "custom"))
    if not isinstance(raw.get("plant", {}), dict):
        raise ConfigError("plant: must be a table")
    plant = dict(raw.get("plant", {}))
    d_variant = plant.pop("d_variant", "christoffel")
    if d_variant not in D_VARIANTS:
        raise ConfigError(f"plant.d_variant: must be one of {D_VARIANTS}, got {d_variant!r}")
    cfg["plant"] = validate_parameters(plant, where="plant.") | {"d_variant": d_variant}
    for sec, fields in SCHEMA.items():
        given = raw.get(sec, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{sec}: must be a table")
        for k in given:
            if k not in fields:
                raise ConfigError(f"{sec}.{k}: unknown field (known: {', '.join(fields)})")
        out = {}
        for k, (typ, (why, ok), _desc) in fields.items():
            name = f"{sec}.{k}"
            if k not in given:
                raise ConfigError(f"{name}: missing")
            v = given[k]
            if typ in (float, int):
                v = _check_number(name, v, typ)
            elif typ is str:
                if not isinstance(v, str):
                    raise ConfigError(f"{name}: must be a string ({why})")
            elif typ is bool:
                if not isinstance(v, bool):
                    raise ConfigError(f"{name}: must be true or false")
            elif k in ("ranges1", "ranges2"):
                v = _check_pairs(name, v, 7 if k == "ranges1" else 9)
            elif k in ("q", "dq"):
                if not isinstance(v, list) or len(v) != 3:
                    raise ConfigError(f"{name}: must be a list of 3 numbers")
                v = [_check_number(f"{name}[{j}]", x, float) for j, x in enumerate(v)]
            if ok is not None and not ok(v):
                raise ConfigError(f"{name}: must be {why}, got {v!r}")
            out[k] = v
        cfg[sec] = out
    _check_relations(cfg)
    return cfg


def _check_relations(cfg: dict) -> None:
    c = cfg["controller"]
    for i in (1, 2):
        if not c[f"r{i}1"] < c[f"r{i}2"]:
            raise ConfigError(f"controller.r{i}1: must be below controller.r{i}2 "
                              f"(got {c[f'r{i}1']} >= {c[f'r{i}2']}; the printed '>' is a typo, SPEC 3)")
        if c["remark3_strict"] and not c[f"k{i}"] > 0.5:
            raise ConfigError(f"controller.k{i}: Remark 3 needs k{i} > 1/2 (got {c[f'k{i}']}); "
                              "set controller.remark3_strict=false to study lower gains")
    s = cfg["simulation"]
    if s["h0"] > s["h_max"]:
        raise ConfigError(f"simulation.h0: must not exceed simulation.h_max ({s['h0']} > {s['h_max']})")


def parse_set(items: list[str]) -> dict:
    """Turn ``["section.field=value", ...]`` into a nested override dict (values as TOML)."""
    over: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"--set {item}: expected section.field=value")
        key, val = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if len(parts) != 2 or not all(parts):
            raise ConfigError(f"--set {key}: expected section.field (for example plant.m11)")
        try:
            value = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            value = val  # a bare word: let validation say whether a string fits
        over.setdefault(parts[0], {})[parts[1]] = value
    return over


def load(config: str | None = "default", sets: list[str] | None = None,
         overrides: dict | None = None) -> dict:
    """Load a named configuration ('default', 'printed') or a TOML file, then apply
    ``overrides`` (a nested dict) and ``--set`` items, in that order.

    A file is merged over 'default' so that it only needs the fields it changes.
    """
    base = _load_toml(CONFIG_DIR / "default.toml")
    name = config or "default"
    if name in NAMED:
        raw = _merge(base, _load_toml(CONFIG_DIR / f"{name}.toml")) if name != "default" else base
    else:
        given = _load_toml(Path(name))
        raw = _merge(base, given)
        raw["name"] = given.get("name", Path(name).stem)  # the file's own name, not default's
    raw = _merge(raw, overrides or {})
    return validate(_merge(raw, parse_set(sets or [])))


def canonical_json(cfg: dict) -> str:
    """Stable JSON text of a configuration (sorted keys), the input of its hash."""
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"))


def config_hash(cfg: dict) -> str:
    """SHA-256 of the canonical configuration, without its display name."""
    body = {k: v for k, v in cfg.items() if k != "name"}
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()


def plant_vector(cfg: dict) -> list[float]:
    """Plant parameters of a configuration in the order of model.PARAMETERS."""
    return [cfg["plant"][k] for k in PARAMETERS]


def to_toml(cfg: dict) -> str:
    """Render a configuration as TOML (for ``config show``)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"name = {json.dumps(cfg['name'])}", ""]
    for sec in ("plant", *SCHEMA):
        lines.append(f"[{sec}]")
        lines += [f"{k} = {val(v)}" for k, v in cfg[sec].items()]
        lines.append("")
    return "\n".join(lines)


def schema_markdown() -> str:
    """The field table of docs/configuration.md, generated from SCHEMA and default.toml."""
    d = load("default")
    lines = ["| field | default | constraint | meaning |", "|---|---|---|---|"]
    for sec, fields in SCHEMA.items():
        for k, (_typ, (why, _ok), desc) in fields.items():
            v = d[sec][k]
            shown = json.dumps(v) if not isinstance(v, float) else f"{v:g}"
            if isinstance(v, list) and len(shown) > 40:
                shown = "(see default.toml)"
            lines.append(f"| `{sec}.{k}` | `{shown}` | {why} | {desc} |")
    return "\n".join(lines) + "\n"


__all__ = ["load", "validate", "parse_set", "config_hash", "to_toml", "default_parameters", "Z1", "Z2"]
